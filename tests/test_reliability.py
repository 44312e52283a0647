"""Data safety (issue 13): damaged files are detected and named, files are portable, model files
load no code, training refuses what cannot train, no command loses a file (an existing output
needs --overwrite, an input is never written over), and interrupted runs resume exactly
(kill -9, Ctrl-C, another run's partial file, a closed pipe). docs/reliability.md lists the
figures these tests measure."""

import errno
import fcntl
import os
import pickle
import re
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np
import pytest
import skops.io

from datagen import dataset as generation
from datagen.cli import INTERRUPT
from datagen.cli import main as datagen
from datagen.config import load_config, to_toml
from datagen.dataset import write_range
from datagen.generator import dataset_spec
from datagen.geometry import bearing
from datagen.io import (
    DatasetError,
    ResumeError,
    hidden_name,
    partial_path,
    partial_progress,
    read_dataset,
    write_dataset,
)
from datagen.paper import COMPARISON_FILE, OUTPUT_FILES
from diagnosis.checkpoint import (
    SKLEARN_FILE,
    SKLEARN_TRUSTED_TYPES,
    TORCH_FILE,
    load_checkpoint,
    save_checkpoint,
)
from diagnosis.classical import make_classical
from diagnosis.cli import main as diagnosis
from diagnosis.data import WindowDataset
from diagnosis.estimators import ClassicalClassifier
from diagnosis.metadata import checkpoint_dict

from .test_dataset import content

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


@pytest.mark.slow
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


CORRUPTIONS = 20


@pytest.mark.slow
def test_random_byte_damage_at_20_offsets_is_detected_every_time(tiny, tmp_path, capsys):
    # 20 random offsets anywhere in the signals' stored chunks (the bulk of the file), one
    # damaged copy each: every one is found by reading and by inspect --verify, naming the
    # sample whose chunk holds the offset
    spans = chunk_spans(tiny)
    rng = np.random.default_rng(29)
    total = sum(size for _, size in spans)
    detected = 0
    for position in rng.choice(total, size=CORRUPTIONS, replace=False):
        sample = 0
        while position >= spans[sample][1]:
            position -= spans[sample][1]
            sample += 1
        offset = int(spans[sample][0] + position)
        damaged = corrupted_copy(tiny, offset, tmp_path / f"random_{offset}.h5")
        named = f"{damaged}: sample {sample} is damaged"
        with pytest.raises(DatasetError, match=named):
            read_dataset(damaged)
        capsys.readouterr()
        assert datagen(["inspect", "--verify", str(damaged)]) == 2
        assert named in capsys.readouterr().err
        detected += 1
    assert detected == CORRUPTIONS


def test_damaged_metadata_of_a_file_without_checksums_is_one_line_naming_it(tmp_path, capsys):
    """Two single-byte flips in the bundled excerpt's metadata (found by a sweep of 300
    offsets): a damaged float datatype (h5py's ValueError) and a condition's name damaged past
    UTF-8 (bytes, a TypeError in the report). Before: tracebacks from inspect --verify."""
    for offset, named in ((7483, "cannot be read (Insufficient precision"), (8805, "is not text")):
        content = bytearray(Path("data/cwru_excerpt.h5").read_bytes())
        content[offset] ^= 0xFF
        damaged = tmp_path / f"{offset}.h5"
        damaged.write_bytes(content)
        assert datagen(["inspect", "--verify", str(damaged)]) == 2
        error = capsys.readouterr().err
        assert error.startswith(f"datagen: error: {damaged}: damaged") and named in error
        assert len(error.splitlines()) == 1


