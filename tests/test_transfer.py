"""diagnosis.transfer and `diagnosis transfer`: every method on a tiny source/target pair whose
target is the source seen through another sensor resonance; adaptation beats the source-only
model there; finetune keeps its labelled recordings out of the test set; classes matched by
name; input errors (exit status 2, nothing written)."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.signal import iirpeak, lfilter

import diagnosis.data
import diagnosis.groups
import diagnosis.metadata
from datagen.geometry import bearing
from datagen.io import read_dataset, write_dataset
from diagnosis.checkpoint import load_checkpoint
from diagnosis.config import TrainConfig
from diagnosis.data import WindowDataset
from diagnosis.finetune import finetune_split
from diagnosis.groups import RECORDING_CONDITION, UNGROUPED, read_groups
from diagnosis.losses import coral_loss, dann_coefficient, multi_kernel_mmd
from diagnosis.transfer import TRANSFER_METHODS, AdaBN, TransferConfig, transfer

from .conftest import CLASSES, DATASET_REPORT_KEYS, WINDOW, rewritten
from .test_diagnosis_cli import run
from .test_training import quiet

pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.slow]  # all train models

OUTPUTS = ["confusion.png", "embedding.png", "metrics.json", "model.pt"]
TRAINING = TrainConfig(model="wdcnn", window=WINDOW, epochs=6, batch_size=32, seed=0)
QUICK = ["--window", WINDOW, "--epochs", 2, "--batch-size", 32, "--threads", 1, "--members", 1]
WDCNN = ["--model", "wdcnn"]
"""The model of the command-line runs below, as of TRAINING (no longer the default)."""
SAMPLES_PER_RECORDING = 2
RESONANCE_HZ = 1500.0
"""Centre of the target's sensor resonance (quality factor 3), far from the source's."""


def write_like(path, data, keep, signals=None, label_names=None, labels=None, recordings=True):
    """Samples `keep` of dataset `data` written to `path` (signals, label names and labels
    replaceable), with a recording id per SAMPLES_PER_RECORDING consecutive samples of a
    class."""
    conditions = {name: (values[keep], units) for name, (values, units) in data.conditions.items()}
    if recordings:
        classes = data.labels[keep]
        rank = np.array([np.count_nonzero(classes[:i] == c) for i, c in enumerate(classes)])
        ids = 1000 * classes + rank // SAMPLES_PER_RECORDING
        conditions[RECORDING_CONDITION] = (ids.astype(np.float64), "1")
    write_dataset(
        path,
        data.signals[keep] if signals is None else signals,
        fs=data.fs,
        labels=data.labels[keep] if labels is None else labels,
        label_names=data.label_names if label_names is None else label_names,
        channels=data.channels,
        conditions=conditions,
        config_toml=data.config,
        bearing=data.bearing,
    )
    return path


@pytest.fixture(scope="module")
def shifted_target(train_file, tmp_path_factory):
    """The source's records through a 1.5 kHz sensor resonance, 3x gain: another domain."""
    data = read_dataset(train_file)
    b, a = iirpeak(RESONANCE_HZ, 3.0, data.fs)
    signals = 3.0 * lfilter(b, a, data.signals.astype(np.float64), axis=-1)
    path = tmp_path_factory.mktemp("transfer") / "shifted.h5"
    return write_like(path, data, np.arange(len(data.labels)), signals=signals)


@pytest.fixture(scope="module")
def shifted_runs(train_file, shifted_target, tmp_path_factory):
    """method -> (run directory, metrics) of none, adabn and coral on the shifted target, with
    a group table naming the healthy recordings ("healthy recordings" and "named") and the
    inner ones ("inner recordings" and "named"), the outer ones left ungrouped."""
    root = tmp_path_factory.mktemp("transfer-runs")
    ids = np.unique(read_dataset(shifted_target, False).conditions[RECORDING_CONDITION][0])
    named = [f"{i:g},{CLASSES[int(i) // 1000]} recordings|named\n" for i in ids if i < 2000]
    (root / "groups.csv").write_text("recording,group\n" + "".join(named))
    return {
        method: (
            root / method,
            transfer(
                train_file,
                shifted_target,
                root / method,
                TransferConfig(method=method, training=TRAINING, members=1),
                log=quiet,
                groups=read_groups(root / "groups.csv"),
            ),
        )
        for method in ("none", "adabn", "coral")
    }


