"""The diagnosis command line: train, evaluate, predict, ensemble and benchmark end to end, and
the one-line input errors (exit status 2, nothing written)."""

import contextlib
import csv
import io
import json

import h5py
import numpy as np
import pytest
import torch

from datagen.io import METADATA_ATTR, metadata_digest, read_dataset, write_dataset
from diagnosis.checkpoint import CHECKSUM, checkpoint_digest
from diagnosis.cli import main

from .conftest import CLASSES, DATASET_REPORT_KEYS, REPORT_KEYS, WINDOW

WINDOWS_PER_SAMPLE = 3600 // WINDOW


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def run(argv) -> tuple[int, str, str]:
    """main(argv) in-process: (exit status, stdout, stderr)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = main([str(arg) for arg in argv])
    return status, stdout.getvalue(), stderr.getvalue()


TRAIN_OPTIONS = ["--window", WINDOW, "--epochs", 3, "--batch-size", 16, "--threads", 1]
WDCNN = ["--model", "wdcnn"]
"""The model these tests train (no longer the default)."""


@pytest.fixture(scope="module")
def run_dir(train_file, tmp_path_factory):
    """A WDCNN on the envelope spectrum trained by `diagnosis train`, and its stderr."""
    out = tmp_path_factory.mktemp("cli") / "runs" / "cnn"
    argv = ["train", "--data", train_file, "--out", out, "--input", "envelope", *WDCNN]
    status, stdout, stderr = run([*argv, *TRAIN_OPTIONS])
    assert status == 0, stderr
    return out, stderr


def test_train_writes_the_run_directory_and_reports_progress(run_dir):
    out, stderr = run_dir
    assert sorted(p.name for p in out.iterdir()) == [
        "metrics.json",
        "model.pt",
        "training_curve.png",
    ]
    progress = [line for line in stderr.splitlines() if line.startswith("epoch ")]
    assert len(progress) == 3 and "train loss" in progress[0] and "val loss" in progress[0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert [entry["epoch"] for entry in metrics["history"]] == [1, 2, 3]
    assert list(metrics["validation"]) == DATASET_REPORT_KEYS
    assert metrics["split"]["method"] == "random"
    checkpoint = torch.load(out / "model.pt", weights_only=True)
    assert checkpoint["input"]["representation"]["name"] == "envelope"
    assert checkpoint["input"]["window"] == WINDOW and checkpoint["label_names"] == CLASSES


def test_evaluate_writes_the_report_and_its_confusion_png(run_dir, test_file, tmp_path):
    out, _ = run_dir
    report_path = tmp_path / "report.json"
    status, stdout, _ = run(
        ["evaluate", "--model", out, "--data", test_file, "--report", report_path]
    )
    assert status == 0
    report = json.loads(report_path.read_text())
    assert list(report) == DATASET_REPORT_KEYS
    assert (tmp_path / "report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert report["labels"] == CLASSES
    assert sum(map(sum, report["confusion"])) == 30 * WINDOWS_PER_SAMPLE
    assert [report["per_class"][name]["support"] for name in CLASSES] == np.sum(
        report["confusion"], axis=1
    ).tolist()
    assert set(report["by_condition"]) == {"rpm", "load_n", "snr_db"}
    assert stdout.startswith(f"balanced accuracy {report['balanced_accuracy']:.4f}")
    assert f"\naccuracy {report['accuracy']:.4f}" in stdout
    assert report["false_alarm_rate"] == pytest.approx(1 - report["per_class"]["healthy"]["recall"])
    assert report["by_group"] is None  # no --groups
    # the same predictions as `predict`
    predictions = tmp_path / "predictions.csv"
    assert run(["predict", "--model", out, "--data", test_file, "--out", predictions])[0] == 0
    rows = list(csv.DictReader(predictions.open()))
    hits = np.mean([row["label"] == row["predicted"] for row in rows])
    assert hits == pytest.approx(report["accuracy"])


def test_predict_gives_one_row_per_window_with_probabilities(run_dir, test_file, tmp_path):
    out, _ = run_dir
    path = tmp_path / "predictions.csv"
    status, _, stderr = run(["predict", "--model", out, "--data", test_file, "--out", path])
    assert status == 0 and "90 windows" in stderr
    with path.open() as stream:
        header, *rows = list(csv.reader(stream))
    assert header == ["sample", "start", "label", "predicted", "p_healthy", "p_inner", "p_outer"]
    assert len(rows) == 30 * WINDOWS_PER_SAMPLE
    assert [int(row[0]) for row in rows[:4]] == [0, 0, 0, 1]
    assert [int(row[1]) for row in rows[:4]] == [0, WINDOW, 2 * WINDOW, 0]
    labels = read_dataset(test_file, load_signals=False)
    assert [row[2] for row in rows[::WINDOWS_PER_SAMPLE]] == [
        labels.label_names[label] for label in labels.labels
    ]
    proba = np.array([[float(p) for p in row[4:]] for row in rows])
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, atol=1e-6)
    assert [CLASSES[k] for k in proba.argmax(axis=1)] == [row[3] for row in rows]
    # without --out: the same rows as a table on stdout
    status, stdout, _ = run(["predict", "--model", out, "--data", test_file])
    lines = stdout.splitlines()
    assert status == 0 and len(lines) == 1 + len(rows) and lines[0].split() == header


def test_evaluate_matches_classes_by_name(run_dir, test_file, tmp_path):
    # the test records relabelled: classes in another order, "inner" missing, and the healthy
    # records called "ball" (a class the model does not know: always an error)
    out, _ = run_dir
    data = read_dataset(test_file)
    names = [data.label_names[label] for label in data.labels]
    keep = [i for i, name in enumerate(names) if name != "inner"]
    renamed = ["ball" if names[i] == "healthy" else names[i] for i in keep]
    relabelled = tmp_path / "relabelled.h5"
    write_dataset(
        relabelled,
        data.signals[keep],
        fs=data.fs,
        labels=[["outer", "ball"].index(name) for name in renamed],
        label_names=["outer", "ball"],
        channels=data.channels,
        conditions={
            name: (values[keep], units) for name, (values, units) in data.conditions.items()
        },
        config_toml=data.config,
        bearing=data.bearing,
    )
    status, _, _ = run(
        ["evaluate", "--model", out, "--data", relabelled, "--report", tmp_path / "r.json"]
    )
    assert status == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["labels"] == [*CLASSES, "ball"]
    confusion = np.array(report["confusion"])
    assert confusion[:2].sum() == 0  # no healthy or inner records
    assert report["per_class"]["inner"]["absent"] and report["per_class"]["healthy"]["absent"]
    assert report["per_class"]["ball"]["in_model"] is False
    assert report["per_class"]["ball"]["support"] == renamed.count("ball") * WINDOWS_PER_SAMPLE
    assert report["per_class"]["ball"]["recall"] == 0.0
    outer = renamed.count("outer") * WINDOWS_PER_SAMPLE
    assert report["accuracy"] == pytest.approx(confusion[2, 2] / (outer + confusion[3].sum()))


def _probabilities(model, data, path) -> np.ndarray:
    """`diagnosis predict` of `model` on `data`: the probability columns [windows, classes]."""
    assert run(["predict", "--model", model, "--data", data, "--out", path])[0] == 0
    with path.open() as stream:
        return np.array([[float(p) for p in row[4:]] for row in list(csv.reader(stream))[1:]])


@pytest.mark.slow
def test_ensemble_predicts_the_mean_of_its_members_probabilities(
    run_dir, train_file, test_file, tmp_path
):
    first, _ = run_dir
    second = tmp_path / "seed1"
    argv = ["train", "--data", train_file, "--out", second, "--input", "envelope", *WDCNN]
    assert run([*argv, *TRAIN_OPTIONS, "--seed", 1])[0] == 0
    status, _, stderr = run(["ensemble", first, second, "--out", tmp_path / "both"])
    assert status == 0 and "the average of 2 models (wdcnn, wdcnn)" in stderr, stderr
    members = [
        _probabilities(m, test_file, tmp_path / f"{i}.csv") for i, m in enumerate((first, second))
    ]
    assert np.abs(members[0] - members[1]).max() > 0.05  # two different models
    both = _probabilities(tmp_path / "both", test_file, tmp_path / "both.csv")
    np.testing.assert_allclose(both, (members[0] + members[1]) / 2, atol=1e-5)
    checkpoint = torch.load(tmp_path / "both" / "model.pt", weights_only=True)
    assert checkpoint["model"]["name"] == "ensemble" and checkpoint["label_names"] == CLASSES
    assert [m["seed"] for m in checkpoint["training"]["members"]] == [0, 1]


def _changed_checkpoint(run_dir, out, **changes) -> None:
    """A copy of `run_dir`'s model file in `out`, with `changes` to its metadata and its
    checksum made anew (the changed metadata is what is tested, not the checksum)."""
    content = {**torch.load(run_dir / "model.pt", weights_only=True), **changes}
    weights = content.pop("state_dict")
    content.pop(CHECKSUM)
    out.mkdir()
    content.update({"state_dict": weights, CHECKSUM: checkpoint_digest(content, weights)})
    torch.save(content, out / "model.pt")


@pytest.mark.slow
def test_ensemble_refuses_members_that_do_not_match(run_dir, train_file, tmp_path):
    first, _ = run_dir
    content = torch.load(first / "model.pt", weights_only=True)
    _changed_checkpoint(first, tmp_path / "renamed", label_names=CLASSES[::-1])
    _changed_checkpoint(first, tmp_path / "wider", input={**content["input"], "window": 2048})
    forest = tmp_path / "rf"
    argv = ["train", "--data", train_file, "--out", forest, "--model", "rf", "--window", WINDOW]
    assert run(argv)[0] == 0
    assert run(["ensemble", first, first, "--out", tmp_path / "twice"])[0] == 0
    cases = [
        ([first], "an ensemble needs at least 2 models, got 1"),
        ([first, tmp_path / "renamed"], "renamed/model.pt: label_names"),
        ([first, tmp_path / "wider"], "wider/model.pt: input"),
        ([first, forest], "rf/model.skops: a classical (scikit-learn) classifier"),
        ([first, tmp_path / "twice"], "twice/model.pt: an ensemble already"),
        ([first, tmp_path / "nothing"], "nothing: no such run directory"),
    ]
    status, _, stderr = run(["ensemble", first, first, "--out", first])
    assert status == 2 and "model.pt' would replace the input RUN" in stderr, stderr
    for members, message in cases:
        out = tmp_path / "out"
        status, stdout, stderr = run(["ensemble", *members, "--out", out])
        assert status == 2 and message in stderr, stderr
        assert stderr.count("\n") == 1 and not out.exists() and stdout == ""


@pytest.mark.slow
def test_benchmark_writes_its_table_csv_and_plot(train_file, test_file, tmp_path):
    out = tmp_path / "results"
    argv = ["benchmark", "--train", train_file, "--test", test_file, "--methods", "wdcnn,rf"]
    argv += ["--snr", "-5,10", "--out", out, *TRAIN_OPTIONS[:2], "--epochs", 2, "--threads", 1]
    status, stdout, stderr = run(argv)
    assert status == 0, stderr
    assert {p.name for p in out.iterdir()} == {
        "benchmark.md",
        "benchmark.csv",
        "benchmark.png",
        "wdcnn",
        "rf",
    }  # the noisy copies of the test file are gone
    rows = list(csv.DictReader((out / "benchmark.csv").open()))
    assert [(row["method"], row["snr_db"]) for row in rows] == [
        (method, level) for method in ("wdcnn", "rf") for level in ("clean", "-5.0", "10.0")
    ]
    accuracy = {(row["method"], row["snr_db"]): float(row["accuracy"]) for row in rows}
    assert all(0 <= value <= 1 for value in accuracy.values())
    assert accuracy["rf", "clean"] >= 0.8 and accuracy["rf", "-5.0"] < accuracy["rf", "clean"]
    table = (out / "benchmark.md").read_text().strip()
    assert stdout.strip() == table
    assert table.splitlines()[0] == "| method | clean | -5 dB | 10 dB |"
    assert len(table.splitlines()) == 4
    assert (out / "benchmark.png").read_bytes()[:4] == b"\x89PNG"
    reports = json.loads((out / "rf" / "reports.json").read_text())
    assert [report["snr_db"] for report in reports] == ["clean", -5.0, 10.0]
    assert [report["accuracy"] for report in reports] == [
        accuracy["rf", level] for level in ("clean", "-5.0", "10.0")
    ]
    assert set(REPORT_KEYS) <= set(reports[0])


def test_version():
    with pytest.raises(SystemExit) as exit_info, contextlib.redirect_stdout(io.StringIO()) as out:
        main(["--version"])
    assert exit_info.value.code == 0 and out.getvalue().startswith("bearingsim ")


# ---- input errors ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory, test_file):
    """Files that are not usable datasets: no HDF5, HDF5 without the schema, no rpm."""
    root = tmp_path_factory.mktemp("bad")
    (root / "text.h5").write_text("not HDF5")
    with h5py.File(root / "bare.h5", "w") as file:
        file["signals"] = np.zeros((2, 1, 100), dtype=np.float32)
    data = read_dataset(test_file)
    write_dataset(
        root / "no_rpm.h5",
        data.signals,
        fs=data.fs,
        labels=data.labels,
        label_names=data.label_names,
        channels=data.channels,
        conditions={"load_n": data.conditions["load_n"]},
        config_toml=data.config,
        bearing=data.bearing,
    )
    with h5py.File(test_file, "r") as full, h5py.File(root / "empty.h5", "w") as empty:
        empty.attrs.update(full.attrs)  # the layout of the schema with 0 samples
        for name in ["signals", "labels", *(f"conditions/{c}" for c in full["conditions"])]:
            node = full[name]
            copy = empty.create_dataset(name, shape=(0, *node.shape[1:]), dtype=node.dtype)
            copy.attrs.update(node.attrs)
        empty.attrs[METADATA_ATTR] = metadata_digest(empty)
    return root


def _future_checkpoint(run_dir, tmp_path):
    content = torch.load(run_dir / "model.pt", weights_only=True)
    future = tmp_path / "future"
    future.mkdir()
    torch.save({**content, "format_version": 99, "bearingsim_version": "9.0"}, future / "model.pt")
    return future


ERRORS = [
    # (argv after the command, with {train}, {test}, {bad}, {run}, {future}, {out}; message)
    (["train", "--data", "{out}/missing.h5"], "missing.h5: no such dataset file"),
    (["train", "--data", "{bad}/text.h5"], "text.h5: cannot open as HDF5"),
    (["train", "--data", "{bad}/bare.h5"], "bare.h5: missing attribute 'schema_version'"),
    (["train", "--data", "{train}", "--model", "knn"], "argument --model: invalid choice: 'knn'"),
    (["train", "--data", "{train}", "--input", "wavelet"], "argument --input: invalid choice"),
    (
        ["train", "--data", "{bad}/no_rpm.h5", "--input", "order", "--window", "1024"],
        "no_rpm.h5: representation 'order' needs the condition 'rpm'",
    ),
    (
        ["train", "--data", "{bad}/no_rpm.h5", "--model", "rf", "--window", "1024"],
        "no_rpm.h5: the classical classifiers'",
    ),
    (
        ["train", "--data", "{bad}/no_rpm.h5"],
        "no_rpm.h5: window in shaft revolutions needs the condition 'rpm'",
    ),
    (
        ["train", "--data", "{train}", "--window", "10min"],
        "window '10min': unit 'min' is not s or rev; give points (4096), seconds (0.34s)",
    ),
    (
        ["train", "--data", "{train}", "--window", "0.001s"],
        "train.h5: window '0.001s' is 12 points at 12000 Hz, fewer than 64",
    ),
    (
        ["train", "--data", "{train}", "--window", "8192"],
        "window of 8192 points at 12000 Hz is longer",
    ),
    (
        ["train", "--data", "{train}", "--split", "by-condition", "--split-condition", "shift"],
        "split by-condition needs a condition of the file, got 'shift'",
    ),
    (
        ["train", "--data", "{train}", "--model", "svm", "--input", "fft"],
        "input 'fft': the classical classifiers",
    ),
    (["train", "--data", "{train}", "--epochs", "0"], "epochs must be >= 1"),
    (
        ["train", "--data", "{train}", "--input", "raw", "--max-order", "20"],
        "max_order: options of the neural",
    ),
    (
        ["train", "--data", "{train}", "--input", "order", "--order-bins", "1"],
        "order: n_bins must be an integer >= 2",
    ),
    (["evaluate", "--model", "{future}", "--data", "{test}"], "format_version 99 is not supported"),
    (["evaluate", "--model", "{out}/nothing", "--data", "{test}"], "no such run directory"),
    (["evaluate", "--model", "{run}", "--data", "{bad}/bare.h5"], "missing attribute"),
    (
        ["evaluate", "--model", "{run}", "--data", "{test}", "--report", "{out}/no/r.json"],
        "--report",
    ),
    (["predict", "--model", "{run}", "--data", "{out}/missing.h5"], "no such dataset file"),
    # before: numpy's and scikit-learn's messages of empty arrays, naming no file
    (["evaluate", "--model", "{run}", "--data", "{bad}/empty.h5"], "empty.h5 holds no samples"),
    (["predict", "--model", "{run}", "--data", "{bad}/empty.h5"], "empty.h5 holds no samples"),
    (
        ["benchmark", "--train", "{train}", "--test", "{test}", "--methods", "wdcnn,knn"],
        "unknown method(s) knn; allowed: wdcnn, resnet1d, rf, svm",
    ),
    (
        ["benchmark", "--train", "{train}", "--test", "{bad}/no_rpm.h5", "--methods", "rf"],
        "no_rpm.h5: the classical classifiers'",
    ),
    (
        ["benchmark", "--train", "{train}", "--test", "{test}", "--methods", "rf", "--snr", "a,b"],
        "--snr takes comma-separated numbers",
    ),
]
if not torch.cuda.is_available():
    ERRORS.append((["train", "--data", "{train}", "--device", "cuda"], "CUDA is not available"))


@pytest.mark.parametrize(
    ("argv", "message"), ERRORS, ids=[" ".join(e[0][:1] + e[0][3:5]) for e in ERRORS]
)
def test_input_errors_are_one_line_with_status_2_and_write_nothing(
    argv, message, train_file, test_file, bad_files, run_dir, tmp_path
):
    out = tmp_path / "out"
    values = {
        "train": train_file,
        "test": test_file,
        "bad": bad_files,
        "run": run_dir[0],
        "future": _future_checkpoint(run_dir[0], tmp_path) if "{future}" in argv else "",
        "out": out,
    }
    argv = [arg.format(**values) for arg in argv]
    if argv[0] in ("train", "benchmark") and "--out" not in argv:
        argv += ["--out", str(out / "result")]
    status, stdout, stderr = run(argv + ["--threads", "1"])
    assert status == 2, stderr
    assert stderr.count("\n") == 1 and stderr.startswith("diagnosis: error: "), stderr
    assert message in stderr
    assert not out.exists() and stdout == ""
