"""Self-training checked by physics (`diagnosis transfer --method selftrain`).

The source-only model, its batch-norm statistics first adapted to the target (AdaBN,
`diagnosis.adaptation.adapt_batch_norm`), labels the unlabelled target windows; a window keeps
its pseudo-label only where the squared envelope spectrum agrees (`physics_pseudo_labels`): a
fault class only where its family's line statistic passes the envelope method's threshold
(`diagnosis.envelope`, a stated false-alarm probability), healthy only where no family's does.
The model is then fine-tuned on the kept windows next to source windows (`diagnosis.finetune.
finetune_network`: class-balanced batches, batch norm at the adapted statistics), as with
labelled target windows, so the checks, not the network's confidence, decide what the target
teaches. Transductive, like the other unsupervised methods: the windows pseudo-labelled are the
windows scored; their labels are never read.

The pseudo-labelling with a physical consistency check follows the self-training of
unsupervised domain adaptation (Zou, Yu, Kumar & Wang, "Unsupervised Domain Adaptation for
Semantic Segmentation via Class-Balanced Self-Training", ECCV 2018: class-balanced
pseudo-labels), with the envelope analysis of Randall & Antoni (MSSP 25, 2011) as the check.
"""

from __future__ import annotations

import numpy as np
from torch.utils.data import ConcatDataset

from datagen.baseline import HEALTHY

from .data import WindowDataset
from .decisions import line_support
from .envelope import FAMILIES, aligned_envelope
from .finetune import Relabelled


def line_evidence(
    target_set: WindowDataset, rpm: float, false_alarm: float, log
) -> tuple[np.ndarray, dict]:
    """(present [M, len(FAMILIES)]: whether each family's lines pass the analytic threshold of
    the envelope method in each window of `target_set`, the envelope model's threshold record).
    The envelope method reads the same windows (samples, window, hop, rate, channels) raw."""
    model, raw = aligned_envelope(target_set, rpm, false_alarm)
    model.log = log
    thresholds = np.array([model.model[family] for family in FAMILIES])
    return model.statistics(raw) > thresholds, {
        "false_alarm": false_alarm,
        "thresholds": dict(model.model),
    }


def physics_pseudo_labels(
    predicted: np.ndarray, present: np.ndarray, model_labels: list[str]
) -> np.ndarray:
    """The windows whose predicted class (indices into `model_labels`, [M]) the line evidence
    `present` [M, len(FAMILIES)] supports: healthy with no family present, a fault family with
    its own present (other families may be present too: a compound or a line shared by
    chance), as `diagnosis.decisions.line_support` says. A class that is neither healthy nor
    a family (a compound among them) is never kept. Returns positions."""
    single = np.array([name == HEALTHY or name in FAMILIES for name in model_labels])
    supported = line_support(present, model_labels)[np.arange(predicted.size), predicted]
    return np.flatnonzero(single[predicted] & supported)


def pseudo_labelled(target_set: WindowDataset, positions: np.ndarray, labels: np.ndarray):
    """The kept windows with their pseudo-labels (model class indices), for `finetune_network`."""
    return ConcatDataset([Relabelled(target_set, positions, labels)])
