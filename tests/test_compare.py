"""`datagen compare`: the signature features read what they name, the distance is zero for a
file against itself and grows with a shift in one feature, and the command's report, outputs
and refusals."""

import json

import numpy as np
import pytest

from datagen.cli import main
from datagen.compare import bootstrap_bound, class_comparison
from datagen.geometry import bearing, bpfo
from datagen.io import write_dataset
from datagen.signature import (
    band_edges,
    feature_names,
    line_heights,
    line_orders,
    order_axis,
    waveform_features,
)

FS = 12000.0
RPM = 1800.0
POINTS = 4000  # one window of 10 revolutions at 1800 rpm
GEOMETRY = bearing("6205-2RS")


def test_line_heights_read_the_spectrum_at_each_characteristic_order():
    orders = order_axis(GEOMETRY)
    lines = line_orders(GEOMETRY)
    ses = np.ones(orders.size)
    at_bpfo = np.argmin(np.abs(orders - lines["BPFO"] * 1.01))  # a line slipped by 1 %
    ses[at_bpfo] = 100.0
    heights = dict(zip(lines, line_heights(ses, orders, lines), strict=True))
    assert heights["BPFO"] == pytest.approx(2.0)
    assert all(value == 0.0 for name, value in heights.items() if name != "BPFO")
    assert orders[-1] > lines["3xBPFI"]


def test_waveform_features_of_noise_and_of_a_tone():
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((20, 8000))
    kurtosis, crest = waveform_features(noise, FS)[:, :2].mean(axis=0)
    assert kurtosis == pytest.approx(3.0, abs=0.1)
    assert 3 < crest < 5
    tone = np.sin(2 * np.pi * 1000.0 * np.arange(8000) / FS)
    features = dict(
        zip(
            feature_names(GEOMETRY, FS)[len(line_orders(GEOMETRY)) :],
            waveform_features(tone, FS),
            strict=True,
        )
    )
    edges = band_edges(FS)
    assert edges[-2] < edges[-1] == FS / 2
    assert features["power 750-1500 Hz"] == pytest.approx(0.0, abs=0.01)  # all of its power
    assert features["power 3000-6000 Hz"] < -60
    assert features["spectral centroid"] == pytest.approx(1000.0 / (FS / 2), rel=0.01)
    assert features["kurtosis"] == pytest.approx(1.5, rel=0.01)  # a sinusoid's
    # a gain cancels
    np.testing.assert_allclose(waveform_features(7 * tone, FS), waveform_features(tone, FS))


def test_the_distance_is_zero_for_a_set_against_itself_and_grows_with_a_shift():
    rng = np.random.default_rng(1)
    groups = np.repeat(np.arange(10), 8)
    real = rng.standard_normal((80, 5)) + rng.standard_normal((10, 5))[groups]
    names = [f"f{i}" for i in range(5)]
    itself = class_comparison(real, real, groups, names)
    assert itself["distance"] == 0.0
    assert itself["interval"][0] == 0.0 < itself["interval"][1]
    assert itself["fits"] and itself["inside"] == itself["of"] == 5
    distances = []
    for shift in (0.5, 1.0, 2.0, 4.0):
        shifted = real.copy()
        shifted[:, 2] += shift * real[:, 2].std()
        row = class_comparison(shifted, real, groups, names)
        distances.append(row["distance"])
    assert np.all(np.diff(distances) > 0)
    assert distances[-1] > itself["interval"][1]
    assert row["outside"] == ["f2"] and not row["fits"]
    assert row["features"]["f2"]["excess"] > 0 == row["features"]["f0"]["excess"]


def test_the_features_outside_are_ranked_farthest_first():
    rng = np.random.default_rng(3)
    groups = np.repeat(np.arange(10), 8)
    real = rng.standard_normal((80, 4))
    sim = real.copy()
    sim[:, 1] += 3.0  # beyond the range
    sim[:, 3] -= 12.0  # far beyond it, on the low side
    row = class_comparison(sim, real, groups, [f"f{i}" for i in range(4)])
    assert row["outside"] == ["f3", "f1"]
    width = np.subtract(*np.percentile(real[:, 3], (95, 5)))
    low = np.percentile(real[:, 3], 5)
    expected = (low - np.median(sim[:, 3])) / width
    assert row["features"]["f3"]["excess"] == pytest.approx(expected)


def test_the_bootstrap_needs_two_recordings():
    real = np.random.default_rng(2).standard_normal((6, 3))
    assert bootstrap_bound(real, np.zeros(6), np.random.default_rng(0)) is None