def test_a_damage_found_in_a_loader_worker_is_named_on_one_line(tiny, tmp_path, capsys):
    start, size = chunk_spans(tiny)[6]
    damaged = corrupted_copy(tiny, start + size // 2, tmp_path / "damaged.h5")
    options = "--input raw --epochs 1 --workers 1".split()
    assert train_model(damaged, tmp_path / "run", *options, model="wdcnn") == 2
    error = capsys.readouterr().err.splitlines()[-1]
    assert error.startswith(f"diagnosis: error: {damaged}: sample 6 is damaged (")
    assert "Traceback" not in error


@pytest.mark.slow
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


@pytest.mark.slow
def test_verify_reports_ok_and_says_when_a_file_has_no_checksums(tiny, tmp_path, capsys):
    assert datagen(["inspect", "--verify", str(tiny)]) == 0
    assert capsys.readouterr().out.strip() == (
        f"{tiny}: OK, 8 samples: every chunk's checksum matched, every signal value finite; "
        "the metadata checksum matched"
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
        del file.attrs["metadata_sha256"]  # and before the metadata checksum
    assert datagen(["inspect", "--verify", str(old)]) == 0
    out = capsys.readouterr().out
    assert "no checksums in /signals" in out and "no metadata checksum" in out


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
        (
            untrusted,
            "refused: holds types a classical classifier never does "
            f"({Payload.__module__}.Payload)",
        ),
    ]
    for model, message in cases:
        assert diagnosis(["evaluate", "--model", str(model), "--data", str(tiny)]) == 2
        output = capsys.readouterr()
        assert message in output.err and output.out == ""
    assert not marker.exists()  # ... and no file ran it
    skops.io.load(untrusted / SKLEARN_FILE, trusted=[f"{Payload.__module__}.Payload"])
    assert marker.exists()  # what trusting the type would have done


@pytest.mark.slow
def test_a_baseline_with_out_of_range_tree_nodes_is_refused(forest, tiny, tmp_path, capsys):
    content = skops.io.load(forest / SKLEARN_FILE, trusted=SKLEARN_TRUSTED_TYPES)
    tree = content["estimator"].named_steps["classifier"].estimators_[3].tree_
    tree.children_left[0] = 10**9  # a view of the node array: predict would read far out
    (tmp_path / "bad").mkdir()
    skops.io.dump(content, tmp_path / "bad" / SKLEARN_FILE)
    assert diagnosis(["evaluate", "--model", str(tmp_path / "bad"), "--data", str(tiny)]) == 2
    assert "refused: tree 3: node, feature or class indices out of range" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rf", "svm"])
def test_baselines_round_trip_through_skops(name, tmp_path):
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(60, 6)), np.repeat([0, 1, 2], 20)
    x[:, 0] += y  # something to learn
    model = make_classical(name, 0).fit(x, y)
    meta = checkpoint_dict(
        model_name=name,
        model_config={},
        label_names=["a", "b", "c"],
        input_config={"window": 256, "hop": None},
        training={"seed": 0},
        data={"file": "x.h5"},
    )
    assert save_checkpoint(tmp_path, ClassicalClassifier(meta, model)).name == "model.skops"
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


@pytest.mark.slow
def test_a_class_without_validation_windows_is_named(tmp_path, capsys):
    data = labelled_file(tmp_path / "few.h5", [0] * 6 + [1] * 6 + [2], [10.0] * 13)
    assert train_model(data, tmp_path / "run") == 0
    error = capsys.readouterr().err
    assert f"warning: {data}: no validation windows of class(es) outer:" in error
    assert "no training windows" not in error


# --- never lose a file: an existing output needs --overwrite, an input is never replaced -----

REAL = Path(__file__).resolve().parent.parent / "data" / "cwru_excerpt.h5"
SIMULATE = ["simulate", "--fault", "outer", "--duration", "0.05"]


@pytest.fixture
def inputs(tiny, tmp_path):
    """Every kind of input file a writing command reads, in `tmp_path`: name -> path."""
    paths = {
        "data": tmp_path / "data.h5",
        "real": tmp_path / "real.h5",
        "config": tmp_path / "config.toml",
        "rows": tmp_path / "rows.csv",
        "mat": tmp_path / "mats" / "12k_Drive_End_B007_0_118.mat",
        "figures": tmp_path / "figures",
    }
    shutil.copyfile(tiny, paths["data"])
    shutil.copyfile(REAL, paths["real"])
    paths["config"].write_text(to_toml(load_config(None, TINY)))
    np.save(tmp_path / "x.npy", np.sin(np.arange(2000.0)))
    paths["rows"].write_text("path,label,fs,rpm\nx.npy,healthy,1000,600\n")
    paths["mat"].parent.mkdir()
    paths["mat"].write_bytes(b"MATLAB 5.0 MAT-file: never read, the check comes first")
    paths["figures"].mkdir()
    return paths


@pytest.fixture
def no_paper_run(monkeypatch):
    """`datagen paper` must stop at its checks: the real generate simulates for minutes."""

    def generate(*_):
        raise AssertionError("datagen paper ran although its output check should refuse")

    monkeypatch.setattr("datagen.paper.generate", generate)


def snapshot(folder: Path) -> dict[Path, bytes]:
    """Every file under `folder` (hidden ones included) -> its bytes; links as their target."""
    return {
        path: (os.readlink(path).encode() if path.is_symlink() else path.read_bytes())
        for path in sorted(folder.rglob("*"))
        if path.is_file() or path.is_symlink()
    }


