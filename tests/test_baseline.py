"""Healthy-baseline mode (datagen/baseline.py, `datagen generate --background`): the path
estimate, which segments are used and held out, samples built on the used segments only, the
refusals, and `diagnosis transfer` keeping the segments out of its test set."""

import contextlib
import io
import json

import numpy as np
import pytest
from scipy import signal as sps

import datagen.baseline as baseline_module
from datagen.baseline import (
    BASELINE_ATTR,
    BaselineError,
    apply_path,
    ar_path,
    at_speed,
    choose_segments,
    path_peak,
)
from datagen.cli import main
from datagen.geometry import bearing
from datagen.io import read_dataset
from datagen.sensor import resonance_filter
from diagnosis.importers import Recording, write_recordings

FS = 12000.0
RESONANCE = 3100.0


def machine(rng, seconds: float, rpm: float = 1750.0) -> np.ndarray:
    """A healthy machine at the housing: broadband forcing through a 3.1 kHz resonance, plus
    shaft and electrical tones (which the path estimate must not mistake for resonances)."""
    n = int(seconds * FS)
    b, a = resonance_filter(RESONANCE, 0.03, FS)
    t = np.arange(n) / FS
    ringing = sps.lfilter(b, a, rng.standard_normal(n))
    tones = 0.5 * np.cos(2 * np.pi * rpm / 60 * t) + 0.3 * np.cos(2 * np.pi * 120 * t)
    return ringing / ringing.std() + tones


def write_real(path, healthy_recordings=(1, 2), seconds=3.0):
    """An imported-like real file: healthy recordings with the given ids, one inner and one
    outer recording; 1 s samples at 12 kHz of a 6205."""
    rng = np.random.default_rng(0)
    recordings = [
        Recording(machine(rng, seconds), FS, "healthy", 1750.0, rid) for rid in healthy_recordings
    ]
    recordings += [
        Recording(3 * machine(rng, seconds), FS, "inner", 1750.0, 90),
        Recording(3 * machine(rng, seconds), FS, "outer", 1750.0, 91),
    ]
    return write_recordings(path, recordings, bearing=bearing("6205"), source="test")


def generate(argv) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = main(argv)
    return status, stdout.getvalue(), stderr.getvalue()


def options(real, out, *extra):
    return [
        "generate",
        "--config",
        "configs/generic.toml",
        "--match",
        str(real),
        "--background",
        str(real),
        "--out",
        str(out),
        "--samples",
        "12",
        "--workers",
        "1",
        "--set",
        "simulation.settle=0.05",
        *extra,
    ]


def test_the_path_estimate_finds_the_housing_resonance_and_not_the_tones():
    x = machine(np.random.default_rng(1), 4.0).reshape(4, -1)
    a = ar_path(x, FS)
    assert a[0] == 1 and a.size == baseline_module.AR_ORDER + 1
    assert abs(path_peak(a, FS) - RESONANCE) < 0.05 * RESONANCE
    # the estimated path rings at the resonance when struck
    response = apply_path(np.r_[0.0, 1.0, np.zeros(4095)], a)
    freqs = np.fft.rfftfreq(response.size, 1 / FS)
    peak = freqs[np.argmax(np.abs(np.fft.rfft(response)))]
    assert abs(peak - RESONANCE) < 0.05 * RESONANCE


def test_segments_split_in_time_for_one_recording_and_by_recording_otherwise():
    names = ["healthy", "inner"]
    labels = np.array([0, 0, 0, 0, 0, 1])
    one = np.array([7, 7, 7, 7, 7, 8])
    offsets = np.array([4.0, 0.0, 1.0, 3.0, 2.0, 0.0])
    used, held, ids, split = choose_segments(labels, names, one, offsets)
    assert (used, held, ids, split) == ([1, 2], [0, 3, 4], (7,), "time")  # first 2 s of 5
    several = np.array([1, 1, 2, 2, 3, 8])
    used, held, ids, split = choose_segments(labels, names, several, offsets)
    assert (used, held, ids, split) == ([0, 1], [2, 3, 4], (1,), "recording")
    used, held, ids, _ = choose_segments(labels, names, several, offsets, ["3", "2.0"])
    assert (used, held, ids) == ([2, 3, 4], [0, 1], (3, 2))
    with pytest.raises(BaselineError, match="would use every healthy recording"):
        choose_segments(labels, names, several, offsets, ["1", "2", "3"])
    with pytest.raises(BaselineError, match="5, 8: not healthy recordings"):
        choose_segments(labels, names, several, offsets, ["5", "8"])
    with pytest.raises(BaselineError, match="no 'healthy' samples"):
        choose_segments(labels[5:], names, several[5:], offsets[5:])