def test_adabn_and_coral_beat_the_source_only_model_on_a_shifted_domain(shifted_runs):
    none = shifted_runs["none"][1]
    best = none["source"]["history"][none["source"]["best_epoch"] - 1]
    assert best["val_accuracy"] >= 0.9  # the source itself is learnt
    assert none["report"]["accuracy"] < 0.8  # the resonance shift hurts (measured 0.68)
    for method in ("adabn", "coral"):
        metrics = shifted_runs[method][1]
        # measured: adabn 0.93, coral 0.91 against 0.68 (seed 0, one thread)
        assert metrics["report"]["accuracy"] >= none["report"]["accuracy"] + 0.15, method
        # the same seed gives the same source-only model inside every run
        assert metrics["source_only_accuracy"] == none["report"]["accuracy"]
        assert metrics["source_only_report"] == none["report"]
        assert metrics["protocol"].startswith("transductive")
        assert metrics["test"]["adaptation_windows"] == metrics["test"]["windows"] == 270


def test_the_report_gives_the_groups_of_the_target_recordings(shifted_runs):
    metrics = shifted_runs["coral"][1]
    report = metrics["report"]
    assert metrics["groups"] == "groups.csv"
    by_group = report["by_group"]
    assert list(by_group) == ["healthy recordings", "named", "inner recordings", UNGROUPED]
    for name in ("healthy", "inner"):
        entry, of_class = by_group[f"{name} recordings"], report["per_class"][name]
        assert entry["windows"] == of_class["support"]
        assert entry["accuracy"] == pytest.approx(of_class["recall"])
        assert entry["recall"] == {name: pytest.approx(of_class["recall"])}
    ungrouped = by_group[UNGROUPED]
    assert ungrouped["recall"] == {"outer": pytest.approx(report["per_class"]["outer"]["recall"])}
    assert min(ungrouped["recordings"]) >= 2000  # the outer recordings
    named = by_group["named"]
    assert (
        named["windows"]
        == report["per_class"]["healthy"]["support"] + report["per_class"]["inner"]["support"]
    )
    assert named["balanced_accuracy"] == pytest.approx(np.mean(list(named["recall"].values())))


def test_runs_write_a_checkpoint_that_evaluate_reproduces(shifted_runs, shifted_target, tmp_path):
    for method, (out, metrics) in shifted_runs.items():
        assert sorted(p.name for p in out.iterdir()) == OUTPUTS, method
        assert list(metrics["report"]) == DATASET_REPORT_KEYS
        assert json.loads((out / "metrics.json").read_text()) == metrics
        for image in ("confusion.png", "embedding.png"):
            assert (out / image).read_bytes()[:4] == b"\x89PNG"
        checkpoint = torch.load(out / "model.pt", weights_only=True)
        assert checkpoint["transfer"]["method"] == method
        assert checkpoint["transfer"]["target"]["file"] == shifted_target.name
        assert load_checkpoint(out).label_names == CLASSES
    # the adapted batch-norm statistics are in the checkpoint: evaluate gives the same report
    report = tmp_path / "report.json"
    out, metrics = shifted_runs["adabn"]
    argv = ["evaluate", "--model", out, "--data", shifted_target, "--report", report]
    assert run(argv + ["--threads", 1])[0] == 0
    assert json.loads(report.read_text())["accuracy"] == metrics["report"]["accuracy"]


@pytest.mark.parametrize("method", ["mmd", "dann"])
def test_the_other_unsupervised_methods_run_from_the_command_line(
    method, train_file, shifted_target, tmp_path
):
    out = tmp_path / method
    argv = ["transfer", "--source", train_file, "--target", shifted_target, "--method", method]
    status, stdout, stderr = run([*argv, "--out", out, *QUICK, *WDCNN])
    assert status == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == OUTPUTS
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == method and metrics["parameters"]["adapt_weight"] == 1.0
    assert len(metrics["adaptation"]["history"]) >= 1
    assert stdout.startswith(f"balanced accuracy {metrics['report']['balanced_accuracy']:.4f}")