def refused(command, argv, capsys, *fragments) -> str:
    """Run `command` (datagen or diagnosis main): exit status 2 and one line naming every
    fragment; returns that line."""
    assert command([str(arg) for arg in argv]) == 2
    output = capsys.readouterr()
    assert output.err.count("\n") == 1 and ": error: " in output.err, output.err
    for fragment in fragments:
        assert fragment in output.err, output.err
    return output.err


# (tool, argv with {out} for the output that exists, {input names} for the inputs)
EXISTING_OUTPUTS = {
    "generate": (datagen, ["generate", *[f"--set={o}" for o in TINY], "--out", "{out}"]),
    "simulate --out": (datagen, [*SIMULATE, "--out", "{out}"]),
    "simulate --plot": (datagen, [*SIMULATE, "--out", "{new}.h5", "--plot", "{out}"]),
    "paper": (datagen, ["paper", "--out", "{figures}"]),
    "import cwru": (diagnosis, ["import", "cwru", "{mats}", "--out", "{out}"]),
    "import mfpt": (diagnosis, ["import", "mfpt", "{mats}", "--out", "{out}"]),
    "import manifest": (diagnosis, ["import", "manifest", "{rows}", "--out", "{out}"]),
    "predict --out": (
        diagnosis,
        ["predict", "--model", "{run}", "--data", "{data}", "--out", "{out}"],
    ),
    "evaluate --report": (
        diagnosis,
        ["evaluate", "--model", "{run}", "--data", "{data}", "--report", "{out}"],
    ),
    "evaluate --report's image": (
        diagnosis,
        ["evaluate", "--model", "{run}", "--data", "{data}", "--report", "{new}.json"],
    ),
}


def fill(argv, inputs, forest, **paths):
    values = {**{name: str(path) for name, path in inputs.items()}, "run": str(forest)}
    values["mats"] = str(inputs["mat"].parent)
    return [arg.format(**values, **{k: str(v) for k, v in paths.items()}) for arg in argv]


@pytest.mark.parametrize("case", EXISTING_OUTPUTS)
def test_an_existing_output_is_refused_without_overwrite(
    case, inputs, forest, tmp_path, capsys, no_paper_run
):
    command, argv = EXISTING_OUTPUTS[case]
    new = tmp_path / "new"
    out = {
        "paper": inputs["figures"] / OUTPUT_FILES[0],
        "evaluate --report's image": new.with_suffix(".png"),
    }.get(case, tmp_path / "precious.h5")
    out.write_text("an earlier result")
    before = snapshot(tmp_path)
    refused(
        command,
        fill(argv, inputs, forest, out=out, new=new),
        capsys,
        str(out),
        "exists; pass --overwrite to replace it",
    )
    assert snapshot(tmp_path) == before  # untouched, nothing half-written beside it


# (tool, argv with --overwrite, the input it names as its output, the option that reads it)
OWN_INPUTS = {
    "generate --match": (datagen, ["generate", "--match", "{real}", "--out", "{real}"], "--match"),
    "generate --config": (
        datagen,
        ["generate", "--config", "{config}", "--out", "{config}"],
        "--config",
    ),
    "generate --background, symlink": (
        datagen,
        ["generate", "--background", "{real}", "--out", "{symlink}"],
        "--background",
    ),
    "generate --match, hard link": (
        datagen,
        ["generate", "--match", "{real}", "--out", "{hardlink}"],
        "--match",
    ),
    "simulate --out": (
        datagen,
        [*SIMULATE, "--config", "{config}", "--out", "{config}"],
        "--config",
    ),
    "simulate --plot": (
        datagen,
        [*SIMULATE, "--config", "{config}", "--out", "{new}.h5", "--plot", "{config}"],
        "--config",
    ),
    "paper": (
        datagen,
        ["paper", "--config", "{figures}/" + COMPARISON_FILE, "--out", "{figures}"],
        "--config",
    ),
    "import cwru": (diagnosis, ["import", "cwru", "{mats}", "--out", "{mat}"], "DIR"),
    "import mfpt": (diagnosis, ["import", "mfpt", "{mats}", "--out", "{mat}"], "DIR"),
    "import manifest": (diagnosis, ["import", "manifest", "{rows}", "--out", "{rows}"], "FILE.csv"),
    "predict --data": (
        diagnosis,
        ["predict", "--model", "{run}", "--data", "{data}", "--out", "{data}"],
        "--data",
    ),
    "predict --model": (
        diagnosis,
        ["predict", "--model", "{run}", "--data", "{data}", "--out", "{run}/" + SKLEARN_FILE],
        "--model",
    ),
    "evaluate --report": (
        diagnosis,
        ["evaluate", "--model", "{run}", "--data", "{data}", "--report", "{data}"],
        "--data",
    ),
}


