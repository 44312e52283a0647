"""Scoring a trained model on a labelled dataset file: `evaluate`, what ``diagnosis evaluate``
runs (the model loaded, its windows of the file, their probabilities, the report of
`diagnosis.metrics.dataset_report`; `diagnosis.reports.format_report` prints it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .checkpoint import load_checkpoint
from .data import read_metadata
from .estimators import Classifier
from .fitting import Log, log_to_stderr
from .groups import GroupTable, recording_groups
from .metadata import built_on
from .metrics import DEFAULT_BANDS, dataset_report


def evaluate(
    model: Classifier | str | Path,
    data: str | Path,
    *,
    bands: int = DEFAULT_BANDS,
    groups: GroupTable | None = None,
    batch_size: int = 256,
    device: str | torch.device = "cpu",
    log: Log = log_to_stderr,
) -> dict:
    """Score a trained model on a labelled dataset file: what ``diagnosis evaluate`` runs.

    Parameters
    ----------
    model
        A trained classifier (`diagnosis.checkpoint.load_checkpoint`), or its run directory
        or model file.
    data
        A dataset file (docs/schema.md), read as the model reads files: its channels, window,
        hop, sampling rate and input representation.
    bands
        Equal-width bands per condition (speed, load, SNR) in ``by_condition``.
    groups
        A table of the file's recordings (`diagnosis.groups.read_groups`): the report then
        has ``by_group``; None: ``by_group`` is null.
    batch_size
        Windows per forward pass of a neural model.
    device
        Where a neural model runs (``"cpu"``, ``"cuda"``).
    log
        Where the warning goes that names the samples kept out of the scores.

    Returns
    -------
    dict
        The report, classes matched by name (module docstring): ``balanced_accuracy``,
        ``false_alarm_rate``, ``accuracy``, ``macro_f1``, ``per_class``, ``confusion``,
        ``by_condition``, ``by_group``, and ``recordings`` (the same scores of one decision
        per recording, the mean probability of its windows); `format_report` prints it.
        Where the model was made from samples of `data` (`Classifier.made_from`: those a
        healthy-baseline training file was built on, `datagen.baseline`, or the envelope's
        background), those are not scored, and ``excluded`` lists them (``samples``,
        ``windows``, ``reason``).

    Raises
    ------
    ValueError
        (`datagen.io.DatasetError`, `diagnosis.checkpoint.CheckpointError`; FileNotFoundError
        for a missing run) naming the file: not a dataset or a checkpoint, or an input the
        file cannot provide (a channel, ``rpm`` for the order input, enough points).
    """
    target_groups = None if groups is None else recording_groups(groups, data)
    trained = model if isinstance(model, Classifier) else load_checkpoint(model)
    used = built_on(trained.made_from, data)
    scored = None
    if used.size:
        scored = np.setdiff1d(np.arange(read_metadata(data).shape[0]), used)
        if not scored.size:
            raise ValueError(
                f"{data}: every sample is a healthy segment the model was made from: none is "
                "left to score"
            )
        excluded = {
            "samples": used.tolist(),
            "windows": len(trained.dataset(data, samples=used)),
            "reason": "healthy segments the model was made from",
        }
        log(
            f"warning: {data}: samples {', '.join(map(str, used))} ({excluded['windows']} "
            f"windows) are the {excluded['reason']}: not scored"
        )
    dataset = trained.dataset(data, samples=scored)
    proba = trained.predict_proba(dataset, batch_size=batch_size, device=device)
    report = dataset_report(dataset, proba, trained.label_names, bands, target_groups)
    if used.size:
        report["excluded"] = excluded
    return report