def test_samples_are_built_on_the_used_segments_only(tmp_path, monkeypatch):
    real = write_real(tmp_path / "real.h5", healthy_recordings=(1, 2))
    read = []
    original = baseline_module.read_signals

    def recording_reads(node, start, stop, where):
        read.extend(range(start, stop))
        return original(node, start, stop, where)

    monkeypatch.setattr(baseline_module, "read_signals", recording_reads)
    out = tmp_path / "sim.h5"
    status, stdout, stderr = generate(options(real, out))  # --background-speed segment
    assert status == 0, stderr
    data = read_dataset(real)
    sim = read_dataset(out)
    record = json.loads(sim.attrs[BASELINE_ATTR])
    healthy = np.flatnonzero(data.labels == data.label_names.index("healthy"))
    first_recording = healthy[data.conditions["recording"][0][healthy] == 1]
    assert record["samples"] == first_recording.tolist() == sorted(read)  # nothing else read
    assert set(record["held_out"]) == set(healthy) - set(first_recording)
    assert record["recordings"] == ["1"] and record["split"] == "recording"
    used_signal = data.signals[first_recording, 0].reshape(-1)  # the recording, joined
    names = np.array(sim.label_names)[sim.labels]
    assert {"healthy", "inner", "outer"} <= set(names)
    for k in range(len(sim.labels)):
        c = {name: values[k] for name, (values, _) in sim.conditions.items()}
        assert c["baseline_sample"] in record["samples"]
        start = round(c["baseline_offset_s"] * FS)
        segment = used_signal[start : start + sim.shape[2]]
        if names[k] == "healthy":  # the real segment itself
            np.testing.assert_array_equal(sim.signals[k, 0], segment)
        else:  # the segment plus the bearing at the drawn ratio
            fault = sim.signals[k, 0].astype(float) - segment
            ratio = 20 * np.log10(np.sqrt(np.mean(fault**2) / np.mean(segment.astype(float) ** 2)))
            assert ratio == pytest.approx(c["background_ratio_db"], abs=0.05)
            assert c["rpm"] == 1750.0  # the segment's speed


def test_at_speed_moves_the_shaft_lines_and_keeps_the_fixed_ones():
    t = np.arange(int(FS)) / FS
    rng = np.random.default_rng(3)
    noise = 0.05 * rng.standard_normal(t.size)
    shaft = sum(np.cos(2 * np.pi * k * 30.0 * t + k) / k for k in range(1, 9))
    supply = 0.4 * np.cos(2 * np.pi * 97.0 * t)  # a fixed line, not a shaft harmonic
    moved = at_speed((shaft + supply + noise)[None], FS, 1800.0, 1620.0)[0]
    amplitude = 2 * np.abs(np.fft.rfft(moved)) / t.size  # 1 Hz bins
    for k in range(1, 9):
        assert amplitude[round(27 * k)] == pytest.approx(1 / k, rel=0.02)  # at 27 Hz x k
        assert amplitude[30 * k] < 0.01  # gone from 30 Hz x k
    assert amplitude[97] == pytest.approx(0.4, rel=0.02)
    # away from the lines the segment is itself: but for the noise's rare peaks near a shaft
    # harmonic (LINE_HEIGHT's 0.2 % of the bins searched), the noise stays as it was
    lines = np.zeros(amplitude.size, bool)
    for f in [*(30 * np.arange(1, 9)), *(27 * np.arange(1, 9))]:
        lines[f - 1 : f + 2] = True
    original = np.fft.rfft(shaft + supply + noise)
    changed = ~np.isclose(np.fft.rfft(moved), original, atol=1e-6)
    assert changed[~lines].sum() <= 0.002 * lines.size
    np.testing.assert_array_equal(at_speed(noise[None], FS, 1800.0, 1800.0)[0], noise)


def test_samples_take_drawn_speeds_with_the_segments_moved_there(tmp_path):
    rng = np.random.default_rng(4)
    t = np.arange(int(3 * FS)) / FS
    comb = sum(0.3 * np.cos(2 * np.pi * k * 1750 / 60 * t + k) for k in range(1, 41))
    recordings = [
        Recording(machine(rng, 3.0) + comb, FS, label, 1750.0, rid)
        for label, rid in [("healthy", 1), ("healthy", 2), ("inner", 90), ("outer", 91)]
    ]
    real = write_recordings(tmp_path / "real.h5", recordings, bearing=bearing("6205"), source="t")
    out = tmp_path / "sim.h5"
    status, _, stderr = generate(options(real, out, "--background-speed", "drawn"))
    assert status == 0, stderr
    sim = read_dataset(out)
    assert json.loads(sim.attrs[BASELINE_ATTR])["speed"] == "drawn"
    rpm = sim.conditions["rpm"][0]
    assert 1715 <= rpm.min() < rpm.max() <= 1785 and np.unique(rpm).size == rpm.size
    names = np.array(sim.label_names)[sim.labels]
    assert "healthy" in names
    for k in np.flatnonzero(names == "healthy"):  # the machine's lines, moved or kept
        amplitude = np.abs(np.fft.rfft(sim.signals[k, 0]))  # 1 Hz bins
        tenth = 10 * 1750 / 60  # the 10th shaft harmonic moves by up to 6 Hz
        near = np.arange(round(tenth) - 10, round(tenth) + 11)
        assert near[np.argmax(amplitude[near])] == pytest.approx(10 * rpm[k] / 60, abs=1)
        assert np.argmax(amplitude[110:131]) + 110 == 120  # the supply's line: kept