@pytest.mark.parametrize("case", OWN_INPUTS)
def test_no_command_writes_onto_its_own_input_even_with_overwrite(
    case, inputs, forest, tmp_path, capsys, no_paper_run
):
    command, argv, option = OWN_INPUTS[case]
    if case == "paper":
        shutil.copyfile(inputs["config"], inputs["figures"] / COMPARISON_FILE)
    symlink, hardlink = tmp_path / "symlink.h5", tmp_path / "hardlink.h5"
    symlink.symlink_to(inputs["real"])
    os.link(inputs["real"], hardlink)
    before = {**snapshot(tmp_path), **snapshot(forest)}
    argv = fill(
        [*argv, "--overwrite"],
        inputs,
        forest,
        symlink=symlink,
        hardlink=hardlink,
        new=tmp_path / "new",
    )
    refused(command, argv, capsys, f"is the input {option} ", "--overwrite never replaces an input")
    assert {**snapshot(tmp_path), **snapshot(forest)} == before  # the input byte for byte


# (argv, the input placed in the run directory)
RUN_DIRECTORY_INPUTS = {
    "train": (["train", "--data", "{input}", "--out", "{out}"], "metrics.json"),
    "transfer": (
        ["transfer", "--source", "{data}", "--target", "{input}", "--method", "none"]
        + ["--out", "{out}"],
        "embedding.png",
    ),
    "benchmark": (
        [
            "benchmark",
            "--train",
            "{input}",
            "--test",
            "{data}",
            "--methods",
            "rf",
            "--out",
            "{out}",
        ],
        "rf/train.h5",
    ),
    "ensemble": (["ensemble", "{out}", "{out}", "--out", "{out}"], TORCH_FILE),
    "envelope": (["envelope", "--data", "{input}", "--out", "{out}"], "metrics.json"),
}


@pytest.mark.parametrize("case", RUN_DIRECTORY_INPUTS)
def test_run_directory_commands_never_replace_an_input(case, inputs, tmp_path, capsys):
    """A run replaces its whole run directory (with --overwrite): never one holding an
    input, wherever in it."""
    argv, name = RUN_DIRECTORY_INPUTS[case]
    out = tmp_path / "run"
    placed = out / name
    placed.parent.mkdir(parents=True)
    shutil.copyfile(inputs["data"], placed)
    before = snapshot(tmp_path)
    values = {"input": placed, "out": out, "data": inputs["data"]}
    argv = [arg.format(**values) for arg in argv] + ["--overwrite"]
    refused(diagnosis, argv, capsys, f"--out {str(out)!r} holds the input ", str(placed))
    assert snapshot(tmp_path) == before


# (tool, argv of a run into the run directory {out}, a name it writes there)
RUN_DIRECTORIES = {
    "train": (diagnosis, ["train", "--data", "{data}", "--out", "{out}"], "metrics.json"),
    "transfer": (
        diagnosis,
        ["transfer", "--source", "{data}", "--target", "{data}", "--out", "{out}"],
        "metrics.json",
    ),
    "envelope": (diagnosis, ["envelope", "--data", "{data}", "--out", "{out}"], "metrics.json"),
    "ensemble": (diagnosis, ["ensemble", "{data}", "{data}", "--out", "{out}"], TORCH_FILE),
    "benchmark": (
        diagnosis,
        ["benchmark", "--train", "{data}", "--test", "{data}", "--methods", "rf", "--out", "{out}"],
        "benchmark.md",
    ),
    "compare": (datagen, ["compare", "{real}", "{real}", "--out", "{out}"], "compare.json"),
}


def earlier_run(tmp_path: Path, name: str) -> Path:
    """A run directory of an earlier run: `name` (a file the command writes) in it."""
    out = tmp_path / "run"
    out.mkdir()
    (out / name).write_text("an earlier run")
    return out


@pytest.mark.parametrize("case", RUN_DIRECTORIES)
def test_an_existing_run_directory_is_refused_without_overwrite(case, inputs, tmp_path, capsys):
    command, argv, name = RUN_DIRECTORIES[case]
    out = earlier_run(tmp_path, name)
    before = snapshot(tmp_path)
    argv = [arg.format(**inputs, out=out) for arg in argv]
    refused(command, argv, capsys, f"--out {str(out)!r} exists; pass --overwrite to replace it")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("case", RUN_DIRECTORIES)
