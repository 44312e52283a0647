"""`datagen generate --match REAL.h5`: the values taken from a real dataset file, their
precedence, the written file, resume and the error paths."""

import hashlib
import json
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from datagen.cli import main
from datagen.config import build_spec, load_config, output_channels
from datagen.dataset import write_range
from datagen.faults import FAULTS
from datagen.generator import dataset_spec
from datagen.geometry import bearing
from datagen.io import read_dataset, write_dataset
from datagen.match import RESONANCE_BAND, RPM_MARGIN, as_overrides, matched
from diagnosis.importers import MFPT_BEARING, Recording, write_recordings

from .test_dataset import content, partial_of
from .test_generator import run, set_options

ROOT = Path(__file__).resolve().parents[1]
EXCERPT = ROOT / "data" / "cwru_excerpt.h5"
FS = 12000.0
SPEEDS = {"healthy": 1797.0, "inner": 1772.0, "outer": 1750.0, "ball": 1720.0}
CLASSES = ["healthy", "inner", "outer", "ball"]
FAST = ["simulation.duration=0.1", "simulation.settle=0.05", "dataset.batch=4"]
"""Short samples (0.1 s after 0.05 s of settling), written 4 per batch."""


def real_like(path, *, geometry=None, labels=SPEEDS, label_names=None, fs=FS, channel="y"):
    """A file as `diagnosis import` writes it: one recording (2 samples of 600 points) per
    label at its speed, 6205 bearing unless `geometry`."""
    rng = np.random.default_rng(0)
    recordings = [
        Recording(signal=rng.normal(size=1200), fs=fs, label=label, rpm=rpm, recording=number)
        for number, (label, rpm) in enumerate(labels.items(), start=1)
    ]
    return write_recordings(
        path,
        recordings,
        bearing=geometry or bearing("6205"),
        source="test",
        length=600,
        label_names=label_names or list(labels),
        channel=channel,
    )


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    return real_like(tmp_path_factory.mktemp("real") / "cwru.h5")


def generate(out, *options) -> tuple[int, str]:
    return run(["generate", "--out", str(out), "--samples", "8", *set_options(FAST), *options])


def resolved(path) -> dict:
    """The config `generate` resolves for `--match path` (defaults, FAST, 8 samples)."""
    return load_config(None, as_overrides(matched(path)) + FAST + ["dataset.samples=8"])


# --- the values ---------------------------------------------------------------------------


def test_values_of_a_cwru_like_file(real):
    values = matched(real)
    keys = ("rig.path_cepstrum", "rig.fs", "rig.kurtosis", "rig.line_share")
    rig = {key: values.pop(key) for key in keys}
    assert rig["rig.fs"] == FS and len(rig["rig.path_cepstrum"]) > 2
    # white noise: a flat envelope (the cepstrum's c[1..] near 0) and Gaussian kurtosis
    assert np.abs(rig["rig.path_cepstrum"][1:]).max() < 0.1
    assert len(rig["rig.kurtosis"]) == 21 and 2.5 < np.median(rig["rig.kurtosis"]) < 3.5
    assert rig["rig.line_share"] == [0.0] * 21  # and no lines
    assert values == {
        "bearing.name": "6205-2RS",
        "simulation.fs": FS,
        "simulation.channels": ["y"],
        "randomize.rpm": [1685.0, 1833.0],  # 1720 x 0.98, 1797 x 1.02, rounded outwards
        "randomize.resonance_frequency": [1500.0, 4800.0],  # default [1500, 5000], 0.4 fs
        "dataset.classes": CLASSES,  # no compound
        "match.file": "cwru.h5",
        "match.sha256": hashlib.sha256(real.read_bytes()).hexdigest(),
    }
    low, high = values["randomize.rpm"]
    assert low <= min(SPEEDS.values()) * (1 - RPM_MARGIN)
    assert high >= max(SPEEDS.values()) * (1 + RPM_MARGIN)
    assert values["randomize.resonance_frequency"][1] == RESONANCE_BAND * FS
    resolved = load_config(None, as_overrides(values))
    assert build_spec(resolved, "healthy").geometry == bearing("6205")
    assert output_channels(resolved) == ("y",)