def test_members_train_a_seed_ensemble_whose_first_member_is_the_single_run(
    train_file, shifted_target, tmp_path
):
    """--members 2 --seed 4 trains and adapts (AdaBN) the models of training seeds 4 and 5 on
    one split of the source (the split's seed is --seed) and saves their average: its first
    member is the model of the single run at seed 4 (trained stacked with the second: up to
    rounding), its second another model."""
    argv = ["transfer", "--source", train_file, "--target", shifted_target, "--method", "adabn"]
    outs = {name: tmp_path / name for name in ("both", "single")}
    for name, extra in (("both", ["--members", 2]), ("single", [])):
        status, _, stderr = run([*argv, "--seed", 4, "--out", outs[name], *QUICK, *WDCNN, *extra])
        assert status == 0, stderr
    ensemble, single = load_checkpoint(outs["both"]), load_checkpoint(outs["single"])
    assert ensemble.name == "ensemble"
    first, second = ensemble.model.members
    for key, value in single.model.state_dict().items():
        torch.testing.assert_close(first.state_dict()[key], value)
    assert not torch.equal(second.head.weight, first.head.weight)
    metrics = json.loads((outs["both"] / "metrics.json").read_text())
    assert len(metrics["adaptation"]["members"]) == 2
    status, _, stderr = run([*argv, "--out", tmp_path / "none", *QUICK, "--members", 0])
    assert status == 2 and "members must be >= 1" in stderr
    assert not (tmp_path / "none").exists()


def test_finetune_tests_on_recordings_other_than_its_labelled_ones(
    train_file, shifted_target, tmp_path
):
    out = tmp_path / "finetune"
    argv = ["transfer", "--source", train_file, "--target", shifted_target, "--method"]
    argv += ["finetune", "--target-labels", 5, "--finetune-steps", 20, "--out", out, *QUICK]
    argv += WDCNN
    status, _, stderr = run(argv)
    assert status == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == OUTPUTS
    metrics = json.loads((out / "metrics.json").read_text())
    adaptation = metrics["adaptation"]
    recordings = read_dataset(shifted_target, load_signals=False).conditions["recording"][0]
    labelled = {window["sample"] for window in adaptation["labelled_windows"]}
    test = set(metrics["test"]["samples"])
    assert len(adaptation["labelled_windows"]) == 5 * len(CLASSES)
    assert labelled <= set(adaptation["held_samples"]) and not test & set(
        adaptation["held_samples"]
    )
    assert not set(recordings[list(labelled)]) & set(recordings[list(test)])
    assert len(test) + len(adaptation["held_samples"]) == 90
    assert metrics["report"]["labels"] == CLASSES
    assert sum(map(sum, metrics["report"]["confusion"])) == metrics["test"]["windows"]


def test_a_label_seed_gives_runs_at_two_seeds_the_same_labels_and_they_average(
    train_file, shifted_target, tmp_path
):
    dataset = WindowDataset(shifted_target, window=WINDOW)
    recordings = read_dataset(shifted_target, load_signals=False).conditions["recording"][0]
    drawn = {
        seed: set(dataset.samples[finetune_split(dataset, recordings, np.arange(3), 5, seed)[0]])
        for seed in (0, 3)
    }
    assert drawn[0] != drawn[3]  # the label seed, not the training seed, must decide
    runs = []
    for seed in (0, 1):
        out = tmp_path / f"seed{seed}"
        argv = ["transfer", "--source", train_file, "--target", shifted_target, "--method"]
        argv += ["finetune", "--target-labels", 5, "--finetune-steps", 20, "--label-seed", 3]
        status, _, stderr = run([*argv, "--seed", seed, "--out", out, *QUICK, *WDCNN])
        assert status == 0, stderr
        metrics = json.loads((out / "metrics.json").read_text())
        labelled = {window["sample"] for window in metrics["adaptation"]["labelled_windows"]}
        assert labelled == drawn[3] and metrics["parameters"]["label_seed"] == 3
        runs.append((out, metrics["test"]["samples"]))
    assert runs[0][1] == runs[1][1]
    status, _, stderr = run(["ensemble", runs[0][0], runs[1][0], "--out", tmp_path / "both"])
    assert status == 0, stderr