def test_a_second_run_into_a_busy_run_directory_is_refused_naming_the_process(
    case, inputs, tmp_path, capsys
):
    command, argv, name = RUN_DIRECTORIES[case]
    out = earlier_run(tmp_path, name)
    argv = [arg.format(**inputs, out=out) for arg in argv] + ["--overwrite"]
    with open(hidden_name(out, ".lock"), "w") as lock:  # as the first run holds it
        fcntl.flock(lock, fcntl.LOCK_EX)
        before = snapshot(tmp_path)
        refused(command, argv, capsys, f"--out {str(out)!r}: ", f"in use by process {os.getpid()}")
        assert snapshot(tmp_path) == before


def test_the_current_directory_is_never_a_run_directory(tmp_path, capsys, monkeypatch):
    """--overwrite replaces a run directory as a whole: never the folder the user is in."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / TORCH_FILE).write_text("an earlier run")
    argv = ["ensemble", "a", "b", "--out", ".", "--overwrite"]
    refused(diagnosis, argv, capsys, "--out '.' is the current directory or one above it")
    assert [path.name for path in tmp_path.iterdir()] == [TORCH_FILE]


@pytest.mark.slow
def test_overwrite_replaces_a_run_directory_as_a_whole_and_never_a_foreign_file(
    inputs, forest, tmp_path, capsys
):
    run = tmp_path / "run"
    shutil.copytree(forest, run)
    (run / "training_curve.png").write_text("a neural run's curve")
    assert train_model(inputs["data"], run, "--overwrite") == 0
    assert sorted(path.name for path in run.iterdir()) == ["metrics.json", SKLEARN_FILE]
    assert [path.name for path in tmp_path.iterdir() if path.name.startswith(".")] == []
    capsys.readouterr()
    (run / "notes.txt").write_text("kept")
    before = snapshot(tmp_path)
    argv = ["--data", inputs["data"], "--out", run, "--model", "rf", "--overwrite"]
    refused(diagnosis, ["train", *argv], capsys, "holds notes.txt, which train does not write")
    assert snapshot(tmp_path) == before
    out = tmp_path / "predictions.csv"
    out.write_text("an earlier result")
    predict = ["predict", "--model", str(forest), "--data", str(inputs["data"]), "--out", str(out)]
    assert diagnosis([*predict, "--overwrite"]) == 0
    assert out.read_text().startswith("sample,")


@pytest.mark.parametrize(
    ("fault", "status", "message"),
    [
        (KeyboardInterrupt(), 130, "diagnosis: interrupted: this run's files discarded, "),
        (OSError(errno.ENOSPC, "No space left on device"), 1, "out of disk space in "),
    ],
)
def test_an_interrupted_or_disk_full_run_leaves_the_earlier_run_directory_as_it_was(
    fault, status, message, inputs, forest, tmp_path, capsys, monkeypatch
):
    """The fault in the last write (the model file, after metrics.json): before, the new
    metrics stood beside the earlier run's model, exit 0 or a traceback."""
    run = tmp_path / "run"
    shutil.copytree(forest, run)
    before, entries = snapshot(tmp_path), sorted(tmp_path.iterdir())

    def failing(directory, trained):
        raise fault

    monkeypatch.setattr("diagnosis.training.save_checkpoint", failing)
    assert train_model(inputs["data"], run, "--overwrite") == status
    err = capsys.readouterr().err.splitlines()[-1]
    assert message in err and f"{run} left as it was" in err, err
    assert snapshot(tmp_path) == before  # byte for byte
    assert sorted(tmp_path.iterdir()) == entries  # no hidden folder or lock left beside it


@pytest.mark.slow
def test_a_full_disk_in_transfer_is_one_line_naming_the_disk_space(
    inputs, tmp_path, capsys, monkeypatch
):
    """model.pt, transfer's last write, onto a full disk (/dev/full, through a link): before,
    torch's RuntimeError in a 41-line traceback, metrics.json and the PNGs left in --out."""
    full = tmp_path / "full"
    full.symlink_to("/dev/full")

    @contextmanager
    def onto_the_full_disk(path):
        yield full

    monkeypatch.setattr("diagnosis.checkpoint.atomic_output", onto_the_full_disk)
    run = tmp_path / "run"
    entries = sorted(tmp_path.iterdir())
    argv = ["transfer", "--source", inputs["data"], "--target", inputs["data"], "--out", run]
    argv += ["--method", "none", "--model", "wdcnn", "--window", WINDOW, "--epochs", "1"]
    assert diagnosis([str(arg) for arg in [*argv, "--members", "1", "--threads", "1"]]) == 1
    err = capsys.readouterr().err.splitlines()[-1]
    assert err.startswith(f"diagnosis: error: {run}: out of disk space in {tmp_path} "), err
    assert err.endswith(
        f"this run's files discarded, {run} left as it was; free some space and run again"
    )
    assert sorted(tmp_path.iterdir()) == entries