def test_classes_follow_the_simulator_order_and_skip_unknown_labels(tmp_path):
    labels = {"ball": 1730.0, "misaligned": 1750.0, "outer": 1760.0, "healthy": 1797.0}
    values = matched(real_like(tmp_path / "real.h5", labels=labels))
    assert values["dataset.classes"] == ["healthy", "outer", "ball"]
    # label names without samples are not classes of the file
    names = ["healthy", "inner", "outer", "ball"]
    values = matched(real_like(tmp_path / "two.h5", labels={"outer": 1.0e3}, label_names=names))
    assert values["dataset.classes"] == ["outer"]


def test_unlabelled_recordings_match_every_class_the_simulator_has(tmp_path):
    # an unknown sample may be any class: all of them, whatever the labelled ones are
    for labels in ({"unknown": 1750.0}, {"outer": 1750.0, "unknown": 1760.0}):
        values = matched(real_like(tmp_path / f"{len(labels)}.h5", labels=labels))
        assert values["dataset.classes"] == list(FAULTS)


def test_class_weights_of_the_config_are_kept_by_name(real):
    sections = load_config(None, ["dataset.class_weights=[1, 2, 3, 4, 5]"])
    assert matched(real, sections)["dataset.class_weights"] == [1.0, 2.0, 3.0, 4.0]


def test_a_non_catalogue_bearing_is_given_by_its_geometry(tmp_path):
    values = matched(real_like(tmp_path / "mfpt.h5", geometry=MFPT_BEARING))
    assert values["bearing.n_balls"] == 8 and values["bearing.name"] == "MFPT NICE"
    assert build_spec(load_config(None, as_overrides(values)), "healthy").geometry == MFPT_BEARING


def test_geometry_keys_and_hertz_constant_of_the_config_do_not_leak(real):
    sections = load_config(ROOT / "configs" / "paper_er16k.toml", ["bearing.hertz_constant=1e9"])
    assert sections["bearing"]["radial_clearance"] == 5e-6  # a geometry key of ER-16K
    values = matched(real, sections)
    resolved = load_config(ROOT / "configs" / "paper_er16k.toml", as_overrides(values))
    spec = build_spec(resolved, "healthy")
    assert spec.geometry == bearing("6205")
    assert spec.hertz_constant == pytest.approx(values["bearing.hertz_constant"])
    assert values["bearing.hertz_constant"] > 1e9


def test_resonances_are_kept_where_the_band_allows(tmp_path):
    values = matched(real_like(tmp_path / "fast.h5", fs=48000.0))
    assert values["simulation.fs"] == 48000.0 and "randomize.resonance_frequency" not in values


def test_the_bundled_cwru_excerpt():
    values = matched(EXCERPT, load_config(ROOT / "configs" / "cwru_6205.toml"))
    assert values["bearing.name"] == "6205-2RS" and values["simulation.fs"] == 12000.0
    assert values["simulation.channels"] == ["y"] and values["dataset.classes"] == CLASSES
    rpm = read_dataset(EXCERPT, load_signals=False).conditions["rpm"][0]
    low, high = values["randomize.rpm"]
    assert low < rpm.min() * (1 - RPM_MARGIN / 2) and high > rpm.max() * (1 + RPM_MARGIN / 2)
    resolved = load_config(ROOT / "configs" / "cwru_6205.toml", as_overrides(values))
    assert dataset_spec(resolved).classes == tuple(CLASSES)


# --- the command --------------------------------------------------------------------------


def test_generate_match_writes_the_matched_dataset(real, tmp_path):
    out = tmp_path / "sim.h5"
    status, stdout = generate(out, "--match", str(real))
    assert status == 0
    line = stdout.splitlines()[0]
    assert line.startswith(f"--match {real} (sha256 ")
    assert 'bearing.name = "6205-2RS"' in line and "randomize.rpm = [1685.0, 1833.0]" in line
    data = read_dataset(out)
    assert data.fs == FS and data.channels == ["y"] and data.bearing == bearing("6205")
    assert data.label_names == CLASSES and data.signals.shape == (8, 1, 1200)
    rpm = data.conditions["rpm"][0]
    assert np.all((rpm >= 1685.0) & (rpm <= 1833.0))
    stored = tomllib.loads(data.config)
    assert stored["randomize"]["rpm"] == [1685.0, 1833.0] and stored["simulation"]["fs"] == FS
    assert stored["match"] == {"file": "cwru.h5", "sha256": matched(real)["match.sha256"]}
    # the stored config alone gives the same resolved config
    (tmp_path / "stored.toml").write_text(data.config)
    assert load_config(tmp_path / "stored.toml") == resolved(real)


