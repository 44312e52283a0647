"""Data safety (issue 13): damaged files are detected and named, files are portable, model files
load no code, and training refuses what cannot train."""

import os
import pickle
import shutil
import subprocess

import h5py
import numpy as np
import pytest
import skops.io

from datagen.cli import main as datagen
from datagen.config import load_config
from datagen.dataset import write_range
from datagen.generator import dataset_spec
from datagen.geometry import bearing
from datagen.io import DatasetError, read_dataset, write_dataset
from diagnosis.baselines import make_baseline
from diagnosis.checkpoint import (
    SKLEARN_FILE,
    SKLEARN_TRUSTED_TYPES,
    checkpoint_dict,
    load_checkpoint,
    save_checkpoint,
)
from diagnosis.cli import main as diagnosis
from diagnosis.data import WindowDataset

TINY = [
    "simulation.duration=0.1",
    "simulation.fs=12000",
    "simulation.settle=0.05",
    'dataset.classes=["healthy", "outer"]',
    "dataset.samples=8",
    "dataset.seed=0",
    "dataset.batch=2",
]
"""8 samples of 2 channels x 1200 points (about 10 kB a chunk), written 2 at a time."""
WINDOW = "256"


def write_records(path, signals, labels, conditions=None, **options):
    """`write_dataset` of one-channel records at 12 kHz, classes healthy, inner, outer."""
    return write_dataset(
        path,
        signals,
        fs=12000.0,
        labels=labels,
        label_names=["healthy", "inner", "outer"],
        channels=["y"],
        conditions=conditions or {},
        config_toml="",
        bearing=bearing("6205"),
        **options,
    )


def generate(path, *options):
    assert datagen(["generate", *[f"--set={o}" for o in TINY], "--out", str(path), *options]) == 0
    return path


def train_model(data, run, *options, model="rf") -> int:
    """`diagnosis train` on 256-point windows (default: a random forest, fast): the exit
    status."""
    arguments = ["--data", str(data), "--out", str(run), "--model", model, "--window", WINDOW]
    return diagnosis(["train", *arguments, *options])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return generate(tmp_path_factory.mktemp("tiny") / "tiny.h5")


@pytest.fixture(scope="module")
def forest(tiny, tmp_path_factory):
    """A random forest trained on the tiny file (the model the corrupted files are shown)."""
    run = tmp_path_factory.mktemp("forest") / "rf"
    assert train_model(tiny, run) == 0
    return run


def chunk_spans(path) -> list[tuple[int, int]]:
    """(byte offset, size) in the file of each sample's chunk of /signals, by sample."""
    with h5py.File(path, "r") as file:
        node = file["signals"]
        infos = [node.id.get_chunk_info(i) for i in range(node.id.get_num_chunks())]
    return [(info.byte_offset, info.size) for info in sorted(infos, key=lambda i: i.chunk_offset)]


def corrupted_copy(path, offset: int, target):
    """A copy of `path` with the byte at `offset` changed."""
    shutil.copyfile(path, target)
    with open(target, "r+b") as stream:
        stream.seek(offset)
        byte = stream.read(1)[0]
        stream.seek(offset)
        stream.write(bytes([byte ^ 0x5A]))
    return target


# --- corruption is detected and named ------------------------------------------------------


def test_byte_damage_in_any_sample_is_detected_and_named(tiny, forest, tmp_path, capsys):
    spans = chunk_spans(tiny)
    assert len(spans) == 8
    rng = np.random.default_rng(13)
    samples = rng.choice(8, size=4, replace=False)
    for sample in samples:
        start, size = spans[sample]
        offset = int(start + rng.integers(size))
        damaged = corrupted_copy(tiny, offset, tmp_path / f"damaged_{offset}.h5")
        named = f"{damaged}: sample {sample} is damaged"
        with pytest.raises(DatasetError, match=named):
            read_dataset(damaged)
        windows = WindowDataset(damaged, window=int(WINDOW))
        with pytest.raises(DatasetError, match=named):
            windows[int(np.flatnonzero(windows.samples == sample)[0])]
        capsys.readouterr()
        assert datagen(["inspect", "--verify", str(damaged)]) == 2
        assert named in capsys.readouterr().err
        assert diagnosis(["evaluate", "--model", str(forest), "--data", str(damaged)]) == 2
        output = capsys.readouterr()
        assert named in output.err and output.out == ""  # never a report
        run = tmp_path / f"run_{offset}"
        assert train_model(damaged, run) == 2
        assert named in capsys.readouterr().err and not run.exists()