@pytest.mark.parametrize("command", ["train", "transfer"])
def test_a_training_the_memory_cannot_hold_is_refused_in_seconds(
    command, inputs, tmp_path, capsys, monkeypatch
):
    """--fs 1e8 makes a window of 0.05 s 5 million points: a batch of 64 raw windows and the
    model's layers need about 170 GB (before: 9 GB in the first minute, and on); transfer's
    three members, trained at once, three batches."""
    monkeypatch.setattr("diagnosis.training.free_memory", lambda: 16 * 10**9, raising=False)
    source = ["--data"] if command == "train" else ["--target", inputs["data"], "--source"]
    argv = [command, *source, inputs["data"], "--out", tmp_path / "run", "--fs", "1e8"]
    started = time.perf_counter()
    refused(
        diagnosis,
        [*argv, "--window", "0.05s", "--input", "raw", "--model", "resnet1d"],
        capsys,
        f"{inputs['data']}: training resnet1d needs about ",
        ("3 members x " if command == "transfer" else "(")
        + "64 windows of 2 x 5000000 points at a time",
        "16 GB are available: lower --fs, --window"
        + (", --batch-size or --members" if command == "transfer" else " or --batch-size"),
    )
    assert time.perf_counter() - started < 20 and not (tmp_path / "run").exists()


def test_an_output_that_is_a_directory_is_refused_before_any_work(tmp_path, capsys):
    started = time.perf_counter()
    argv = ["generate", *[f"--set={o}" for o in TINY], "--samples", "100000", "--out", tmp_path]
    refused(datagen, argv, capsys, f"--out {str(tmp_path)!r} is a directory; expected a file name")
    assert time.perf_counter() - started < 5 and list(tmp_path.iterdir()) == []


# --- interrupted runs: kill -9, Ctrl-C, another run's partial file, a closed pipe ------------

KILL_SAMPLES = 600
KILL_RUN = [
    "simulation.duration=0.05",
    "simulation.fs=12000",
    "simulation.settle=0.02",
    f"dataset.samples={KILL_SAMPLES}",
    "dataset.seed=0",
    "dataset.batch=4",
]
"""600 samples of 2 x 600 points, 4 a batch: about 5 s of generation in one worker thread."""
KILLS = 20
KILL_WINDOW_S = 0.8
"""Each kill lands at a random time up to this long after the process first writes to the
partial file (opening it; its first batch follows 0.15-0.25 s later, then one about every
30 ms here), so most kills hit the batch loop and a chain of 20 seldom completes the run."""