def test_set_wins_over_match(real, tmp_path):
    out = tmp_path / "sim.h5"
    options = ["--match", str(real), "--set", "randomize.rpm=[1000.0, 1100.0]"]
    status, stdout = generate(out, *options, "--set", 'dataset.classes=["inner", "outer"]')
    assert status == 0
    assert stdout.splitlines()[0].endswith("; replaced by --set: randomize.rpm, dataset.classes")
    data = read_dataset(out, load_signals=False)
    rpm = data.conditions["rpm"][0]
    assert np.all((rpm >= 1000.0) & (rpm <= 1100.0)) and data.label_names == ["inner", "outer"]
    assert data.fs == FS  # the other matched values stay


def interrupt(sections, out):
    """Write the first batch (4 samples) of the 8 of `sections`, then stop as if killed."""

    def stop(done, _):
        if done >= 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_range(dataset_spec(sections), out, 0, 0, 8, progress=stop)
    assert partial_of(out).exists() and not out.exists()


def test_resume_continues_a_matched_run(real, tmp_path):
    sections = resolved(real)
    out = tmp_path / "sim.h5"
    interrupt(sections, out)
    status, stdout = generate(out, "--match", str(real), "--resume", "--workers", "1")
    assert status == 0 and "resumed after 4, " in stdout
    reference = tmp_path / "reference.h5"
    assert generate(reference, "--match", str(real))[0] == 0
    assert content(out) == content(reference)


def test_resume_refuses_a_run_matched_to_another_file(real, tmp_path, capsys):
    other = real_like(tmp_path / "cwru.h5")  # the same values, other bytes
    with h5py.File(other, "r+") as file:
        file.attrs["note"] = "changed"
    assert matched(other)["match.sha256"] != matched(real)["match.sha256"]
    sections = resolved(real)
    out = tmp_path / "sim.h5"
    interrupt(sections, out)
    status, _ = generate(out, "--match", str(other), "--resume")
    assert status == 2 and "match.sha256 " in capsys.readouterr().err and not out.exists()


def test_help_documents_match(capsys):
    with pytest.raises(SystemExit):
        main(["generate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--match REAL.h5" in text and "(+/- 2 %)" in text


# --- errors -------------------------------------------------------------------------------


def _missing(path):
    return path.with_name("absent.h5")


def _not_hdf5(path):
    path.write_text("rpm,label\n1750,inner\n")
    return path


def _no_schema(path):
    with h5py.File(path, "w") as file:
        file["signals"] = np.zeros((1, 1, 10))
    return path


def _no_rpm(path):
    write_dataset(
        path,
        np.zeros((2, 1, 100)),
        fs=FS,
        labels=[0, 1],
        label_names=["healthy", "inner"],
        channels=["y"],
        conditions={"load_hp": (np.zeros(2), "hp")},
        config_toml="",
        bearing=bearing("6205"),
    )
    return path


def _unknown_bearing(path):
    real_like(path)
    with h5py.File(path, "r+") as file:
        file.attrs["bearing"] = json.dumps({"name": "mystery 7"})
    return path


def _no_class(path):
    return real_like(path, labels={"misaligned": 1750.0, "looseness": 1760.0})


def _no_channel(path):
    return real_like(path, channel="tachometer")


@pytest.mark.parametrize(
    "make, fragments",
    [
        (_missing, ["no such file", "expected a dataset file"]),
        (_not_hdf5, ["cannot open as HDF5", "expected a dataset file"]),
        (_no_schema, ["missing attribute 'schema_version'", "expected a dataset file"]),
        (_no_rpm, ["no 'rpm' condition", "expected conditions/rpm"]),
        (_unknown_bearing, ["attribute 'bearing' is not a bearing", "expected a dataset"]),
        (_no_class, ["no label names a simulator class", "misaligned", "expected some of"]),
        (_no_channel, ["no channel the simulator has", "tachometer", "expected some of x, y"]),
    ],
)
def test_unusable_files_exit_2_naming_the_file(tmp_path, capsys, make, fragments):
    source = tmp_path / "source"
    source.mkdir()
    path = make(source / "real.h5")
    out = tmp_path / "out"
    out.mkdir()
    status, _ = generate(out / "sim.h5", "--match", str(path))
    stderr = capsys.readouterr().err
    assert status == 2
    assert stderr.startswith("datagen: error: ") and stderr.count("\n") == 1, stderr
    assert str(path) in stderr
    for fragment in fragments:
        assert fragment in stderr, stderr
    assert list(out.iterdir()) == []
