"""The envelope analysis (diagnosis/envelope.py): its false-alarm rate holds on Gaussian noise
and on simulated healthy machines, it finds BPFO, BPFI and 2xBSF on simulated faults, the
empirical null holds on held-out healthy windows, the model file round-trips, and bad input is
refused."""

import json

import numpy as np
import pytest
from scipy.stats import binom

from datagen.config import load_config
from datagen.dataset import write_range
from datagen.generator import dataset_spec
from datagen.geometry import bearing
from datagen.io import read_dataset, write_dataset
from diagnosis.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from diagnosis.cli import main
from diagnosis.envelope import (
    CLASSES,
    MIN_FALSE_ALARM,
    EnvelopeClassifier,
    analytic_threshold,
    envelope_model,
    fault_lines,
    fault_orders,
    null_survival,
)

FS = 12000.0
RPM = 1650.0
WINDOW = round(10 * 60 / RPM * FS)  # 10 revolutions


def within_binomial_99(alarms: int, windows: int, rate: float) -> bool:
    low, high = binom.interval(0.99, windows, rate)
    return low <= alarms <= high


def quiet(model):
    model.log = lambda message: None
    return model


def gaussian_noise(path, n):
    """`n` one-second samples of Gaussian noise at 1500-1800 rpm (2 windows each), recordings
    of 10 samples."""
    rng = np.random.default_rng(0)
    return write_dataset(
        path,
        rng.standard_normal((n, 1, int(FS))),
        fs=FS,
        labels=np.zeros(n, dtype=int),
        label_names=["healthy"],
        channels=["y"],
        conditions={
            "rpm": (rng.uniform(1500, 1800, n), "rpm"),
            "recording": (np.arange(n) // 10, ""),
        },
        config_toml="",
        bearing=bearing("6205"),
    )


@pytest.fixture(scope="module")
def noise_file(tmp_path_factory):
    return gaussian_noise(tmp_path_factory.mktemp("envelope") / "noise.h5", 300)


@pytest.fixture(scope="module")
def noise_statistics(noise_file):
    model = quiet(envelope_model(noise_file, window=WINDOW, rpm=RPM))
    return model.statistics(model.dataset(noise_file))


def simulated(path, classes, samples, seed, *overrides):
    sets = [
        "simulation.duration=1.0",
        f"simulation.fs={FS}",
        "simulation.settle=0.1",
        "simulation.channels=['y']",
        "randomize.rpm=[1500, 1800]",
        "randomize.resonance_frequency=[2000, 5000]",
        "background.enabled=true",
        # every impact at its full drop: faults whose lines the analysis must find
        "randomize.race_strike_share=[1, 1]",
        "randomize.ball_strike_share=[1, 1]",
        "dataset.classes=" + json.dumps(classes),
        *overrides,
    ]
    write_range(
        dataset_spec(load_config("configs/generic.toml", sets), "--set"), path, seed, 0, samples
    )
    return path


@pytest.mark.slow
@pytest.mark.parametrize("false_alarm", [0.05, 0.01])
def test_the_false_alarm_rate_on_gaussian_noise_is_the_stated_one(
    noise_file, noise_statistics, false_alarm
):
    model = quiet(envelope_model(noise_file, window=WINDOW, rpm=RPM, false_alarm=false_alarm))
    decisions = model.decide(noise_statistics)
    alarms = int(np.sum(decisions != CLASSES.index("healthy")))
    assert within_binomial_99(alarms, decisions.size, false_alarm), (alarms, decisions.size)


@pytest.mark.slow
def test_both_spectra_together_keep_the_stated_false_alarm_rate(noise_file):
    """The kurtogram band's and the whole band's spectra searched together (the largest
    statistic, alpha split between them): no more false alarms than alpha on noise, and
    higher thresholds than one spectrum's."""
    one = quiet(envelope_model(noise_file, window=WINDOW, rpm=RPM, false_alarm=0.05))
    both = quiet(
        envelope_model(
            noise_file,
            window=WINDOW,
            rpm=RPM,
            false_alarm=0.05,
            demodulation=("kurtogram", "full"),
        )
    )
    assert all(both.model[family] > one.model[family] for family in one.model)
    windows = both.dataset(noise_file, samples=np.arange(150))
    decisions = both.predict_proba(windows).argmax(axis=1)
    alarms = int(np.sum(decisions != CLASSES.index("healthy")))
    assert alarms <= binom.interval(0.99, decisions.size, 0.05)[1], (alarms, decisions.size)


@pytest.mark.slow
def test_the_false_alarm_rate_holds_on_simulated_healthy_machines(tmp_path):
    path = simulated(tmp_path / "healthy.h5", ["healthy"], 60, 4)
    model = quiet(envelope_model(path, window=WINDOW, rpm=RPM, false_alarm=0.05))
    proba = model.predict_proba(model.dataset(path))
    alarms = int(np.sum(proba.argmax(axis=1) != 0))
    assert within_binomial_99(alarms, len(proba), 0.05), (alarms, len(proba))


@pytest.mark.parametrize(
    "fault, overrides",
    [
        ("outer", ["randomize.outer_width=[1.0e-3, 2.0e-3]"]),
        ("inner", ["randomize.inner_width=[1.0e-3, 2.0e-3]"]),
        (
            "ball",
            [
                "randomize.ball_diameter=[1.5e-3, 2.0e-3]",
                "randomize.ball_strike_probability=[1, 1]",
            ],
        ),
    ],
)
def test_it_finds_bpfo_bpfi_and_2xbsf_on_simulated_faults(tmp_path, fault, overrides):
    path = simulated(tmp_path / f"{fault}.h5", [fault], 6, 5, *overrides)
    model = quiet(envelope_model(path, window=WINDOW, rpm=RPM))
    decided = np.array(CLASSES)[model.predict_proba(model.dataset(path)).argmax(axis=1)]
    assert np.mean(decided == fault) >= 0.8, decided


@pytest.mark.slow
def test_the_empirical_null_holds_on_held_out_healthy_windows(noise_file, noise_statistics):
    model = quiet(envelope_model(noise_file, window=WINDOW, rpm=RPM, false_alarm=0.05))
    background = np.arange(150)  # 300 windows: more than K / alpha = 60, the empirical quantile
    fitted = model.with_background(model.dataset(noise_file, samples=background))
    assert fitted.config["threshold"]["method"] == "empirical"
    held_out = noise_statistics[2 * background.size :]
    alarms = int(np.sum(fitted.decide(held_out) != 0))
    assert within_binomial_99(alarms, len(held_out), 0.05), alarms
    # few windows: the analytic thresholds, scaled by the background's level, never lowered
    few = model.with_background(model.dataset(noise_file, samples=np.arange(5)))
    assert few.config["threshold"]["method"] == "scaled"
    assert all(few.model[family] >= model.model[family] for family in model.model)


def test_lines_shared_between_families_or_near_a_shaft_harmonic_are_excluded():
    orders = fault_orders(bearing("6205"))
    lines, excluded = fault_lines(orders, revolutions=10)
    names = {entry["name"]: entry["near"] for entry in excluded}
    assert "3xBPFO" in names["2xBPFI"]  # 10.83 and 10.75: 2xBPFI keeps no bin of its own
    reach = 0.05 + 0.015 * 2 * orders["bpfi"]  # 2xBPFI's interval: half a cell + the slip
    third = next(line for line in lines["outer"] if line["name"] == "3xBPFO")
    assert all(high <= 2 * orders["bpfi"] - reach + 1e-9 for _, high in third["segments"])
    guard = 2 / 10  # SHAFT_GUARD resolution cells around every shaft harmonic
    for line in (line for group in lines.values() for line in group):
        for low, high in line["segments"]:
            assert all(high <= k - guard + 1e-9 or low >= k + guard - 1e-9 for k in range(1, 20))
    with pytest.raises(ValueError, match="longer window"):
        fault_lines(fault_orders(bearing("6205")), revolutions=2)


def test_the_model_file_round_trips_and_a_tampered_one_is_refused(tmp_path, noise_file):
    model = quiet(envelope_model(noise_file, window=WINDOW, rpm=RPM))
    path = save_checkpoint(tmp_path, model)
    assert path.name == "model.json"
    loaded = quiet(load_checkpoint(tmp_path))
    assert isinstance(loaded, EnvelopeClassifier) and loaded.model == model.model
    dataset = model.dataset(noise_file, samples=np.arange(5))
    np.testing.assert_array_equal(loaded.predict_proba(dataset), model.predict_proba(dataset))
    content = json.loads(path.read_text())
    content["thresholds"]["outer"] = -1.0
    del content["checkpoint_sha256"]  # as written before the checksum: the values are checked
    path.write_text(json.dumps(content))
    with pytest.raises(CheckpointError, match="malformed"):
        load_checkpoint(tmp_path)
    path.write_text("not json")
    with pytest.raises(CheckpointError, match="not JSON"):
        load_checkpoint(tmp_path)


def test_the_command_writes_a_run_directory_and_refuses_bad_input(tmp_path, capsys):
    noise_file = gaussian_noise(tmp_path / "noise.h5", 40)
    out = tmp_path / "run"
    args = ["envelope", "--data", str(noise_file), "--out", str(out), "--false-alarm", "0.05"]
    assert main([*args, "--background", str(noise_file)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["threshold"]["method"] == "scaled"  # 40 background windows < K / alpha
    assert metrics["test"]["samples"] == list(range(20, 40))  # half the recordings held out
    assert metrics["report"]["recordings"]["per_class"]["healthy"]["support"] == 2
    assert sorted(p.name for p in out.iterdir()) == ["confusion.png", "metrics.json", "model.json"]
    assert "per recording" in capsys.readouterr().out

    no_rpm = write_dataset(
        tmp_path / "no_rpm.h5",
        np.random.default_rng(1).standard_normal((4, 1, int(FS))),
        fs=FS,
        labels=[0, 0, 0, 0],
        label_names=["healthy"],
        channels=["y"],
        conditions={},
        config_toml="",
        bearing=bearing("6205"),
    )
    for bad, message in [
        (["--data", str(no_rpm), "--window", "4000"], "condition 'rpm'"),
        (["--data", str(no_rpm)], "condition 'rpm'"),
        (["--data", str(noise_file), "--window", "2rev"], "longer window"),
        (["--data", str(noise_file), "--false-alarm", "0.7"], "false-alarm"),
        (["--data", str(noise_file), "--demodulation", "kurtogram,hilbert"], "--demodulation"),
        (["--data", str(noise_file), "--background", str(no_rpm)], "condition 'rpm'"),
    ]:
        target = tmp_path / "bad"
        assert main(["envelope", *bad, "--out", str(target)]) == 2
        assert message in capsys.readouterr().err
        assert not target.exists()


def test_diagnosis_benchmark_scores_the_envelope_beside_the_trained_methods(tmp_path, capsys):
    noise_file = gaussian_noise(tmp_path / "noise.h5", 20)
    out = tmp_path / "results"
    argv = ["benchmark", "--train", str(noise_file), "--test", str(noise_file)]
    argv += ["--methods", "envelope", "--snr", "0", "--window", "10rev", "--out", str(out)]
    assert main(argv) == 0
    assert sorted(p.name for p in (out / "envelope").iterdir()) == ["model.json", "reports.json"]
    rows = (out / "benchmark.csv").read_text().splitlines()
    assert [row.split(",")[:2] for row in rows[1:]] == [["envelope", "clean"], ["envelope", "0.0"]]
    # healthy noise plus white noise is still healthy noise: the stated rate holds
    assert all(float(row.split(",")[2]) >= 0.85 for row in rows[1:])
    assert "| envelope |" in capsys.readouterr().out


def test_thresholds_rise_as_the_false_alarm_falls_and_are_never_zero():
    cells = [3, 5, 7]
    probabilities = [1e-2, 1e-6, 1e-9, MIN_FALSE_ALARM / 3]  # the per-test share at the floor
    thresholds = [analytic_threshold(cells, p) for p in probabilities]
    assert thresholds[0] > 0 and np.all(np.diff(thresholds) > 0)
    # the threshold is the first grid point where the survival falls to the probability
    for probability, threshold in zip(probabilities, thresholds, strict=True):
        before, at = null_survival(cells, np.arange(0.0, threshold + 0.005, 0.01))[-2:]
        assert at <= probability < before
    # below what double precision resolves: an error, not a threshold of 0
    with pytest.raises(ValueError, match="below what the noise model resolves"):
        analytic_threshold(cells, 1e-16)


@pytest.mark.parametrize("option", ["--false-alarm=1e-14", "--false-alarm=0"])
def test_a_false_alarm_below_the_resolvable_is_refused(tmp_path, capsys, option):
    out = tmp_path / "run"
    code = main(["envelope", "--data", "data/cwru_excerpt.h5", "--out", str(out), option])
    assert code == 2 and not out.exists()
    assert "false-alarm probability must be in [1e-12, 0.5)" in capsys.readouterr().err


def test_an_evidence_false_alarm_below_the_resolvable_is_refused():
    from diagnosis.transfer import TransferConfig

    with pytest.raises(ValueError, match=r"evidence_false_alarm must be in \[1e-12, 0.5\)"):
        TransferConfig("selftrain", evidence_false_alarm=1e-20)


def test_more_harmonics_than_the_band_holds_are_refused_naming_the_option(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        ["envelope", "--data", "data/cwru_excerpt.h5", "--out", str(out), "--harmonics", "20"]
    )
    assert code == 2 and not out.exists()
    error = capsys.readouterr().err
    assert "--harmonics 20: lines up to" in error and "fs/2 = 6000 Hz" in error
    assert "kurtogram" not in error


def test_an_edited_threshold_is_refused_naming_the_file(tmp_path, capsys):
    """Before: model.json had no checksum, and a threshold edited by hand was used as written."""
    run = tmp_path / "run"
    assert main(["envelope", "--data", "data/cwru_excerpt.h5", "--out", str(run)]) == 0
    path = run / "model.json"
    content = json.loads(path.read_text())
    content["thresholds"]["outer"] *= 2
    path.write_text(json.dumps(content, indent=2))
    capsys.readouterr()
    for command in ("evaluate", "predict"):
        assert main([command, "--model", str(run), "--data", "data/cwru_excerpt.h5"]) == 2
        error = capsys.readouterr().err
        assert f"{path}: the model does not match its checksum" in error and "edited" in error
    del content["checkpoint_sha256"]  # a model.json written before the checksum: a warning
    path.write_text(json.dumps(content, indent=2))
    assert quiet(load_checkpoint(run)).model["outer"] == content["thresholds"]["outer"]
    assert f"warning: {path}: no checkpoint_sha256" in capsys.readouterr().err


def test_evaluate_leaves_out_the_background_windows_the_thresholds_came_from(tmp_path, capsys):
    """Before: evaluate on the --background file scored the windows its thresholds were set
    from (the envelope command itself keeps them out)."""
    noise_file = gaussian_noise(tmp_path / "noise.h5", 40)
    out, report = tmp_path / "run", tmp_path / "report.json"
    args = ["--data", str(noise_file), "--background", str(noise_file), "--out", str(out)]
    assert main(["envelope", *args, "--false-alarm", "0.05"]) == 0
    capsys.readouterr()
    argv = ["evaluate", "--model", str(out), "--data", str(noise_file), "--report", str(report)]
    assert main(argv) == 0
    evaluated = json.loads(report.read_text())
    excluded = evaluated.pop("excluded")
    assert excluded["samples"] == list(range(20)) and excluded["windows"] == 20  # 1 s windows
    assert evaluated == json.loads((out / "metrics.json").read_text())["report"]
    assert f"warning: {noise_file}: samples 0, 1, 2, 3" in capsys.readouterr().err


def test_predict_plots_each_recordings_evidence_with_the_fault_lines_marked(
    tmp_path, capsys, monkeypatch
):
    """predict --per-recording --plots DIR: one picture per recording of the real excerpt, its
    spectrum axes marking every line of the envelope model at its order (k BPFO, k BPFI and
    their shaft sidebands, BSF, k 2 BSF and their cage sidebands) and titled with the verdict;
    refused without --per-recording; the folder is written as one unit, an existing one
    replaced only with --overwrite."""
    import diagnosis.plots as plots

    drawn = {}
    draw = plots.plot_recording

    def recorded(path, **kwargs):
        drawn[path.name] = draw(path, **kwargs)
        return drawn[path.name]

    monkeypatch.setattr(plots, "plot_recording", recorded)
    run = tmp_path / "envelope"
    assert main(["envelope", "--data", "data/cwru_excerpt.h5", "--out", str(run)]) == 0
    capsys.readouterr()
    argv = ["predict", "--model", str(run), "--data", "data/cwru_excerpt.h5", "--per-recording"]
    assert main([*argv, "--plots", str(tmp_path / "plots")]) == 0
    table = capsys.readouterr().out.splitlines()[1:]
    recordings = {row.split()[0]: row.split()[3] for row in table}  # id -> predicted
    assert sorted(drawn) == sorted(f"recording_{r}.png" for r in recordings)
    assert all((tmp_path / "plots" / name).stat().st_size > 0 for name in drawn)

    config = json.loads((run / "model.json").read_text())["model"]["config"]
    orders = config["orders"]
    wanted = {
        "1xBPFO": orders["bpfo"],
        "2xBPFO": 2 * orders["bpfo"],
        "1xBPFI+1": orders["bpfi"] + 1,
        "2xBSF": 2 * orders["bsf"],
        "2xBSF-FTF": 2 * orders["bsf"] - orders["ftf"],
    }
    marked_somewhere = {line["name"] for family in config["lines"].values() for line in family}
    assert set(wanted) <= marked_somewhere | {line["name"] for line in config["excluded"]}
    for name, figure in drawn.items():
        spectrum = figure.axes[0]
        marked = {text.get_text(): text.get_position()[0] for text in spectrum.texts}
        for line, order in wanted.items():
            if line in marked_somewhere:
                assert marked[line] == pytest.approx(order)
        verticals = [line.get_xdata()[0] for line in spectrum.lines[1:] if len(line.get_xdata())]
        assert np.isclose(verticals, orders["bpfo"]).any()
        assert f"verdict {recordings[name[len('recording_') : -len('.png')]]}" in (
            spectrum.get_title()
        )

    assert main([*argv[:-1], "--plots", str(tmp_path / "x")]) == 2
    assert "give --per-recording too" in capsys.readouterr().err
    assert main([*argv, "--plots", str(tmp_path / "plots")]) == 2
    assert (
        f"--plots {str(tmp_path / 'plots')!r} exists; pass --overwrite" in capsys.readouterr().err
    )
    assert main([*argv, "--plots", str(tmp_path / "plots"), "--overwrite"]) == 0
    assert sorted(path.name for path in (tmp_path / "plots").iterdir()) == sorted(drawn)


def test_an_unlabelled_file_gets_a_verdict_per_recording_and_no_score(tmp_path, capsys):
    """Before: its windows were scored against "unknown" as a class, every one an error."""
    labelled = gaussian_noise(tmp_path / "noise.h5", 20)
    data = read_dataset(labelled)
    unlabelled = write_dataset(
        tmp_path / "unknown.h5",
        data.signals,
        fs=FS,
        labels=np.zeros(20, dtype=int),
        label_names=["unknown"],
        channels=["y"],
        conditions=data.conditions,
        config_toml="",
        bearing=bearing("6205"),
    )
    out = tmp_path / "run"
    assert main(["envelope", "--data", str(unlabelled), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:4] == ["recording", "windows", "label", "predicted"]
    assert [line.split()[2] for line in lines[1:]] == ["unknown", "unknown"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["report"]["scored"] is False and metrics["report"]["unlabelled_windows"] == 20
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "model.json"]
    # its model says the same per recording, and evaluate has nothing to score
    assert main(["predict", "--model", str(out), "--data", str(unlabelled), "--per-recording"]) == 0
    assert capsys.readouterr().out.splitlines() == lines
    assert main(["evaluate", "--model", str(out), "--data", str(unlabelled)]) == 2
    error = capsys.readouterr().err
    assert "unknown.h5: 20 of 20 windows are unlabelled ('unknown'): there is nothing to score" in (
        error
    )
    assert "`diagnosis predict --per-recording` gives" in error
    assert error.splitlines()[-1].startswith("diagnosis: error: ")  # after noise's speed warning
    groups = tmp_path / "groups.csv"
    groups.write_text("recording,group\n0,a\n")
    args = ["envelope", "--data", str(unlabelled), "--out", str(tmp_path / "g")]
    assert main([*args, "--groups", str(groups)]) == 2
    assert "--groups scores groups of recordings" in capsys.readouterr().err
    assert not (tmp_path / "g").exists()