def test_a_damage_found_in_a_loader_worker_is_named_on_one_line(tiny, tmp_path, capsys):
    start, size = chunk_spans(tiny)[6]
    damaged = corrupted_copy(tiny, start + size // 2, tmp_path / "damaged.h5")
    options = "--input raw --epochs 1 --workers 1".split()
    assert train_model(damaged, tmp_path / "run", *options, model="wdcnn") == 2
    error = capsys.readouterr().err.splitlines()[-1]
    assert error.startswith(f"diagnosis: error: {damaged}: sample 6 is damaged (")
    assert "Traceback" not in error


def test_damaged_labels_are_detected(tiny, tmp_path, capsys):
    with h5py.File(tiny, "r") as file:
        offset = file["labels"].id.get_chunk_info(0).byte_offset
    damaged = corrupted_copy(tiny, offset, tmp_path / "labels.h5")
    with pytest.raises(DatasetError, match=f"{damaged}: damaged, cannot be read"):
        read_dataset(damaged, load_signals=False)
    assert datagen(["inspect", str(damaged)]) == 2


def test_non_finite_values_are_named(tiny, tmp_path, capsys):
    damaged = tmp_path / "nan.h5"
    shutil.copyfile(tiny, damaged)
    with h5py.File(damaged, "r+") as file:  # a valid checksum over a NaN
        file["signals"][5, 1, 17] = np.nan
    with pytest.raises(DatasetError, match=f"{damaged}: sample 5 holds NaN or infinite"):
        read_dataset(damaged)
    assert datagen(["inspect", "--verify", str(damaged)]) == 2
    assert "sample 5 holds NaN" in capsys.readouterr().err


def test_verify_reports_ok_and_says_when_a_file_has_no_checksums(tiny, tmp_path, capsys):
    assert datagen(["inspect", "--verify", str(tiny)]) == 0
    assert capsys.readouterr().out.strip() == (
        f"{tiny}: OK, 8 samples: every chunk's checksum matched, every signal value finite"
    )
    assert datagen(["inspect", str(tiny)]) == 0
    assert "gzip level 1, fletcher32 checksums" in capsys.readouterr().out
    old = tmp_path / "old.h5"  # as written before the checksums
    shutil.copyfile(tiny, old)
    with h5py.File(old, "r+") as file:
        signals, attrs = file["signals"][()], dict(file["signals"].attrs)
        del file["signals"]
        node = file.create_dataset("signals", data=signals, chunks=(1, 2, 1200), compression="lzf")
        node.attrs.update(attrs)
    assert datagen(["inspect", "--verify", str(old)]) == 0
    assert "no checksums in /signals" in capsys.readouterr().out


def test_writer_refuses_non_finite_signals(tmp_path):
    signals = np.ones((3, 1, 100))
    signals[2, 0, 5] = np.inf
    with pytest.raises(ValueError, match="signals of sample 2 are NaN or infinite"):
        write_records(tmp_path / "bad.h5", signals, [0, 0, 0])
    assert list(tmp_path.iterdir()) == []


# --- portable files: gzip by default, lzf on request --------------------------------------


def test_stock_hdf5_tools_read_the_default_file(tiny, tmp_path):
    """h5dump decodes the same signals as h5py, h5diff reads two runs as equal (one seed)
    and as different (another); lzf signals are beyond h5dump (what docs/schema.md says)."""
    if shutil.which("h5dump") is None or shutil.which("h5diff") is None:
        if os.environ.get("CI"):
            pytest.fail("h5dump/h5diff missing: .ci/run installs Debian's hdf5-tools")
        pytest.skip("h5dump/h5diff not installed (Debian: apt-get install hdf5-tools)")
    with h5py.File(tiny, "r") as file:
        assert file["signals"].compression == "gzip" and file["signals"].fletcher32
        expected = file["signals"][()]
    raw = tmp_path / "signals.bin"
    subprocess.run(
        ["h5dump", "-d", "/signals", "-b", "LE", "-o", str(raw), str(tiny)],
        check=True,
        capture_output=True,
    )
    np.testing.assert_array_equal(np.fromfile(raw, dtype="<f4").reshape(expected.shape), expected)
    again = generate(tmp_path / "again.h5")
    other = generate(tmp_path / "other.h5", "--seed", "1")
    h5diff = ["h5diff", str(tiny)]
    assert subprocess.run([*h5diff, str(again), "/signals"], capture_output=True).returncode == 0
    assert subprocess.run([*h5diff, str(other), "/signals"], capture_output=True).returncode == 1
    lzf = generate(tmp_path / "lzf.h5", "--compression", "lzf")
    assert subprocess.run(["h5dump", "-d", "/signals", str(lzf)], capture_output=True).returncode


def test_lzf_on_request_and_a_resume_keeps_the_compression_it_started_with(tiny, tmp_path):
    out = tmp_path / "lzf.h5"
    spec = dataset_spec(load_config(None, TINY), "--set")

    def interrupt_after_the_first_batch(done, total):
        if done > 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_range(spec, out, 0, 0, 8, compression="lzf", progress=interrupt_after_the_first_batch)
    assert not out.exists() and (tmp_path / ".lzf.h5.partial").exists()
    generate(out, "--resume")  # without --compression: the default would be gzip
    with h5py.File(out, "r") as lzf, h5py.File(tiny, "r") as gzip:
        assert lzf["signals"].compression == "lzf" and lzf["signals"].fletcher32
        np.testing.assert_array_equal(lzf["signals"][()], gzip["signals"][()])
    assert datagen(["inspect", "--verify", str(out)]) == 0


@pytest.mark.parametrize("options", [[], ["--compression", "lzf"]])
def test_imports_compress_as_asked(tmp_path, options):
    time = np.arange(2000) / 1000.0
    np.save(tmp_path / "x.npy", np.sin(2 * np.pi * 37 * time) + 0.1 * np.cos(2 * np.pi * 5 * time))
    (tmp_path / "rows.csv").write_text("path,label,fs,rpm\nx.npy,healthy,1000,600\n")
    out = tmp_path / "real.h5"
    arguments = [str(tmp_path / "rows.csv"), "--out", str(out), "--bearing", "6205", *options]
    assert diagnosis(["import", "manifest", *arguments]) == 0
    with h5py.File(out, "r") as file:
        assert file["signals"].compression == (options[-1] if options else "gzip")
        assert file["signals"].fletcher32
    assert read_dataset(out).signals.shape == (2, 1, 1000)


def test_an_unknown_compression_is_an_input_error(tmp_path, capsys):
    assert datagen(["generate", "--out", str(tmp_path / "x.h5"), "--compression", "zstd"]) == 2
    assert "invalid choice: 'zstd'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown compression 'zstd'; allowed: gzip, lzf"):
        write_records(tmp_path / "y.h5", np.ones((1, 1, 8)), [0], compression="zstd")
    assert list(tmp_path.iterdir()) == []


