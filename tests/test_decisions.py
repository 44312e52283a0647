"""diagnosis.decisions: the ``lines`` decision (the network's call where the envelope's lines
support it, else its second choice, else healthy) on hand-made probabilities and line
evidence, per window and per recording; and `diagnosis transfer --decision lines` end to end on
a target whose impulses were shuffled in time, so that the network still calls the faults and
the squared envelope spectrum shows no line."""

import json

import numpy as np
import pytest
import torch

from datagen.io import read_dataset
from diagnosis.data import WindowDataset
from diagnosis.decisions import (
    RECORDING_SUPPORT,
    LineDecision,
    line_support,
    lines_decision,
)
from diagnosis.metrics import RecordingDecisions
from diagnosis.selftrain import line_evidence
from diagnosis.transfer import TransferConfig

from .conftest import CLASSES
from .test_diagnosis_cli import run
from .test_training import quiet
from .test_transfer import write_like

LABELS = ["healthy", "inner", "outer", "ball", "compound", "cage"]
"""A model's classes: healthy, the three families, a compound (ball + outer) and a class of no
defect kind."""
NONE = [False, False, False]
INNER, OUTER, BALL = ([k == j for j in range(3)] for k in range(3))  # FAMILIES order


def proba(*ranked):
    """A probability row ranking the classes named in `ranked` first, second, ...: 0.5, 0.3, ...
    the rest sharing what is left."""
    row = np.full(len(LABELS), 0.0)
    for value, name in zip((0.5, 0.3, 0.1), ranked, strict=False):
        row[LABELS.index(name)] = value
    rest = [k for k, name in enumerate(LABELS) if name not in ranked]
    row[rest] = (1 - row.sum()) / len(rest)
    return row


CASES = [
    # (ranking, lines present, the lines decision)
    (("inner", "outer"), INNER, "inner"),  # the top class supported: kept
    (("inner", "outer"), [True, True, False], "inner"),  # its lines, another family's too
    (("inner", "outer"), OUTER, "outer"),  # unsupported, the second supported: the second
    (("inner", "healthy"), NONE, "healthy"),  # unsupported, the second healthy: healthy
    (("inner", "healthy"), OUTER, "healthy"),  # healthy needs no lines, whatever is present
    (("inner", "outer"), NONE, "healthy"),  # neither supported: healthy
    (("inner", "outer"), BALL, "healthy"),  # neither's lines, a third family's: healthy
    (("healthy", "inner"), INNER, "healthy"),  # healthy top stays healthy, lines or not
    (("healthy", "outer"), NONE, "healthy"),
    (("compound", "inner"), OUTER, "compound"),  # a compound: one of its kinds' lines
    (("compound", "inner"), BALL, "compound"),
    (("compound", "inner"), INNER, "inner"),  # none of its kinds': the second
    (("cage", "ball"), BALL, "ball"),  # a class of no defect kind is never supported
    (("cage", "ball"), NONE, "healthy"),
]


@pytest.mark.parametrize(("ranked", "present", "called"), CASES)
def test_the_lines_decision_of_one_window(ranked, present, called):
    decided = lines_decision(proba(*ranked)[None], np.array([present]), LABELS)
    assert LABELS[int(decided[0])] == called


def test_the_rule_decides_each_row_of_an_array_alone():
    rows = np.array([proba(*ranked) for ranked, _, _ in CASES])
    present = np.array([present for _, present, _ in CASES])
    decided = lines_decision(rows, present, LABELS)
    assert [LABELS[k] for k in decided] == [called for _, _, called in CASES]


def test_tied_probabilities_rank_as_argmax_does():
    tied = np.array([[0.0, 0.4, 0.4, 0.2, 0.0, 0.0]])  # inner and outer tied: inner first
    assert lines_decision(tied, np.array([INNER]), LABELS).tolist() == [1]
    assert lines_decision(tied, np.array([OUTER]), LABELS).tolist() == [2]  # the second


def test_line_support_is_what_selftrain_keeps():
    support = line_support(np.array([NONE, INNER, [False, True, True]]), LABELS)
    assert support.tolist() == [
        [True, False, False, False, False, False],
        [False, True, False, False, False, False],
        [False, False, True, True, True, False],
    ]


def test_a_model_without_a_healthy_class_keeps_its_top_call_where_nothing_is_supported():
    labels = ["inner", "outer"]  # a source matched to a rig without healthy recordings
    rows = np.array([[0.6, 0.4]] * 3)
    present = np.array([INNER, OUTER, NONE])
    assert lines_decision(rows, present, labels).tolist() == [0, 1, 0]
    with pytest.raises(ValueError, match="unknown decision 'vote'; allowed: network, lines"):
        TransferConfig(decision="vote")


def test_a_recording_has_a_familys_lines_where_more_than_half_its_windows_do():
    """Three recordings whose windows all rank inner first, outer second: the first with inner
    lines in 3 of 4 windows (called inner), the second in 2 of 4 (exactly half: not present;
    the second choice's lines in 3 of 4: outer), the third in 1 of 2 and nothing else
    (healthy)."""
    assert RECORDING_SUPPORT == 0.5
    members = np.array([0, 0, 0, 0, 1, 1, 1, 1, 2, 2])
    both = [True, True, False]  # inner and outer
    present = np.array([INNER, INNER, INNER, NONE, INNER, both, OUTER, OUTER, both, NONE])
    row = proba("inner", "outer")
    decisions = RecordingDecisions(
        key="recording",
        ids=np.array([1.0, 2.0, 3.0]),
        labels=np.array([1, 1, 1]),
        windows=np.array([4, 4, 2]),
        proba=np.tile(row, (3, 1)),
        split=[],
        members=members,
    )
    decision = LineDecision(present)
    assert decision.recording_present(decisions).tolist() == [
        [True, False, False],
        [False, True, False],
        [False, False, False],
    ]
    assert [LABELS[k] for k in decision.recordings(decisions, LABELS)] == [
        "inner",
        "outer",
        "healthy",
    ]
    # per window: inner where its lines are, else outer where those are, else healthy
    windows = decision.windows(np.tile(row, (10, 1)), LABELS)
    called = ["inner"] * 3 + ["healthy"] + ["inner"] * 2 + ["outer"] * 2 + ["inner", "healthy"]
    assert [LABELS[k] for k in windows] == called