def test_finetune_with_k_labels_beats_the_source_only_model_on_a_shifted_domain(
    train_file, shifted_target, tmp_path
):
    config = TransferConfig(method="finetune", training=TRAINING, target_labels=5, members=1)
    metrics = transfer(train_file, shifted_target, tmp_path / "run", config, log=quiet)
    accuracy, source_only = metrics["report"]["accuracy"], metrics["source_only_accuracy"]
    print(f"finetune K=5: {accuracy:.4f}, source only on the same windows {source_only:.4f}")
    # measured: 0.885 against 0.687 (seed 0, one thread)
    assert accuracy >= source_only + 0.15
    assert metrics["parameters"]["steps"] == 200 and len(metrics["adaptation"]["history"]) == 10
    # 5 labelled windows per class plus every window // 16 offset in their samples
    assert metrics["adaptation"]["training_windows"] > 15


def test_the_source_weight_decides_between_simulated_and_real_labels_where_they_disagree(
    train_file, tmp_path
):
    """Target: the source's own records with 'inner' and 'outer' swapped. Fine-tuned on 5
    labelled windows per class, a model follows the target's names the more, the less weight
    the source batches (which say the opposite) get."""
    data = read_dataset(train_file)
    swapped = np.array([CLASSES.index(name) for name in ("healthy", "outer", "inner")])
    target = write_like(
        tmp_path / "swapped.h5", data, np.arange(len(data.labels)), labels=swapped[data.labels]
    )
    accuracy = {}
    for weight in (0.0, 1.0):
        config = TransferConfig(
            method="finetune",
            training=TRAINING,
            target_labels=5,
            finetune_source_weight=weight,
            members=1,
        )
        metrics = transfer(train_file, target, tmp_path / f"run{weight}", config, log=quiet)
        assert metrics["parameters"]["source_weight"] == weight
        accuracy[weight] = metrics["report"]["accuracy"]
    print(f"swapped target, accuracy by source weight: {accuracy}")
    # measured: 0.746 at weight 0, 0.345 at weight 1 (= the source-only model's)
    assert accuracy[0.0] >= accuracy[1.0] + 0.25


def test_finetune_split_draws_whole_recordings_until_k_windows_per_class(shifted_target):
    dataset = WindowDataset(shifted_target, window=WINDOW)  # 3 windows per sample
    recordings = read_dataset(shifted_target, load_signals=False).conditions["recording"][0]
    for k, recordings_per_class in ((1, 1), (6, 1), (7, 2)):
        labelled, held, chosen = finetune_split(dataset, recordings, np.arange(3), k, seed=4)
        assert [len(ids) for ids in chosen.values()] == [recordings_per_class] * 3
        assert np.bincount(dataset.labels[labelled]).tolist() == [k] * 3
        assert set(dataset.samples[labelled]) <= set(held)
        assert set(recordings[held]) == {i for ids in chosen.values() for i in ids}
        again = finetune_split(dataset, recordings, np.arange(3), k, seed=4)
        assert np.array_equal(again[0], labelled) and again[2] == chosen


def test_spread_labels_come_one_window_each_from_as_many_recordings(shifted_target):
    dataset = WindowDataset(shifted_target, window=WINDOW)
    recordings = read_dataset(shifted_target, load_signals=False).conditions["recording"][0]
    window_recordings = recordings[dataset.samples]
    available = {  # recordings per class
        label: np.unique(window_recordings[dataset.labels == label]).size for label in range(3)
    }
    for k in (1, 2, 3):
        labelled, held, chosen = finetune_split(
            dataset, recordings, np.arange(3), k, seed=4, spread=True
        )
        assert np.bincount(dataset.labels[labelled]).tolist() == [k] * 3
        for label, name in enumerate(dataset.label_names):
            of_class = labelled[dataset.labels[labelled] == label]
            used = window_recordings[of_class]
            assert len(chosen[name]) == min(k, available[label])
            # one window per recording until every chosen recording has one
            assert np.unique(used).size == min(k, available[label]), (k, name, used)
        assert set(recordings[held]) == {i for ids in chosen.values() for i in ids}
    assert min(available.values()) >= 2  # the fixture exercises more than one recording


