"""A report (`diagnosis.metrics`) as text, as rows of predictions, as a JSON file.

`format_report` is what ``diagnosis evaluate`` and ``diagnosis transfer`` print;
`prediction_rows` and `recording_rows` the table of ``diagnosis predict`` (per window, per
recording), `verdict_report` the same per recording as the report of unlabelled windows
(`window_report`: what ``diagnosis transfer`` and ``diagnosis envelope`` report);
`write_json` writes any report or metrics file; `share_text` is a share as the text and figures
show it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from datagen.faults import HEALTHY
from datagen.io import atomic_output

from .data import WindowDataset
from .groups import RECORDING_CONDITION, UNGROUPED, plain_id
from .metrics import (
    NETWORK_DECISION,
    RecordingDecisions,
    dataset_report,
    recording_decisions,
    unlabelled_windows,
)


def write_json(path: str | Path, content) -> None:
    """`content` as indented JSON text, written atomically."""
    with atomic_output(path) as temporary:
        temporary.write_text(json.dumps(content, indent=2) + "\n")


def share_text(value: float | None, digits: int = 3) -> str:
    """A share of a report as text, `digits` decimals; "-" where it is undefined (None)."""
    return "-" if value is None else f"{value:.{digits}f}"


def _recalls(recall: dict[str, float]) -> str:
    return ", ".join(f"{name} {value:.3f}" for name, value in recall.items())


def _summary_lines(report: dict, unit: str = "windows") -> list[str]:
    """Balanced accuracy, per-class recall and the healthy false alarms, then accuracy: the
    figures that a rare healthy class cannot hide come first (unit: what the counts count)."""
    present = {
        name: entry["recall"] for name, entry in report["per_class"].items() if not entry["absent"]
    }
    lines = [
        f"balanced accuracy {share_text(report['balanced_accuracy'], 4)} (mean recall over the "
        f"{len(present)} classes present)",
        f"recall: {_recalls(present)}",
    ]
    if report["false_alarm_rate"] is None:
        lines.append(f"{HEALTHY} false alarms: - (no {HEALTHY} {unit})")
    else:
        k = report["labels"].index(HEALTHY)
        row = report["confusion"][k]
        lines.append(
            f"{HEALTHY} false alarms {report['false_alarm_rate']:.4f} ({sum(row) - row[k]} of "
            f"{sum(row)} {HEALTHY} {unit} predicted faulty)"
        )
    lines.append(f"accuracy {report['accuracy']:.4f}, macro-F1 {report['macro_f1']:.4f}")
    return lines


def _group_lines(by_group: dict) -> list[str]:
    width = max(len(name) for name in by_group) + 2
    lines = ["", f"{'group':<{width}}windows  accuracy  balanced  recall"]
    for name, entry in by_group.items():
        lines.append(
            f"{name:<{width}}{entry['windows']:>7}  {share_text(entry['accuracy']):>8}  "
            f"{share_text(entry['balanced_accuracy']):>8}  {_recalls(entry['recall'])}"
        )
    if UNGROUPED in by_group:
        recordings = ", ".join(f"{value:g}" for value in by_group[UNGROUPED]["recordings"])
        lines.append(f"{UNGROUPED}: the recordings the group table does not name: {recordings}")
    return lines


def _confusion_lines(report: dict, width: int) -> list[str]:
    lines = ["confusion (rows: true, columns: predicted):"]
    lines.append(" " * width + "".join(f"{name[:8]:>9}" for name in report["labels"]))
    for name, row in zip(report["labels"], report["confusion"], strict=True):
        lines.append(f"{name:<{width}}" + "".join(f"{count:>9}" for count in row))
    return lines


def _recording_lines(recordings: dict, width: int) -> list[str]:
    low, high = recordings["windows"]["min"], recordings["windows"]["max"]
    what = "recordings" if recordings["identified_by"] == RECORDING_CONDITION else "samples"
    lines = [
        "",
        f"per recording, the mean probability of its windows ({recordings['count']} {what}, "
        f"{low if low == high else f'{low}-{high}'} windows each):",
        *_summary_lines(recordings, what),
        *_confusion_lines(recordings, width),
    ]
    if recordings["split_by_label"]:
        lines.append(split_warning(recordings["split_by_label"]))
    return lines


def split_warning(split: Sequence) -> str:
    """The warning about recordings with windows of several labels (`RecordingDecisions`)."""
    return (
        f"warning: recording(s) {', '.join(f'{value:g}' for value in split)} hold windows of "
        "several labels: each label's windows are decided apart"
    )


def format_report(report: dict) -> str:
    """The report as text: what ``diagnosis evaluate`` prints.

    Parameters
    ----------
    report : dict
        A report of `evaluate` or `classification_report`.

    Returns
    -------
    str
        Balanced accuracy, per-class recall, healthy false alarms, then accuracy and
        macro-F1; the per-class table, the confusion matrix, accuracy by condition band and
        the groups' figures; then (a report of `evaluate`) the summary and confusion matrix
        per recording, one per line.
    """
    width = max(len(name) for name in report["labels"]) + 2
    lines = [*_summary_lines(report), ""]
    lines.append(f"{'class':<{width}} precision  recall      f1  support")
    for name, entry in report["per_class"].items():
        cells = [
            "     -" if entry[key] is None else f"{entry[key]:6.3f}"
            for key in ("precision", "recall", "f1")
        ]
        note = " (absent)" if entry["absent"] else ""
        note += "" if entry["in_model"] else " (unknown to the model)"
        lines.append(
            f"{name:<{width}}    {cells[0]}  {cells[1]}  {cells[2]}  {entry['support']:>7}{note}"
        )
    lines += ["", *_confusion_lines(report, width)]
    for condition, entry in report["by_condition"].items():
        cells = []
        for band in entry["bands"]:
            where = "n/a" if band["low"] is None else f"{band['low']:.4g}-{band['high']:.4g}"
            accuracy = "-" if band["accuracy"] is None else f"{band['accuracy']:.3f}"
            cells.append(f"{where}: {accuracy} ({band['windows']})")
        lines.append(f"accuracy by {condition} [{entry['units']}]: " + ", ".join(cells))
    if report["by_group"] is not None:
        lines += _group_lines(report["by_group"])
    if "recordings" in report:
        lines += _recording_lines(report["recordings"], width)
    return "\n".join(lines)


def prediction_rows(
    dataset: WindowDataset, proba: np.ndarray, model_labels: Sequence[str], predicted=None
) -> tuple[list[str], list[list]]:
    """(header, rows) of per-window predictions: sample index, window start (points at the
    model's rate), the file's label, the predicted label (`predicted` [M] model class indices,
    None: the highest probability), then one probability per model class (``p_<name>``)."""
    header = ["sample", "start", "label", "predicted", *[f"p_{name}" for name in model_labels]]
    predicted = proba.argmax(axis=1) if predicted is None else predicted
    rows = [
        [
            int(dataset.samples[i]),
            int(dataset.starts[i]),
            dataset.label_names[dataset.labels[i]],
            model_labels[predicted[i]],
            *[float(p) for p in proba[i]],
        ]
        for i in range(len(dataset))
    ]
    return header, rows


def recording_rows(
    decisions: RecordingDecisions,
    data_labels: Sequence[str],
    model_labels: Sequence[str],
    predicted=None,
) -> tuple[list[str], list[list]]:
    """(header, rows) of per-recording predictions (`recording_decisions`): the recording id
    (column ``recording``, or ``sample`` for a file without recordings), its windows, the
    file's label, the predicted label (`predicted` [R] model class indices, None: the highest
    mean probability), then the mean probability of each model class (``p_<name>``)."""
    header = [decisions.key, "windows", "label", "predicted", *[f"p_{n}" for n in model_labels]]
    predicted = decisions.proba.argmax(axis=1) if predicted is None else predicted
    rows = [
        [
            plain_id(decisions.ids[r]),
            int(decisions.windows[r]),
            data_labels[decisions.labels[r]],
            model_labels[predicted[r]],
            *[float(p) for p in decisions.proba[r]],
        ]
        for r in range(decisions.ids.size)
    ]
    return header, rows


def verdict_report(
    dataset: WindowDataset,
    proba: np.ndarray,
    model_labels: Sequence[str],
    decision=NETWORK_DECISION,
) -> dict:
    """The report of windows some of which are unlabelled (`unlabelled_windows`): no score
    can be given, so ``scored`` false, ``unlabelled_windows``, and ``recordings``, the rows
    of `recording_rows` as dicts (id, windows, label, predicted by `decision`,
    ``p_<class>``)."""
    decisions = recording_decisions(dataset, proba)
    header, rows = recording_rows(
        decisions,
        dataset.label_names,
        model_labels,
        decision.recordings(decisions, model_labels),
    )
    return {
        "scored": False,
        "unlabelled_windows": unlabelled_windows(dataset),
        "recordings": [dict(zip(header, row, strict=True)) for row in rows],
    }


def is_scored(report: dict) -> bool:
    """Whether `report` holds scores (`dataset_report`), not verdicts (`verdict_report`)."""
    return report.get("scored", True)


def refuse_unlabelled_groups(path: Path, groups) -> None:
    """ValueError naming the file of unlabelled windows where `groups` (a group table, or
    None) asks for the scores of groups."""
    if groups is not None:
        raise ValueError(
            f"--groups scores groups of recordings, and {path} holds unlabelled recordings: "
            "nothing to score"
        )


def window_report(
    dataset: WindowDataset,
    proba: np.ndarray,
    model_labels: Sequence[str],
    bands: int,
    groups: dict[str, Sequence] | None = None,
    decision=NETWORK_DECISION,
) -> dict:
    """The `dataset_report` of windows that are all labelled, else their `verdict_report`
    (`groups` must then be None, `refuse_unlabelled_groups`); classes called by `decision`
    (`diagnosis.metrics`)."""
    if not unlabelled_windows(dataset):
        return dataset_report(dataset, proba, model_labels, bands, groups, decision)
    refuse_unlabelled_groups(dataset.path, groups)
    return verdict_report(dataset, proba, model_labels, decision)
