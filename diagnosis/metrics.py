"""Scores of a model's predictions on a dataset file's windows: functions of arrays.

`classification_report` scores predictions (the class probabilities of a model's
`predict_proba`, `diagnosis.estimators`) against the file's labels, matching classes by name:
the model's classes and the file's may differ in order and in membership. Its counts and
ratios are scikit-learn's (`confusion_matrix`, `precision_recall_fscore_support`,
`recall_score`, with ``labels=``). The report (`diagnosis evaluate --report`):

- ``balanced_accuracy``: mean recall over the classes present in the data (support > 0),
  scikit-learn's `balanced_accuracy_score`: each class counts alike however few its windows;
- ``false_alarm_rate``: share of the true ``healthy`` windows predicted as any other class,
  1 - the healthy recall (null when the data has no healthy window);
- ``accuracy``: share of windows whose predicted class name is the true one;
- ``macro_f1``: mean F1 over the classes present in the data;
- ``labels``: the model's class names, then the file's classes the model lacks;
- ``confusion``: counts [true][predicted] over ``labels``;
- ``per_class``: name -> precision, recall, F1, support (true windows), predicted (windows
  predicted as it), ``absent`` (support 0: recall and a missing precision are null, the class
  is listed, not dropped) and ``in_model``. A class the model predicts but the data lacks is
  an error for the true class of each such window;
- ``by_condition``: accuracy per band of the speed (``rpm``), load (``load_n``) and SNR
  (``snr_db``) conditions the file has: `bands` equal-width bands between the smallest and
  largest finite value, and a band with null bounds for the windows whose value is NaN;
- ``by_group``: null, or with a group table (`diagnosis.groups`, ``--groups``) group name ->
  ``recordings`` (ids), ``windows``, ``accuracy``, ``balanced_accuracy`` and ``recall``
  (class -> recall, the classes present in the group) of the windows of its recordings.

`dataset_report` (what `diagnosis.evaluation.evaluate` and `diagnosis.transfer` return) adds
``recordings``: one decision per recording, the class of the highest mean probability over its
windows (`recording_decisions`), scored as above (``balanced_accuracy`` to ``per_class``,
counted in recordings), with ``identified_by`` (``recording``, the condition of imported files,
or ``sample`` where the file has none: each sample is then a recording), ``count`` (decisions),
``windows`` (``min``, ``max`` windows per decision) and ``split_by_label`` (the ids of
recordings whose windows carry several labels, a hand-made file: each label's windows are then
decided apart, and the summary warns). The mean needs one window, which every sample has: a
window longer than the signals is refused when the windows are cut (`WindowDataset`).

Its classes are called by a decision (`NETWORK_DECISION`: the highest probability, per window
and of the mean per recording; `diagnosis.decisions.LineDecision`: the network's call where the
envelope's lines support it): an object with ``name``, ``windows(proba, model_labels)`` -> [M]
class indices and ``recordings(decisions, model_labels)`` -> [R] (`RecordingDecisions`).

Windows labelled `datagen.faults.UNKNOWN` (an unlabelled recording) have nothing to be scored
against: `dataset_report` refuses them (`unlabelled_windows` counts them), and
`diagnosis.reports.verdict_report` gives their per-recording verdicts instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.metrics import confusion_matrix, precision_recall_fscore_support, recall_score

from datagen.faults import HEALTHY, UNKNOWN, canonical_label

from .data import WindowDataset, condition_groups
from .groups import RECORDING_CONDITION, check_finite_ids, plain_id

REPORT_CONDITIONS = ("rpm", "load_n", "snr_db")
"""Conditions of `by_condition`: speed, load and SNR."""
DEFAULT_BANDS = 3
SAMPLE = "sample"
"""`RecordingDecisions.key` of a file without the condition ``recording``: each sample is one."""


def _ratio(numerator: float, denominator: float) -> float | None:
    return float(numerator / denominator) if denominator else None


def _by_condition(correct: np.ndarray, conditions: dict, units: dict, bands: int) -> dict:
    report = {}
    for name in REPORT_CONDITIONS:
        if name not in conditions:
            continue
        values = np.asarray(conditions[name], dtype=np.float64)
        finite = np.isfinite(values)
        rows = []
        if finite.any():
            low, high = values[finite].min(), values[finite].max()
            group = np.zeros(values.size, dtype=np.int64)
            if high > low:
                edges = np.linspace(low, high, bands + 1)
                group[finite] = condition_groups(values[finite], edges)
            else:  # one value: one band
                edges = np.array([low, high])
            for band in range(edges.size - 1):
                inside = finite & (group == band)
                rows.append(
                    {
                        "low": float(edges[band]),
                        "high": float(edges[band + 1]),
                        "windows": int(inside.sum()),
                        "accuracy": _ratio(correct[inside].sum(), inside.sum()),
                    }
                )
        if not finite.all():
            rows.append(
                {
                    "low": None,
                    "high": None,
                    "windows": int((~finite).sum()),
                    "accuracy": _ratio(correct[~finite].sum(), (~finite).sum()),
                }
            )
        report[name] = {"units": units.get(name, ""), "bands": rows}
    return report


def _null(value: float) -> float | None:
    return None if np.isnan(value) else float(value)


def _balanced_accuracy(true: np.ndarray, predicted: np.ndarray) -> float | None:
    """Mean recall over the classes of `true`, None without windows: the number of
    scikit-learn's `balanced_accuracy_score`, computed as the macro recall over those labels
    because that function takes no ``labels=`` and warns whenever a window is predicted as
    a class the data lacks (a transfer's source classes the target has not, say)."""
    if true.size == 0:
        return None
    return float(recall_score(true, predicted, labels=np.unique(true), average="macro"))


def _by_group(
    true: np.ndarray, predicted: np.ndarray, labels: list[str], recordings, groups: dict
) -> dict:
    report = {}
    for name, members in groups.items():
        inside = np.isin(recordings, members)
        group_true, group_predicted = true[inside], predicted[inside]
        present = np.unique(group_true)
        recall = (
            recall_score(group_true, group_predicted, labels=present, average=None)
            if present.size
            else []
        )
        report[name] = {
            "recordings": list(members),
            "windows": int(inside.sum()),
            "accuracy": _ratio((group_true == group_predicted).sum(), inside.sum()),
            "balanced_accuracy": _balanced_accuracy(group_true, group_predicted),
            "recall": {labels[k]: float(r) for k, r in zip(present, recall, strict=True)},
        }
    return report


def classification_report(
    true: np.ndarray,
    data_labels: Sequence[str],
    predicted: np.ndarray,
    model_labels: Sequence[str],
    conditions: dict[str, np.ndarray] | None = None,
    condition_units: dict[str, str] | None = None,
    bands: int = DEFAULT_BANDS,
    groups: dict[str, Sequence] | None = None,
) -> dict:
    """Score predictions, matching classes by name (module docstring for the keys).

    true: [M] indices into `data_labels` (the file's class names); predicted: [M] indices into
    `model_labels` (the model's); conditions: name -> [M] values per window (e.g.
    `WindowDataset.conditions`), units in `condition_units`; bands: number of equal-width
    bands per condition; groups: group name -> recording ids (`diagnosis.groups.
    recording_groups`), the windows' recordings being ``conditions["recording"]``.
    JSON-serializable (undefined ratios are None)."""
    conditions = conditions or {}
    if bands < 1:
        raise ValueError(f"bands must be >= 1, got {bands}")
    if groups is not None and RECORDING_CONDITION not in conditions:
        raise ValueError(f"groups need the windows' condition {RECORDING_CONDITION!r}")
    labels, true_index, predicted_index = _matched(true, data_labels, predicted, model_labels)
    correct = true_index == predicted_index
    return {
        **_scores(labels, true_index, predicted_index, labels[: len(model_labels)]),
        "by_condition": _by_condition(correct, conditions, condition_units or {}, bands),
        "by_group": None
        if groups is None
        else _by_group(
            true_index, predicted_index, labels, conditions[RECORDING_CONDITION], groups
        ),
    }


def _matched(
    true, data_labels, predicted, model_labels
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(the report's labels: the model's, then the file's it lacks; `true` and `predicted` as
    indices into them). One vocabulary with the importer: 'Outer' or 'IR' is the class outer or
    inner."""
    data_labels, model_labels = (
        [canonical_label(name) for name in names] for names in (data_labels, model_labels)
    )
    labels = model_labels + [name for name in data_labels if name not in model_labels]
    true_index = np.array([labels.index(name) for name in data_labels])[np.asarray(true)]
    predicted_index = np.asarray(predicted, dtype=np.int64)  # model labels lead `labels`
    return labels, true_index, predicted_index


def _scores(
    labels: list[str], true_index: np.ndarray, predicted_index: np.ndarray, model_labels
) -> dict:
    """The report's keys ``balanced_accuracy`` to ``per_class`` (module docstring)."""
    indices = np.arange(len(labels))
    confusion = confusion_matrix(true_index, predicted_index, labels=indices)
    precision, recall, f1, support = precision_recall_fscore_support(
        true_index, predicted_index, labels=indices, zero_division=np.nan
    )
    per_class = {
        name: {
            "precision": _null(precision[k]),
            "recall": _null(recall[k]),
            "f1": _null(f1[k]),
            "support": int(support[k]),
            "predicted": int(confusion[:, k].sum()),
            "absent": bool(support[k] == 0),
            "in_model": name in model_labels,
        }
        for k, name in enumerate(labels)
    }
    healthy = labels.index(HEALTHY) if HEALTHY in labels else None
    alarms = 0 if healthy is None else support[healthy] - confusion[healthy, healthy]
    return {
        "balanced_accuracy": _balanced_accuracy(true_index, predicted_index),
        "false_alarm_rate": None if healthy is None else _ratio(alarms, support[healthy]),
        "accuracy": float(np.mean(true_index == predicted_index)),
        "macro_f1": float(np.mean(f1[support > 0])),
        "labels": labels,
        "confusion": confusion.tolist(),
        "per_class": per_class,
    }


@dataclass(frozen=True)
class RecordingDecisions:
    """The windows of a `WindowDataset` aggregated per recording (`recording_decisions`)."""

    key: str
    """RECORDING_CONDITION, or SAMPLE for a file without it (each sample is a recording)."""
    ids: np.ndarray
    """[R] float64: the recording id (or sample index) of each decision."""
    labels: np.ndarray
    """[R] int64: its label, an index into the dataset's ``label_names``."""
    windows: np.ndarray
    """[R] int64: the number of its windows."""
    proba: np.ndarray
    """[R, K]: the mean of its windows' class probabilities."""
    split: list[int | float]
    """The ids of recordings whose windows carry several labels, one decision per label."""
    members: np.ndarray
    """[M] int64: the decision each window of the dataset belongs to (an index into `ids`)."""


def recording_decisions(dataset: WindowDataset, proba: np.ndarray) -> RecordingDecisions:
    """The mean class probabilities `proba` [M, K] of `dataset`'s windows per recording (the
    condition ``recording``, else per sample) and label, in order of id then label. Raises
    ValueError naming the file for a non-finite recording id."""
    if RECORDING_CONDITION in dataset.conditions:
        key, ids = RECORDING_CONDITION, dataset.conditions[RECORDING_CONDITION]
        check_finite_ids(dataset.path, ids, dataset.samples)
    else:
        key, ids = SAMPLE, dataset.samples.astype(np.float64)
    units, inverse = np.unique(np.column_stack([ids, dataset.labels]), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)  # numpy 2.0.0 returns it as a column
    windows = np.bincount(inverse, minlength=len(units))
    sums = np.zeros((len(units), proba.shape[1]))
    np.add.at(sums, inverse, proba)
    recordings, labels_each = np.unique(units[:, 0], return_counts=True)
    return RecordingDecisions(
        key=key,
        ids=units[:, 0],
        labels=units[:, 1].astype(np.int64),
        windows=windows,
        proba=sums / windows[:, None],
        split=[plain_id(value) for value in recordings[labels_each > 1]],
        members=inverse.astype(np.int64),
    )


class NetworkDecision:
    """The network's decision: the class of the highest probability per window, of the
    highest mean probability per recording (ties: the model's first class)."""

    name = "network"

    def windows(self, proba: np.ndarray, model_labels: Sequence[str]) -> np.ndarray:
        return proba.argmax(axis=1)

    def recordings(self, decisions: RecordingDecisions, model_labels: Sequence[str]) -> np.ndarray:
        return decisions.proba.argmax(axis=1)


NETWORK_DECISION = NetworkDecision()
"""The default decision of every report."""


def _recording_report(
    dataset: WindowDataset, proba: np.ndarray, model_labels: Sequence[str], decision
) -> dict:
    decisions = recording_decisions(dataset, proba)
    matched = _matched(
        decisions.labels,
        dataset.label_names,
        decision.recordings(decisions, model_labels),
        model_labels,
    )
    return {
        **_scores(*matched, matched[0][: len(model_labels)]),
        "identified_by": decisions.key,
        "count": int(decisions.ids.size),
        "windows": {"min": int(decisions.windows.min()), "max": int(decisions.windows.max())},
        "split_by_label": decisions.split,
    }


def unlabelled_windows(dataset: WindowDataset) -> int:
    """How many of `dataset`'s windows are labelled `UNKNOWN` (of an unlabelled recording)."""
    if UNKNOWN not in dataset.label_names:
        return 0
    return int(np.count_nonzero(dataset.labels == dataset.label_names.index(UNKNOWN)))


def dataset_report(
    dataset: WindowDataset,
    proba: np.ndarray,
    model_labels: Sequence[str],
    bands: int,
    groups: dict[str, Sequence] | None = None,
    decision=NETWORK_DECISION,
) -> dict:
    """`classification_report` of the probabilities `proba` [M, K] of `dataset`'s windows
    (groups: group name -> recording ids, `diagnosis.groups.recording_groups` of its file),
    with ``recordings``: the decisions per recording scored (module docstring); the classes
    called by `decision` (module docstring). Raises ValueError naming the file where a window
    is unlabelled: nothing to score it against."""
    unlabelled = unlabelled_windows(dataset)
    if unlabelled:
        raise ValueError(
            f"{dataset.path}: {unlabelled} of {len(dataset)} windows are unlabelled "
            f"({UNKNOWN!r}): there is nothing to score them against; `diagnosis predict "
            "--per-recording` gives the verdict and probabilities of each recording"
        )
    report = classification_report(
        dataset.labels,
        dataset.label_names,
        decision.windows(proba, model_labels),
        model_labels,
        dataset.conditions,
        dataset.condition_units,
        bands,
        groups,
    )
    return {**report, "recordings": _recording_report(dataset, proba, model_labels, decision)}