def test_a_prediction_of_a_class_the_target_lacks_is_an_error(train_file, tmp_path):
    # the source's own inner-race records, labelled "outer" in a target without "inner": a
    # model that learnt the source calls them inner, a class the target lacks
    data = read_dataset(train_file)
    inner = np.flatnonzero(data.labels == CLASSES.index("inner"))
    target = write_like(
        tmp_path / "no_inner.h5",
        data,
        inner,
        label_names=["healthy", "outer"],
        labels=np.ones(inner.size, dtype=np.int64),
    )
    config = TransferConfig(method="none", training=TRAINING, members=1)
    metrics = transfer(train_file, target, tmp_path / "run", config, log=quiet)
    report = metrics["report"]
    assert metrics["labels"] == {
        "common": ["healthy", "outer"],
        "source_only": ["inner"],
        "target_only": [],
    }
    assert report["labels"] == CLASSES  # the model keeps all source classes
    confusion = np.array(report["confusion"])
    as_inner = confusion[CLASSES.index("outer"), CLASSES.index("inner")]
    assert as_inner >= 0.8 * inner.size * 3  # nearly all windows predicted inner ...
    assert report["accuracy"] == pytest.approx(confusion[2, 2] / (inner.size * 3))  # ... errors
    assert report["accuracy"] <= 0.2
    assert report["per_class"]["inner"]["absent"] and report["per_class"]["inner"]["f1"] == 0.0


def test_losses_vanish_for_identical_domains_and_grow_with_a_shift():
    generator = torch.Generator().manual_seed(0)
    source = torch.randn(64, 8, generator=generator)
    target = torch.randn(64, 8, generator=generator)
    assert float(coral_loss(source, source)) == 0.0
    assert float(coral_loss(source, 3 * target)) > 10 * float(coral_loss(source, target))
    assert abs(float(multi_kernel_mmd(source, source))) < 1e-6
    assert float(multi_kernel_mmd(source, target + 2)) > 10 * float(
        multi_kernel_mmd(source, target)
    )
    assert dann_coefficient(0.0) == 0.0 and dann_coefficient(1.0) == pytest.approx(1, abs=1e-4)