def signals(fault, n, seed):
    """n windows of noise, an outer fault adding resonance bursts at BPFO (y channel)."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 1, POINTS))
    if fault == "outer":
        t = np.arange(160) / FS
        burst = 8 * np.exp(-1500 * t) * np.sin(2 * np.pi * 3000 * t)
        period = FS / bpfo(GEOMETRY, RPM / 60)
        for row in x:
            for start in np.arange(rng.uniform(0, period), POINTS - burst.size, period):
                row[0, int(start) : int(start) + burst.size] += burst
    return x


def write(path, classes, fs=FS, name="6205-2RS", recordings=True, seed=0, config=""):
    """A dataset of 6 samples per class; `recordings`: 3 recordings of each class."""
    names = ["healthy", "inner", "outer", "ball"]
    x = np.concatenate([signals(fault, 6, seed + i) for i, fault in enumerate(classes)])
    labels = np.repeat([names.index(fault) for fault in classes], 6)
    conditions = {"rpm": (np.full(labels.size, RPM), "rpm")}
    if recordings:
        conditions["recording"] = (np.arange(labels.size) // 2, "1")
    return write_dataset(
        path,
        x,
        fs=fs,
        labels=labels,
        label_names=names,
        channels=["y"],
        conditions=conditions,
        config_toml=config,
        bearing=bearing(name),
    )


@pytest.mark.slow
def test_a_file_against_itself_fits_and_a_class_in_one_file_is_reported(tmp_path, capsys):
    real = write(tmp_path / "real.h5", ["healthy", "outer"])
    sim = write(tmp_path / "sim.h5", ["healthy", "outer", "ball"], recordings=False, seed=10)
    out = tmp_path / "report"
    assert main(["compare", str(real), str(real), "--out", str(out)]) == 0
    report = json.loads((out / "compare.json").read_text())
    for row in report["classes"].values():
        assert row["distance"] == 0.0 and row["fits"]
        assert row["inside"] == row["of"] == len(report["features"]) == 28
        assert row["real_recordings"] == 3 and row["sim_windows"] == row["real_windows"] == 6
    assert sorted(path.name for path in out.iterdir()) == [
        "compare.json",
        "compare.txt",
        "compare_healthy.png",
        "compare_outer.png",
    ]
    assert (out / "compare_outer.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert capsys.readouterr().out.startswith((out / "compare.txt").read_text())

    assert main(["compare", str(sim), str(real), "--out", str(out)]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert main(["compare", str(sim), str(real), "--out", str(out), "--overwrite"]) == 0
    text = capsys.readouterr().out
    assert "ball: in the sim file only, not compared" in text
    report = json.loads((out / "compare.json").read_text())
    assert report["sim_only"] == ["ball"] and report["real_only"] == []
    assert list(report["classes"]) == ["healthy", "outer"]
    outer = report["classes"]["outer"]
    assert outer["distance"] > 0 and outer["sim_windows"] == 6
    # the simulated file's outer class has the real one's BPFO line, healthy has none
    bpfo_line = outer["features"]["SES BPFO"]
    assert bpfo_line["inside"] and bpfo_line["real_low"] > 0.5
    assert report["classes"]["healthy"]["features"]["SES BPFO"]["real_high"] < 0.5


@pytest.mark.parametrize(
    "sim_options, reason",
    [
        ({"name": "6203-2RS"}, "different bearings"),
        ({"fs": 2 * FS}, "different sampling rates"),
        ({"classes": ["inner", "ball"]}, "no common class"),
    ],
)
def test_files_that_cannot_be_compared_exit_2_naming_both(tmp_path, capsys, sim_options, reason):
    real = write(tmp_path / "real.h5", ["healthy", "outer"])
    classes = sim_options.pop("classes", ["healthy", "outer"])
    sim = write(tmp_path / "sim.h5", classes, recordings=False, **sim_options)
    out = tmp_path / "report"
    assert main(["compare", str(sim), str(real), "--out", str(out)]) == 2
    stderr = capsys.readouterr().err
    assert stderr.startswith("datagen: error: ") and stderr.count("\n") == 1
    assert str(sim) in stderr and str(real) in stderr and reason in stderr
    assert not out.exists()


def test_a_simulated_file_given_as_the_real_one_is_refused(tmp_path, capsys):
    real = write(tmp_path / "real.h5", ["healthy", "outer"], config='[import]\nsource = "x"\n')
    sim = write(tmp_path / "sim.h5", ["healthy", "outer"], recordings=False, config=GENERATED)
    out = tmp_path / "report"
    assert main(["compare", str(real), str(sim), "--out", str(out)]) == 2
    stderr = capsys.readouterr().err
    assert "the real file was written by datagen generate" in stderr and str(sim) in stderr
    assert not out.exists()


GENERATED = "[dataset]\nsamples = 12\nseed = 0\n"
"""The config of a file `datagen generate` wrote (its [dataset] section)."""
