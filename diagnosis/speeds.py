"""The shaft speed of each recording of a real file, estimated once from its whole length.

A window of ten revolutions resolves the shaft line to about 10 %, and a per-window search
strays: on CWRU 8 of 41 recordings hold a 1 s sample 1.3-3.4 % off its recording's speed, on
MFPT 6 of 14 a sample 7 % off (docs/experiments.md, "the shaft speed from a whole recording").
Joined end to end, a recording's samples (4-10 s) resolve it to 0.1-0.25 Hz.
`recording_speeds` runs `datagen.frontend.recording_speed` (the shaft comb with its test
against a fault family's coincidence) once per recording, around the recording's stated
speed, and gives every sample of the recording that speed; where no shaft comb is found, or
the comb is a fault family's, the stated speed stays, with a warning naming the recordings.
Samples are joined in the order of their ``offset_s`` condition where the file has one
(`diagnosis import` writes it), else in file order; a gap between samples only smears the
lines a little. A file without recording ids is taken sample by sample.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from datagen.frontend import SPEED_SEARCH, recording_speed
from datagen.geometry import characteristic_frequencies
from datagen.io import Dataset, open_hdf5

from .groups import RECORDING_CONDITION, plain_id

SPEED_MODES = ("stated", "recording")
"""Where the windows' shaft speed comes from: the file's condition ``rpm`` as stated, or
`recording_speeds`."""


def recording_speeds(
    path: str | Path,
    meta: Dataset,
    log: Callable[[str], None] = print,
    search: float = SPEED_SEARCH,
) -> Dataset:
    """`meta` (the metadata of dataset file `path`) with its condition ``rpm`` replaced by
    each recording's speed (rev/min) estimated from the recording's samples joined end to end
    (module docstring), searched within +/- `search` of the recording's median stated speed.
    Logs one line: the recordings estimated, the range of their change against the stated
    speed, and (a warning) those left at the stated speed and why. Raises ValueError naming
    the file where it has no condition ``rpm``."""
    if "rpm" not in meta.conditions:
        raise ValueError(f"{path}: --speed recording needs the condition 'rpm' (a stated speed)")
    stated, unit = meta.conditions["rpm"]
    n = stated.size
    ids = (
        meta.conditions[RECORDING_CONDITION][0]
        if RECORDING_CONDITION in meta.conditions
        else np.arange(n, dtype=np.float64)
    )
    order = (
        meta.conditions["offset_s"][0]
        if "offset_s" in meta.conditions
        else np.arange(n, dtype=np.float64)
    )
    orders = characteristic_frequencies(meta.bearing, 1.0)  # per shaft revolution
    lines = [orders["bpfo"], orders["bpfi"], 2 * orders["bsf"]]
    speeds = stated.astype(np.float64).copy()
    changes, kept = [], []
    with open_hdf5(path) as file:
        signals = file["signals"]
        for recording in np.unique(ids[np.isfinite(ids)]):
            rows = np.flatnonzero(ids == recording)
            rows = rows[np.argsort(order[rows], kind="stable")]
            joined = np.concatenate([signals[row] for row in rows], axis=-1)
            nominal = float(np.median(stated[rows]))
            estimate, coincidence = recording_speed(joined, meta.fs, nominal, lines, search)
            if estimate.found:
                speeds[rows] = estimate.rpm
                changes.append(estimate.rpm / nominal - 1)
            else:
                why = coincidence or "no shaft comb"
                kept.append(f"{plain_id(recording)} ({why})")
    text = f"{Path(path).name}: shaft speed per recording from its whole length: {len(changes)}"
    if changes:
        text += (
            f" estimated, {100 * min(changes):+.2f} % to {100 * max(changes):+.2f} % of the stated"
        )
    if kept:
        text += f"; warning: {len(kept)} at the stated speed: {', '.join(kept)}"
    log(text)
    conditions = {**meta.conditions, "rpm": (speeds, unit)}
    return replace(meta, conditions=conditions)
