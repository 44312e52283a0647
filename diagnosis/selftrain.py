"""Self-training checked by physics (`diagnosis transfer --method selftrain`).

The source-only model, its batch-norm statistics first adapted to the target (AdaBN,
`diagnosis.adaptation.adapt_batch_norm`), labels the unlabelled target windows; a window keeps
its pseudo-label only where the squared envelope spectrum agrees (`physics_pseudo_labels`): a
fault class only where `diagnosis envelope` calls its family in the window's sample (1 s, the
rig's comb cleared, a stated false-alarm probability: `line_evidence`), healthy only where it
calls no family.
The model is then fine-tuned on the kept windows next to source windows (`diagnosis.finetune.
finetune_networks`: class-balanced batches, batch norm at the adapted statistics), as with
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

from datagen.faults import HEALTHY

from .data import WindowDataset
from .decisions import line_support
from .envelope import CLASSES, FAMILIES, WINDOW_SECONDS, envelope_model
from .finetune import Relabelled


def line_evidence(
    target_set: WindowDataset, rpm: float | None, false_alarm: float, log
) -> tuple[np.ndarray, dict]:
    """(present [M, len(FAMILIES)]: the fault family `diagnosis envelope` calls in the sample
    of each window of `target_set` (one-hot; none where it calls healthy), the envelope model's
    record). The envelope reads each sample whole, up to WINDOW_SECONDS, at the file's own
    rate and the model's channels, with its defaults: analytic thresholds at `false_alarm`,
    the rig's own comb cleared (read from these samples, no label); `rpm`: the reference
    speed its revolutions are counted at (None: the median stated one). A window of a sample
    longer than two envelope windows takes every family called in any of them. Longer than
    the network's window: on 1 s the envelope finds what 10 revolutions miss (docs/experiments.md,
    V23)."""
    meta = target_set.metadata
    window = min(int(meta.shape[2]), round(WINDOW_SECONDS * meta.fs))
    samples = np.unique(target_set.samples)
    model = envelope_model(
        target_set.path,
        window=window,
        rpm=rpm,
        channels=target_set.channels,
        false_alarm=false_alarm,
        meta=meta,
    )
    model.log = log
    whole = model.dataset(target_set.path, samples=samples, meta=meta)
    heights = model.channel_heights(whole)  # once: the clearing and the call read the same
    model = model.without_rig_lines(whole, heights)
    called = model.decide(model.statistics_of(heights))
    by_sample = np.zeros((samples.size, len(FAMILIES)), dtype=bool)
    for sample, decision in zip(whole.samples, called, strict=True):
        if CLASSES[decision] in FAMILIES:
            by_sample[np.searchsorted(samples, sample), FAMILIES.index(CLASSES[decision])] = True
    present = by_sample[np.searchsorted(samples, target_set.samples)]
    return present, {
        "false_alarm": false_alarm,
        "thresholds": dict(model.model),
        "window": window,
        "rig_lines": model.config["rig_lines"],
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
    """The kept windows with their pseudo-labels (model class indices), for `finetune_networks`."""
    return ConcatDataset([Relabelled(target_set, positions, labels)])