@pytest.mark.parametrize(
    "change, fragment",
    [
        ("no healthy", "no 'healthy' samples"),
        ("other fs", "sampled at 24000 Hz"),
        ("every recording", "would use every healthy recording"),
        ("unknown recording", "7: not healthy recordings"),
    ],
)
def test_an_unusable_background_exits_2_naming_the_file_and_writes_nothing(
    tmp_path, change, fragment
):
    real = write_real(tmp_path / "real.h5")
    background = real
    extra = []
    if change == "no healthy":
        background = tmp_path / "faults.h5"
        rng = np.random.default_rng(2)
        write_recordings(
            background,
            [Recording(machine(rng, 2.0), FS, "inner", 1750.0, 5)],
            bearing=bearing("6205"),
            source="test",
        )
    elif change == "other fs":
        background = tmp_path / "fast.h5"
        rng = np.random.default_rng(3)
        write_recordings(
            background,
            [Recording(machine(rng, 2.0), 2 * FS, "healthy", 1750.0, 5)],
            bearing=bearing("6205"),
            source="test",
        )
    elif change == "every recording":
        extra = ["--background-recordings", "1,2"]
    else:
        extra = ["--background-recordings", "1,7"]
    argv = options(real, tmp_path / "out.h5", *extra)
    argv[argv.index("--background") + 1] = str(background)
    status, _, stderr = generate(argv)
    assert status == 2
    assert stderr.count("\n") == 1 and fragment in stderr and str(background) in stderr, stderr
    assert not list(tmp_path.glob("out.h5*"))


@pytest.mark.slow
def test_transfer_keeps_the_background_segments_out_of_its_test_set(tmp_path, one_torch_thread):
    from diagnosis.config import TrainConfig
    from diagnosis.transfer import TransferConfig, transfer

    real = write_real(tmp_path / "real.h5", healthy_recordings=(4,), seconds=4.0)
    source = tmp_path / "sim.h5"
    status, _, stderr = generate(options(real, source, "--samples", "16"))
    assert status == 0, stderr
    record = json.loads(read_dataset(source).attrs[BASELINE_ATTR])
    assert record["split"] == "time" and len(record["samples"]) == 2  # 2 of 4 s
    training = TrainConfig(model="resnet1d", input="order", window=2048, epochs=1, batch_size=8)
    metrics = transfer(source, real, tmp_path / "run", TransferConfig("none", training, members=1))
    assert metrics["test"]["background_samples"] == record["samples"]
    assert not set(metrics["test"]["samples"]) & set(record["samples"])
    assert set(record["held_out"]) <= set(metrics["test"]["samples"])


@pytest.mark.slow
def test_evaluate_leaves_out_the_segments_the_training_file_was_built_on(tmp_path, capsys):
    """Before: evaluate scored the real healthy segments the model's training file is made of."""
    from diagnosis.cli import main as diagnosis

    real = write_real(tmp_path / "real.h5", healthy_recordings=(4,), seconds=4.0)
    source = tmp_path / "sim.h5"
    status, _, stderr = generate(options(real, source, "--samples", "16"))
    assert status == 0, stderr
    used = json.loads(read_dataset(source).attrs[BASELINE_ATTR])["samples"]
    run, report = tmp_path / "rf", tmp_path / "report.json"
    train = ["train", "--data", source, "--out", run, "--model", "rf", "--window", 2048]
    assert diagnosis([str(arg) for arg in train]) == 0
    capsys.readouterr()
    evaluate = ["evaluate", "--model", run, "--data", real, "--report", report]
    assert diagnosis([str(arg) for arg in evaluate]) == 0
    excluded = json.loads(report.read_text())["excluded"]
    windows = 5 * len(used)  # 5 windows of 2048 points in a 1 s sample
    assert excluded["samples"] == used and excluded["windows"] == windows
    assert json.loads(report.read_text())["per_class"]["healthy"]["support"] == 5 * (4 - 2)
    assert (
        f"warning: {real}: samples {', '.join(map(str, used))} ({windows} windows) are the "
        "healthy segments the model was made from: not scored"
    ) in capsys.readouterr().err