# ---- end to end ------------------------------------------------------------------------------

BLOCK = 100
"""Points per block of the shuffled target: a fault impulse's ringing kept, their spacing (the
period the envelope's lines come from) lost."""
QUICK = ["--window", 3600, "--epochs", 20, "--batch-size", 16, "--threads", 1, "--members", 1]
"""Whole 0.3 s samples (6-9 revolutions, lines the envelope resolves), trained until the
source is learnt (validation accuracy 1.0 at seed 0)."""


@pytest.fixture(scope="module")
def shuffled_target(train_file, tmp_path_factory):
    """The source's records cut into BLOCK-point blocks put in a seeded random order."""
    data = read_dataset(train_file)
    signals = data.signals.copy()
    blocks = signals.shape[-1] // BLOCK
    rng = np.random.default_rng(0)
    for i in range(signals.shape[0]):
        order = rng.permutation(blocks)
        cut = signals[i, :, : blocks * BLOCK].reshape(signals.shape[1], blocks, BLOCK)
        signals[i, :, : blocks * BLOCK] = cut[:, order].reshape(signals.shape[1], -1)
    path = tmp_path_factory.mktemp("decisions") / "shuffled.h5"
    return write_like(path, data, np.arange(len(data.labels)), signals=signals)


def faulty_calls(report: dict) -> int:
    """Windows (or recordings) of a faulty class called faulty (any fault)."""
    confusion = np.array(report["confusion"])
    healthy = report["labels"].index("healthy")
    faulty = [k for k in range(len(report["labels"])) if k != healthy]
    return int(confusion[np.ix_(faulty, faulty)].sum())


@pytest.mark.slow
@pytest.mark.usefixtures("one_torch_thread")
def test_the_lines_decision_calls_healthy_where_the_lines_are_absent(
    train_file, shuffled_target, tmp_path
):
    argv = ["transfer", "--source", train_file, "--target", shuffled_target, "--method", "none"]
    argv += ["--model", "wdcnn", *QUICK]
    outs = {name: tmp_path / name for name in ("network", "lines")}
    for name, out in outs.items():  # the network's: the option not given
        option = [] if name == "network" else ["--decision", name]
        status, _, stderr = run([*argv, "--out", out, *option])
        assert status == 0, stderr
    assert "decision lines: balanced accuracy" in stderr
    network, lines = (json.loads((out / "metrics.json").read_text()) for out in outs.values())

    # the default is today's run: no decision record, no second report
    assert TransferConfig.decision == "network"
    assert set(network) == set(lines) - {"decision", "network_report"}
    assert network["report"] == lines["network_report"]  # the same model, the network's call
    assert "decision" not in torch.load(outs["network"] / "model.pt")["transfer"]
    record = {"rule": "lines", "evidence_false_alarm": 0.01, "recording_support": 0.5}
    assert {key: lines["decision"][key] for key in record} == record
    assert set(lines["decision"]["thresholds"]) == {"inner", "outer", "ball"}
    assert torch.load(outs["lines"] / "model.pt")["transfer"]["decision"] == lines["decision"]

    # the network still calls the shuffled faults (measured: 58 of 59 faulty windows) ...
    faulty = sum(np.array(network["report"]["confusion"])[1:].sum(axis=1))
    assert faulty_calls(network["report"]) >= 0.8 * faulty
    # ... where the envelope sees no line (measured: 2 of the 58 windows keep a fault call)
    assert faulty_calls(lines["report"]) <= 0.2 * faulty_calls(network["report"])
    assert (
        np.array(lines["report"]["confusion"])[0, 0]
        == lines["report"]["per_class"]["healthy"]["support"]
    )  # healthy windows stay healthy
    assert lines["report"]["balanced_accuracy"] < network["report"]["balanced_accuracy"] - 0.3
    recordings = lines["report"]["recordings"]
    assert faulty_calls(recordings) < faulty_calls(network["report"]["recordings"])

    # predict --decision lines of the saved model: a fault only where its lines are present,
    # and the transfer's confusion (the same windows, the same speed)
    csv = tmp_path / "predicted.csv"
    predict = ["predict", "--model", outs["lines"], "--data", shuffled_target]
    status, _, stderr = run([*predict, "--decision", "lines", "--out", csv])
    assert status == 0, stderr
    rows = np.genfromtxt(csv, delimiter=",", names=True, dtype=None, encoding="utf-8")
    dataset = WindowDataset(shuffled_target, window=3600)
    present, _ = line_evidence(dataset, None, 0.01, quiet)
    families = ["inner", "outer", "ball"]
    for row, lines_present in zip(rows, present, strict=True):
        if row["predicted"] != "healthy":
            assert lines_present[families.index(row["predicted"])], row
    confusion = np.zeros((len(CLASSES), len(CLASSES)), dtype=int)
    for row in rows:
        confusion[CLASSES.index(row["label"]), CLASSES.index(row["predicted"])] += 1
    assert confusion.tolist() == lines["report"]["confusion"]