# --- model files load no code ---------------------------------------------------------------


class Payload:
    """What a crafted file would run on loading: creates the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):  # unpickling calls open(marker, "w")
        return open, (self.marker, "w")

    def __setstate__(self, state):  # skops would call this to rebuild the object
        open(state["marker"], "w").close()


def test_a_crafted_model_file_is_refused_and_its_payload_never_runs(forest, tiny, tmp_path, capsys):
    marker = tmp_path / "marker"
    pickle.loads(pickle.dumps(Payload(marker)))  # the payload works ...
    assert marker.exists()
    marker.unlink()
    legacy, renamed, untrusted = (tmp_path / name for name in ("legacy", "renamed", "untrusted"))
    for run in (legacy, renamed, untrusted):
        run.mkdir()
    payload = pickle.dumps({"format": "bearingsim-diagnosis-model", "estimator": Payload(marker)})
    (legacy / "model.joblib").write_bytes(payload)  # as an older bearingsim's run directory
    (renamed / "model.skops").write_bytes(payload)
    content = skops.io.load(forest / SKLEARN_FILE, trusted=SKLEARN_TRUSTED_TYPES)
    skops.io.dump({**content, "estimator": Payload(marker)}, untrusted / SKLEARN_FILE)
    cases = [
        (legacy, "pickled by an older bearingsim; not loaded"),
        (legacy / "model.joblib", "retrain it with diagnosis train"),
        (renamed, "not a bearingsim-diagnosis-model file (skops.io.load failed"),
        (untrusted, f"refused: holds types a baseline never does ({Payload.__module__}.Payload)"),
    ]
    for model, message in cases:
        assert diagnosis(["evaluate", "--model", str(model), "--data", str(tiny)]) == 2
        output = capsys.readouterr()
        assert message in output.err and output.out == ""
    assert not marker.exists()  # ... and no file ran it
    skops.io.load(untrusted / SKLEARN_FILE, trusted=[f"{Payload.__module__}.Payload"])
    assert marker.exists()  # what trusting the type would have done


def test_a_baseline_with_out_of_range_tree_nodes_is_refused(forest, tiny, tmp_path, capsys):
    content = skops.io.load(forest / SKLEARN_FILE, trusted=SKLEARN_TRUSTED_TYPES)
    tree = content["estimator"].named_steps["classifier"].estimators_[3].tree_
    tree.children_left[0] = 10**9  # a view of the node array: predict would read far out
    (tmp_path / "bad").mkdir()
    skops.io.dump(content, tmp_path / "bad" / SKLEARN_FILE)
    assert diagnosis(["evaluate", "--model", str(tmp_path / "bad"), "--data", str(tiny)]) == 2
    assert "refused: tree 3: node, feature or class indices out of range" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["rf", "svm"])
def test_baselines_round_trip_through_skops(name, tmp_path):
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(60, 6)), np.repeat([0, 1, 2], 20)
    x[:, 0] += y  # something to learn
    model = make_baseline(name, 0).fit(x, y)
    meta = checkpoint_dict(
        model_name=name,
        model_config={},
        label_names=["a", "b", "c"],
        input_config={"window": 256, "hop": None},
        training={"seed": 0},
        data={"file": "x.h5"},
    )
    assert save_checkpoint(tmp_path, meta, model).name == "model.skops"
    loaded = load_checkpoint(tmp_path)
    assert loaded.kind == "sklearn" and loaded.meta == meta
    np.testing.assert_array_equal(loaded.model.predict_proba(x), model.predict_proba(x))


# --- refuse what cannot train -----------------------------------------------------------------


def labelled_file(path, labels, loads):
    """Noise records of the given labels at 1500 rpm, with a load_n condition to split by."""
    n = len(labels)
    signals = np.random.default_rng(1).normal(size=(n, 1, 1200))
    conditions = {"rpm": (np.full(n, 1500.0), "rpm"), "load_n": (np.asarray(loads, float), "N")}
    return write_records(path, signals, labels, conditions)


def test_one_class_is_refused_naming_the_file_and_the_class(tmp_path, capsys):
    data = labelled_file(tmp_path / "one.h5", [0] * 8, [10.0] * 8)
    assert train_model(data, tmp_path / "run") == 2
    assert f"{data}: only class healthy is present" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_a_training_split_of_one_class_is_refused(tmp_path, capsys):
    data = labelled_file(tmp_path / "two.h5", [0] * 4 + [1] * 4, [10.0] * 4 + [20.0] * 4)
    split = "--split by-condition --split-condition load_n --split-bins 0 --val-fraction 0.5"
    assert train_model(data, tmp_path / "run", *split.split()) == 2
    error = capsys.readouterr().err
    assert f"{data}: the training split holds only class " in error
    assert "(the file has healthy, inner)" in error and not (tmp_path / "run").exists()


def test_a_class_without_validation_windows_is_named(tmp_path, capsys):
    data = labelled_file(tmp_path / "few.h5", [0] * 6 + [1] * 6 + [2], [10.0] * 13)
    assert train_model(data, tmp_path / "run") == 0
    error = capsys.readouterr().err
    assert f"warning: {data}: no validation windows of class(es) outer:" in error
    assert "no training windows" not in error