def generate_command(out: Path, *options) -> list[str]:
    sets = [f"--set={o}" for o in KILL_RUN]
    return [
        sys.executable,
        "-m",
        "datagen.cli",
        "generate",
        *sets,
        "--workers",
        "1",
        "--out",
        str(out),
        *options,
    ]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The KILL_RUN dataset written in one go."""
    path = tmp_path_factory.mktemp("uninterrupted") / "data.h5"
    spec = dataset_spec(load_config(None, KILL_RUN), "--set")
    return write_range(spec, path, 0, 0, KILL_SAMPLES)


def bytes_but_created(path) -> bytes:
    """The file's bytes with the text of its `created` attribute (the time its run started)
    blanked."""
    content = Path(path).read_bytes()
    with h5py.File(path, "r") as file:
        created = file.attrs["created"].encode()
    assert content.count(created) == 1
    return content.replace(created, b"\0" * len(created))


def assert_same_dataset(path, reference):
    """The same signals, labels, conditions and root attributes but `created` (the start time
    of the run: a resumed file keeps its first run's), and the same bytes but those of
    `created`."""
    assert content(path) == content(reference)
    assert bytes_but_created(path) == bytes_but_created(reference)


def wait_for(process: subprocess.Popen, ready, timeout: float, what: str) -> bool:
    """Poll `ready()` until it is true (True) or `process` ends first (False); after `timeout`
    s kill the process and fail, naming `what` that did not happen."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            return False
        if ready():
            return True
        time.sleep(0.005)
    process.kill()
    raise AssertionError(f"{what} within {timeout} s")


def rows_written(process: subprocess.Popen, partial: Path, timeout: float = 60.0) -> bool:
    """Wait until `process` has written a batch into its partial file (its completed_samples
    attribute, read without HDF5's file lock: the writer holds the file open); False if the
    process ended first."""

    def written():
        try:
            with h5py.File(partial, "r", locking=False) as file:
                return file.attrs.get("completed_samples", 0) > 0
        except OSError:  # not created yet, or caught mid-write
            return False

    return wait_for(process, written, timeout, f"{partial}: no batch written")


def started_writing(process: subprocess.Popen, partial: Path, timeout: float = 60.0) -> bool:
    """Wait until `process` has written to its partial file (the file appears, or its
    modification time changes); False if the process ended first."""

    def stamp():
        return partial.stat().st_mtime_ns if partial.exists() else None

    initial = stamp()
    return wait_for(process, lambda: stamp() != initial, timeout, f"{partial}: no write")


@pytest.mark.slow
def test_kill_9_at_random_points_then_resume_equals_an_uninterrupted_run(uninterrupted, tmp_path):
    """KILLS kills (SIGKILL) of `datagen generate --resume`, each at a random time within
    KILL_WINDOW_S of the process's first write to the partial file, each followed by another
    --resume (itself killed, until the last, which completes). A run that completes before its
    kill (or is killed between the rename of its partial file and its exit) is checked and
    removed, and a new chain starts. The counts are printed (pytest -s)
    for docs/reliability.md."""
    rng = np.random.default_rng(20)
    out, partial = tmp_path / "data.h5", partial_path(tmp_path / "data.h5")
    tally = {"kills": 0, "mid_run": 0, "progressed": 0, "unreadable": 0, "completed_first": 0}
    while tally["kills"] < KILLS:
        before = partial_progress(partial)
        process = subprocess.Popen(
            generate_command(out, "--resume"), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        if started_writing(process, partial):
            time.sleep(rng.uniform(0, KILL_WINDOW_S))
        process.kill()
        stderr = process.communicate()[1].decode()
        tally["kills"] += 1
        # The run ended before the kill, or the kill landed after the rename of the partial
        # file and before the exit: either way a chain complete.
        if process.returncode == 0 or out.exists():
            assert process.returncode in (0, -signal.SIGKILL), stderr
            assert not partial.exists()
            tally["completed_first"] += 1
            assert_same_dataset(out, uninterrupted)
            out.unlink()
            continue
        assert process.returncode == -signal.SIGKILL, stderr
        tally["mid_run"] += 1
        after = partial_progress(partial)
        if after is None:
            tally["unreadable"] += 1  # the next --resume starts afresh
        elif after[0] > (0 if before is None else before[0]):
            tally["progressed"] += 1
    finished = subprocess.run(generate_command(out, "--resume"), capture_output=True, text=True)
    assert finished.returncode == 0, finished.stderr
    assert not partial.exists()
    assert_same_dataset(out, uninterrupted)
    print(f"\nkill -9 then --resume: {tally}")
    assert tally["mid_run"] + tally["completed_first"] == KILLS
    assert tally["mid_run"] >= KILLS // 2  # the kills did land while the partial file grew


@pytest.mark.slow
def test_ctrl_c_exits_130_with_one_line_and_keeps_a_resumable_partial(
    uninterrupted, tmp_path, capsys
):
    out, partial = tmp_path / "data.h5", partial_path(tmp_path / "data.h5")
    process = subprocess.Popen(
        generate_command(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert started_writing(process, partial)  # the partial file is created ...
    assert rows_written(process, partial)  # ... and a batch written (a sleep is machine-bound)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 130 and stdout == ""
    match = re.fullmatch(
        rf"datagen: interrupted: (\d+) of {KILL_SAMPLES} samples kept in (\S+); continue "
        r"with the same command and --resume\n",
        stderr,
    )
    assert match, stderr
    kept = int(match[1])
    assert match[2] == str(partial) and partial_progress(partial) == (kept, KILL_SAMPLES)
    assert 0 < kept < KILL_SAMPLES and not out.exists()
    assert datagen(generate_command(out, "--resume")[3:]) == 0  # in-process, the same options
    assert f"resumed after {kept}, " in capsys.readouterr().out
    assert_same_dataset(out, uninterrupted)


def test_a_ctrl_c_that_python_dropped_still_stops_generate_at_the_next_batch(
    tmp_path, capsys, monkeypatch
):
    """A KeyboardInterrupt raised inside a weakref callback is only printed ("Exception ignored
    in ...", seen once in ten SIGINTs here), so the handler also sets datagen.cli.INTERRUPT:
    set as the handler does, with no exception, it stops the run after the batch."""
    sample = generation.generate_sample

    def generate_sample(spec, seed, index):
        if index == 3:
            INTERRUPT.set()
        return sample(spec, seed, index)

    monkeypatch.setattr(generation, "generate_sample", generate_sample)
    out = tmp_path / "data.h5"
    argv = ["generate", *[f"--set={o}" for o in TINY], "--workers", "1", "--out", str(out)]
    assert datagen(argv) == 130
    kept = partial_progress(partial_path(out))
    assert kept is not None and 0 < kept[0] < 8 and not out.exists()
    assert capsys.readouterr().err == (
        f"datagen: interrupted: {kept[0]} of 8 samples kept in {partial_path(out)}; continue "
        "with the same command and --resume\n"
    )


def test_ctrl_c_in_a_diagnosis_command_is_one_line_and_status_130(
    tiny, tmp_path, capsys, monkeypatch
):
    def interrupted(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr("diagnosis.cli.train", interrupted)
    run = tmp_path / "run"
    assert train_model(tiny, run) == 130
    expected = f"diagnosis: interrupted: this run's files discarded, {run} left as it was\n"
    assert capsys.readouterr().err == expected
    assert list(tmp_path.iterdir()) == []


def interrupted_partial(out: Path) -> Path:
    """The TINY run of `out` stopped after its first batch (2 of 8 samples): its partial file."""
    spec = dataset_spec(load_config(None, TINY), "--set")

    def stop(done, _):
        if done > 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_range(spec, out, 0, 0, 8, progress=stop)
    assert partial_progress(partial_path(out)) == (2, 8)
    return partial_path(out)


@pytest.mark.parametrize(
    ("options", "difference"),
    [
        (["--seed", "1"], "dataset.seed 0 there, 1 here"),
        (["--samples", "6"], "dataset.samples 8 there, 6 here"),
        (
            ["--set", "randomize.rpm=[1000.0, 1100.0]"],
            "randomize.rpm [1500.0, 1900.0] there, [1000.0, 1100.0] here",
        ),
        ([], None),  # the same run without --resume
    ],
)
def test_resume_of_another_run_exits_2_saying_what_differs(options, difference, tmp_path, capsys):
    out = tmp_path / "data.h5"
    partial = interrupted_partial(out)
    before = partial.read_bytes()
    if difference is None:
        argv = ["generate", *[f"--set={o}" for o in TINY], "--out", out]
        refused(
            datagen, argv, capsys, f"an interrupted run left {partial}; continue it with --resume"
        )
    else:
        argv = ["generate", *[f"--set={o}" for o in TINY], *options, "--out", out, "--resume"]
        refused(
            datagen, argv, capsys, f"--resume: {partial} was started by another run: {difference}"
        )
    assert partial.read_bytes() == before and not out.exists()
    with pytest.raises(ResumeError, match="dataset.seed 0 there, 3 here"):
        write_range(
            dataset_spec(load_config(None, TINY + ["dataset.seed=3"])), out, 3, 0, 8, resume=True
        )


def test_resume_ignores_the_compression_option_and_inspect_names_a_partial(tiny, tmp_path, capsys):
    out = tmp_path / "data.h5"
    partial = interrupted_partial(out)
    incomplete = "incomplete: 2 of 8 samples, continue with --resume"
    for argv in (["inspect", partial], ["inspect", "--verify", partial]):
        refused(datagen, argv, capsys, f"{partial}: {incomplete}")
    refused(
        datagen,
        ["inspect", out],
        capsys,
        f"{out}: no such file; an interrupted run left {partial}: {incomplete}",
    )
    with pytest.raises(DatasetError, match=incomplete):
        read_dataset(partial)
    # compression is a writer option, not part of the run: the partial keeps its gzip
    assert generate(out, "--resume", "--compression", "lzf") == out
    assert "resumed after 2, " in capsys.readouterr().out
    with h5py.File(out, "r") as file:
        assert file["signals"].compression == "gzip"
    assert_same_dataset(out, tiny)


@pytest.mark.slow
def test_a_closed_stdout_pipe_ends_quietly(tiny):
    process = subprocess.Popen(
        [sys.executable, "-m", "datagen.cli", "inspect", str(tiny)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    process.stdout.close()  # as `| head -1` does, before the summary is written
    stderr = process.stderr.read()
    process.wait(timeout=60)
    assert process.returncode in (0, 141) and stderr == b""