def test_a_window_in_revolutions_is_sized_on_the_source_not_the_target(train_file, tmp_path):
    data = read_dataset(train_file)
    rpm, units = data.conditions["rpm"]
    data.conditions["rpm"] = (1.2 * rpm, units)  # the target runs 20 % faster
    target = write_like(tmp_path / "faster.h5", data, np.arange(len(data.labels)))
    training = TrainConfig(model="wdcnn", window="2rev", epochs=1, batch_size=32)
    config = TransferConfig("none", training, members=1)
    metrics = transfer(train_file, target, tmp_path / "run", config, log=quiet)
    points = round(2 * 60 / np.median(rpm) * data.fs)  # 966 at the source's median 1491 rpm
    assert metrics["windows"]["window_points"] == points
    assert metrics["windows"]["rpm"] == pytest.approx(np.median(rpm))
    assert metrics["test"]["windows"] == 90 * (3600 // points)
    checkpoint = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    assert checkpoint["input"]["window"] == points  # what evaluate reads files with
    assert checkpoint["training"]["window"] == metrics["training"]["window"] == "2rev"


def test_a_method_is_one_registry_entry_and_each_file_is_read_once(
    train_file, tmp_path, monkeypatch
):
    # a new method: a TransferMethod subclass in TRANSFER_METHODS, nothing else edited
    adapted = []

    class Shrunk(AdaBN):
        protocol = "test protocol"

        def parameters(self):
            return {"factor": 0.5}

        def adapt(self, run, training, meta, source_only):
            model, record = super().adapt(run, training, meta, source_only)
            adapted.append(training.seed)
            return model, {**record, "shrunk": True}

    monkeypatch.setitem(TRANSFER_METHODS, "shrunk", Shrunk)
    reads = []
    real = diagnosis.data.read_dataset

    def counted(path, load_signals=True):
        reads.append(Path(path).name)
        return real(path, load_signals)

    for module in (diagnosis.data, diagnosis.groups, diagnosis.metadata):
        monkeypatch.setattr(module, "read_dataset", counted)
    target = write_like(tmp_path / "target.h5", read_dataset(train_file), np.arange(30))
    config = TransferConfig(method="shrunk", training=TRAINING, members=2)
    metrics = transfer(train_file, target, tmp_path / "run", config, log=quiet)
    assert adapted == [TRAINING.seed, TRAINING.seed + 1]
    assert metrics["parameters"] == {"factor": 0.5}
    assert metrics["protocol"] == "test protocol"
    assert [member["shrunk"] for member in metrics["adaptation"]["members"]] == [True, True]
    assert metrics["test"]["adaptation_windows"] == metrics["test"]["windows"]
    assert sorted(reads) == sorted([train_file.name, target.name])  # once each


# ---- input errors ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bad_targets(train_file, tmp_path_factory):
    """Targets that transfer refuses: no class in common, no recording id."""
    root = tmp_path_factory.mktemp("bad-targets")
    data = read_dataset(train_file)
    keep = np.arange(6)
    write_like(root / "ball.h5", data, keep, label_names=["ball"], labels=np.zeros(6, np.int64))
    write_like(root / "no_recording.h5", data, keep, recordings=False)
    (root / "unknown.csv").write_text("recording,group\n0,a\n999,b\n")
    return root


FINETUNE = ["--method", "finetune", "--target-labels", "1"]
ERRORS = [
    # (argv after the command, with {source}, {target}, {bad}, {out}; message)
    (["--source", "{out}/missing.h5", "--target", "{target}", *FINETUNE], "--source"),
    (
        ["--source", "{source}", "--target", "{out}/missing.h5", "--method", "none"],
        "missing.h5: no such dataset",
    ),
    (
        ["--source", "{source}", "--target", "{bad}/ball.h5", "--method", "coral"],
        "ball.h5: no class in common with the source",
    ),
    (
        ["--source", "{source}", "--target", "{target}", *FINETUNE[:3], "100"],
        "--target-labels 100: class 'healthy' has only 93 windows",
    ),
    (
        ["--source", "{source}", "--target", "{bad}/no_recording.h5", *FINETUNE],
        "no_recording.h5: method 'finetune' needs the condition 'recording'",
    ),
    (
        ["--source", "{source}", "--target", "{target}", *FINETUNE[:2]],
        "'finetune' needs --target-labels",
    ),
    (
        ["--source", "{source}", "--target", "{target}", "--method", "coral", *FINETUNE[2:]],
        "--target-labels applies to method 'finetune'",
    ),
    (
        ["--source", "{source}", "--target", "{target}", "--method", "none", "--label-seed", "1"],
        "--label-seed applies to method 'finetune', not 'none'",
    ),
    (
        ["--source", "{source}", "--target", "{target}", *FINETUNE, "--finetune-source-weight=-1"],
        "finetune_source_weight must be >= 0, got -1.0",
    ),
    (["--source", "{source}", "--target", "{target}", "--method", "mixup"], "invalid choice"),
    (
        [
            "--source",
            "{source}",
            "--target",
            "{target}",
            "--method",
            "none",
            "--groups",
            "{bad}/unknown.csv",
        ],
        "unknown.csv: 1 recording(s) not in shifted.h5: 999 (row 3)",
    ),
    (
        ["--source", "{source}", "--target", "{target}", "--method", "none", "--model", "rf"],
        "argument --model: invalid choice: 'rf'",
    ),
]


@pytest.mark.parametrize(("argv", "message"), ERRORS, ids=[e[1][:30] for e in ERRORS])
def test_input_errors_are_one_line_with_status_2_and_write_nothing(
    argv, message, train_file, shifted_target, bad_targets, tmp_path
):
    out = tmp_path / "out"
    values = {"source": train_file, "target": shifted_target, "bad": bad_targets, "out": out}
    argv = ["transfer", *[arg.format(**values) for arg in argv]]
    status, stdout, stderr = run([*argv, "--out", out / "run", *QUICK])
    assert status == 2, stderr
    assert stderr.count("\n") == 1 and stderr.startswith("diagnosis: error: "), stderr
    assert message in stderr
    assert not out.exists() and stdout == ""


def test_physics_pseudo_labels_keep_what_the_envelope_supports():
    from diagnosis.selftrain import physics_pseudo_labels

    labels = ["healthy", "inner", "outer", "ball", "compound"]
    #                       inner  outer  ball   (FAMILIES order)
    present = np.array(
        [
            [False, False, False],  # 0: predicted healthy, no line: kept
            [True, False, False],  # 1: predicted healthy, an inner line: dropped
            [True, False, False],  # 2: predicted inner with its line: kept
            [False, True, False],  # 3: predicted inner, only an outer line: dropped
            [True, True, False],  # 4: predicted outer with outer and inner lines: kept
            [False, False, True],  # 5: predicted ball with its line: kept
            [False, True, True],  # 6: predicted compound: never kept
        ]
    )
    predicted = np.array([0, 0, 1, 1, 2, 3, 4])
    assert physics_pseudo_labels(predicted, present, labels).tolist() == [0, 2, 4, 5]


def test_selftrain_fine_tunes_on_the_windows_the_envelope_supports(
    train_file, shifted_target, tmp_path
):
    out = tmp_path / "selftrain"
    argv = ["transfer", "--source", train_file, "--target", shifted_target, "--method"]
    argv += ["selftrain", "--finetune-steps", 10, "--out", out, *QUICK, *WDCNN]
    status, _, stderr = run([*argv, "--window", 3600])  # whole samples: lines the envelope resolves
    assert status == 0, stderr
    metrics = json.loads((out / "metrics.json").read_text())
    adaptation = metrics["adaptation"]
    assert metrics["protocol"].startswith("transductive")
    assert 0 < adaptation["kept_windows"] <= metrics["test"]["windows"]
    assert sum(adaptation["kept_per_class"].values()) == adaptation["kept_windows"]
    assert adaptation["evidence"]["false_alarm"] == 0.01
    assert f"{adaptation['kept_windows']} of {metrics['test']['windows']}" in stderr


def test_a_one_class_source_is_refused_naming_the_file_and_its_class(train_file, tmp_path):
    data = read_dataset(train_file)
    keep = np.flatnonzero(data.labels == data.labels[0])
    source = write_like(tmp_path / "one.h5", data, keep)
    out = tmp_path / "run"
    status, _, stderr = run(
        ["transfer", "--source", source, "--target", train_file, "--out", out, *QUICK]
    )
    name = data.label_names[data.labels[0]]
    assert status == 2 and not out.exists()
    assert f"one.h5: only class {name} is present; a classifier needs samples of at least 2" in (
        stderr
    )


def test_a_source_of_a_higher_rate_warns_of_the_band_the_target_lacks(train_file, tmp_path):
    """Before: a 24 kHz source on a 12 kHz target said nothing (predict warns)."""
    fast = rewritten(train_file, tmp_path / "fast.h5", fs=2 * read_dataset(train_file).fs)
    argv = ["transfer", "--source", fast, "--target", train_file, "--method", "none"]
    argv += ["--out", tmp_path / "run"]
    status, _, stderr = run([*argv, *QUICK, "--epochs", 1, *WDCNN])
    assert status == 0, stderr
    assert (
        f"warning: {train_file} is sampled at 12000 Hz, the model at 24000 Hz: the file holds "
        "nothing from 6000 to 12000 Hz"
    ) in stderr


def test_a_target_of_another_bearing_is_refused_unless_asked(train_file, tmp_path):
    """Before: a source of one bearing was trained and scored on a target of another."""
    data = read_dataset(train_file)
    other = rewritten(train_file, tmp_path / "6203.h5", bearing=bearing("6203"))
    argv = ["transfer", "--source", train_file, "--target", other, "--method", "none"]
    argv += ["--out", tmp_path / "run"]
    trained = f"the model of --source {train_file} was made for bearing {data.bearing.name}"
    status, _, stderr = run([*argv, *QUICK, "--epochs", 1, *WDCNN])
    assert status == 2 and not (tmp_path / "run").exists()
    assert trained in stderr and f"{other} is bearing 6203-2RS at 12000 Hz" in stderr
    status, _, stderr = run([*argv, *QUICK, "--epochs", 1, *WDCNN, "--other-bearing"])
    assert status == 0 and f"warning: {trained}" in stderr, stderr


def test_a_target_that_is_the_source_is_scored_on_its_validation_samples_only(train_file, tmp_path):
    """Before: the source's training windows were scored as target windows, without a word."""
    lines = []
    training = replace(TRAINING, epochs=1)
    config = TransferConfig("none", training=training, members=1)
    metrics = transfer(train_file, train_file, tmp_path / "run", config, log=lines.append)
    trained = metrics["source"]["train_samples"]
    assert metrics["test"]["source_training_samples"] == trained
    assert metrics["test"]["samples"] == metrics["source"]["validation_samples"]
    warning = (
        f"warning: {train_file} is the source file: its {len(trained)} training samples "
        f"({metrics['source']['train_windows']} windows) kept out of adaptation and test"
    )
    assert any(line.startswith(warning) for line in lines), lines


def test_an_unlabelled_manifest_goes_from_import_to_verdicts_per_recording(train_file, tmp_path):
    """A machine whose state nobody knows: rows without a label import as 'unknown'; transfer
    adapts to them and prints a verdict per recording (no score), predict --per-recording of
    its model the same table; evaluate and a training on them are refused."""
    data = read_dataset(train_file)
    rows = []
    for k, name in enumerate(CLASSES):  # one sample of each class, as a recording of its own
        sample = int(np.flatnonzero(data.labels == k)[0])
        np.save(tmp_path / f"{name}.npy", data.signals[sample, data.channels.index("y")])
        rows.append(f"{name}.npy,,{data.fs:g},{float(data.conditions['rpm'][0][sample])!r}")
    (tmp_path / "manifest.csv").write_text("path,label,fs,rpm\n" + "\n".join(rows) + "\n")
    target = tmp_path / "machine.h5"
    options = ["--length", data.shape[2], "--bearing", data.bearing.name]
    status, _, stderr = run(
        ["import", "manifest", tmp_path / "manifest.csv", "--out", target, *options]
    )
    assert status == 0, stderr
    assert read_dataset(target, load_signals=False).label_names[-1] == "unknown"

    out = tmp_path / "run"
    argv = ["transfer", "--source", train_file, "--target", target, "--method", "adabn"]
    status, stdout, stderr = run([*argv, "--out", out, *QUICK, *WDCNN])
    assert status == 0, stderr
    assert "target unlabelled: a verdict for each of its 3 recordings, no score" in stderr
    lines = stdout.splitlines()
    assert lines[0].split() == ["recording", "windows", "label", "predicted"] + [
        f"p_{name}" for name in CLASSES
    ]
    assert [line.split()[2] for line in lines[1:]] == ["unknown"] * 3
    assert "accuracy" not in stdout and sorted(p.name for p in out.iterdir()) == [
        "embedding.png",
        "metrics.json",
        "model.pt",
    ]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["report"]["scored"] is False and metrics["report"]["unlabelled_windows"] > 0
    assert metrics["source_only_balanced_accuracy"] is None
    assert [row["label"] for row in metrics["report"]["recordings"]] == ["unknown"] * 3
    # the saved model says the same of each recording
    status, predicted, stderr = run(
        ["predict", "--model", out, "--data", target, "--per-recording"]
    )
    assert status == 0, stderr
    assert predicted == stdout

    status, _, stderr = run(["evaluate", "--model", out, "--data", target])
    assert status == 2 and len(stderr.strip().splitlines()) == 1
    assert "machine.h5: " in stderr and "nothing to score" in stderr
    assert "predict --per-recording" in stderr
    status, _, stderr = run(["train", "--data", target, "--out", tmp_path / "t", *QUICK[:6]])
    assert status == 2 and "machine.h5: holds unlabelled samples ('unknown')" in stderr
    status, _, stderr = run(
        [*argv, "--out", tmp_path / "f", *QUICK, "--method", "finetune", "--target-labels", 1]
    )
    assert status == 2 and "method 'finetune' learns from labelled target windows" in stderr
