"""Decisions the envelope's lines support (``diagnosis transfer --decision lines``, ``diagnosis
predict --decision lines``): the network's call signed off by the physics.

A report's classes are called by a decision rule (`DECISIONS`):

- ``network`` (`diagnosis.metrics.NETWORK_DECISION`): the class of the highest probability,
  per window, and per recording the class of the highest mean probability over its windows;
- ``lines`` (`LineDecision`): the network's call where the squared envelope spectrum shows
  its lines, as a vibration analyst signs a fault only where the spectrum shows it. Per
  window, with the line evidence of `diagnosis.selftrain.line_evidence` (each fault family's
  line statistic against the analytic threshold of the envelope method at a stated false-alarm
  probability, `diagnosis.envelope`): the network's top class if it is healthy or its lines
  are present (`line_support`); else its second choice if that is healthy or its lines are
  present; else healthy. A fault family's lines are its own (other families may be present
  too: a compound or a line shared by chance); a class of several defect kinds (``compound``
  = ball + outer, ``inner+outer``) keeps the network's call where the lines of any one of its
  kinds are present (the kinds' lines need not all clear the threshold in one window: the
  weaker defect's may stay below it); a class of no defect kind but healthy (a user's own
  class) is never supported. Healthy needs no lines: the rule only takes fault calls back,
  it never makes one the network did not rank first or second. A model without a healthy
  class (trained on a source matched to a rig without healthy recordings: MFPT) has nothing to
  fall back on: where neither of its first two choices is supported, its top class stands.

Per recording the same rule, with the recording's mean probabilities (the network's
per-recording verdict) and the recording's line evidence: a family's lines are present in a
recording where they are in more than `RECORDING_SUPPORT` (half) of its windows. That is the
verdict an analyst signs: the network's view of the whole recording, and lines that repeat
through it, not a chance crossing of one window (at a false-alarm probability of 0.01 per
window, noise crosses in half of a recording's windows with a vanishing probability); a
majority of the window decisions would instead let a recording whose windows are split
between a fault and healthy come out healthy, or a fault whose lines show in a third of
them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from datagen.faults import HEALTHY, class_defects

from .envelope import FAMILIES
from .metrics import RecordingDecisions

NETWORK = "network"
LINES = "lines"
DECISIONS = (NETWORK, LINES)
"""The decision rules (module docstring), the default first."""
RECORDING_SUPPORT = 0.5
"""A family's lines are present in a recording where they are in more than this share of its
windows (the ``lines`` decision per recording)."""


def _kinds(name: str) -> list[int]:
    """The columns of FAMILIES of the defect kinds of class `name` (none: healthy, a user's
    class)."""
    try:
        kinds = class_defects(name)
    except ValueError:  # a class of the user's: no defect kind
        return []
    return [FAMILIES.index(kind) for kind in kinds if kind in FAMILIES]


def line_support(present: np.ndarray, model_labels: Sequence[str]) -> np.ndarray:
    """[M, K] bool: whether the line evidence `present` [M, len(FAMILIES)] supports each class
    of `model_labels` in each window: healthy where no family's lines are present, a fault
    family where its own are (others may be too), a class of several defect kinds (compound,
    'inner+outer') where any of its kinds' are, any other class nowhere."""
    present = np.asarray(present, dtype=bool)
    support = np.zeros((present.shape[0], len(model_labels)), dtype=bool)
    for k, name in enumerate(model_labels):
        if name == HEALTHY:
            support[:, k] = ~present.any(axis=1)
        elif kinds := _kinds(name):
            support[:, k] = present[:, kinds].any(axis=1)
    return support


def lines_decision(
    proba: np.ndarray, present: np.ndarray, model_labels: Sequence[str]
) -> np.ndarray:
    """The ``lines`` decision (module docstring) of probabilities `proba` [N, K] (classes
    `model_labels`) with the line evidence `present` [N, len(FAMILIES)]: [N] class indices.
    A model without a healthy class (a source matched to a rig that has no healthy recordings)
    has no healthy to fall back on: where neither its top class nor its second choice is
    supported, its top class stands."""
    order = np.argsort(-np.asarray(proba), axis=1, kind="stable")  # ties: the first, as argmax
    top, second = order[:, 0], order[:, min(1, order.shape[1] - 1)]
    allowed = line_support(present, model_labels)
    if HEALTHY in model_labels:
        healthy = list(model_labels).index(HEALTHY)
        allowed[:, healthy] = True  # healthy needs no lines
        fallback = np.full_like(top, healthy)
    else:  # nothing to fall back on
        fallback = top
    rows = np.arange(order.shape[0])
    return np.where(allowed[rows, top], top, np.where(allowed[rows, second], second, fallback))


@dataclass(frozen=True)
class LineDecision:
    """The ``lines`` decision of the windows whose line evidence is `present` [M,
    len(FAMILIES)] (`diagnosis.selftrain.line_evidence` of the very windows scored); a decision
    of `diagnosis.metrics.dataset_report` as `diagnosis.metrics.NETWORK_DECISION` is."""

    present: np.ndarray
    name: str = LINES

    def windows(self, proba: np.ndarray, model_labels: Sequence[str]) -> np.ndarray:
        """[M] the class called in each window."""
        return lines_decision(proba, self.present, model_labels)

    def recording_present(self, decisions: RecordingDecisions) -> np.ndarray:
        """[R, len(FAMILIES)]: whether each family's lines are present in more than
        RECORDING_SUPPORT of the windows of each decision (recording)."""
        shares = np.zeros((decisions.ids.size, self.present.shape[1]))
        np.add.at(shares, decisions.members, self.present.astype(np.float64))
        return shares / decisions.windows[:, None] > RECORDING_SUPPORT

    def recordings(self, decisions: RecordingDecisions, model_labels: Sequence[str]) -> np.ndarray:
        """[R] the class called for each recording: the rule on its mean probabilities and
        `recording_present`."""
        return lines_decision(decisions.proba, self.recording_present(decisions), model_labels)
