"""The textbook envelope analysis (`diagnosis envelope`): no training, a decision with
a stated false-alarm probability.

Every window goes through the front end of the learned methods (`datagen.frontend.ses_orders`:
refined speed, cepstral pre-whitening, the kurtogram's band, the squared envelope spectrum in
orders) on a finer order axis (bins a quarter of the order resolution 1 / R apart, R the
window's shaft revolutions at the reference speed). The spectrum is divided by its running
median over +/- FLOOR_ORDERS (the local noise floor), so that a bin of Gaussian noise has
height h with P(h > t) = exp(-t^2 ln 2) (a Rayleigh magnitude in units of its median; Randall
& Antoni 2011, sec. 3.3, the squared envelope of Gaussian noise).

Lines (`fault_lines`, orders of the shaft speed; `datagen.geometry`): outer race k BPFO; inner
race k BPFI and k BPFI +/- 1 (shaft sidebands); ball BSF, k 2 BSF and k 2 BSF +/- FTF (cage
sidebands); k = 1 .. harmonics. Each line is searched within +/- (0.5 / R + slip x order):
half the resolution and the rolling elements' slip (1-2 %, Randall & Antoni 2011, sec. 2.2),
which also covers the speed estimate's error (under 0.5 %, tests/test_frontend.py). A line
whose search interval overlaps one of another family or a shaft harmonic's (+/- 1 / R) is
excluded for both: its height cannot say which fault it is. The rig's own combs (a drive's,
a supply's: lines most recordings of the file show at an order no fault family explains,
`persistent_lines`, `rig_combs`) are cleared from the lines the same way
(`EnvelopeClassifier.without_rig_lines`, `diagnosis envelope --rig-lines drop`), read from
the unlabelled recordings.

Statistic of a family: T = sum over its lines of ln 2 x h_max^2, h_max the largest height
within the line's interval (the largest over the channels). Under Gaussian noise each term is
about the largest of n independent unit exponentials, n = the interval's width x R (its
resolution cells), and the law of T is their convolution (`null_survival`); the
exponential's scale TAIL_SCALE is calibrated once on Gaussian noise. Thresholds (`threshold`
of the model's config):

- ``analytic``: T's (1 - alpha / (K C)) quantile under that noise model, K families, C
  channels (Bonferroni: a window of noise is called faulty with probability <= alpha);
- ``empirical``: from the healthy windows of a background (`with_background`), the
  (1 - alpha / K) quantile of each family's T over them (a constant false-alarm rate from the
  machine's own null), where they number at least K / alpha;
- ``scaled``: with fewer background windows (but at least MIN_BACKGROUND), the analytic
  threshold times the ratio of the background's median T to the noise model's median, when
  above one: the null's shape from the noise model, its level from the machine.

Decision: healthy where no family's T exceeds its threshold, else the family with the largest
T / threshold. `predict_proba` is that decision one-hot, so a recording's mean over its
windows is the share of its windows per decision and its argmax the majority vote (a tie goes
to healthy, the first class).

The speed is searched within +/- SPEED_SEARCH of the stated one. A window whose shaft comb is
not found there, or found at the search's edge (the speed may lie outside it), is scored at
the stated speed, and a warning names its recording: the
documented fallback of the front end, never silent.

References
----------
.. [1] R. B. Randall, J. Antoni, "Rolling element bearing diagnostics - a tutorial", Mech.
   Syst. Signal Process. 25 (2011) 485-520.
.. [2] W. A. Smith, R. B. Randall, "Rolling element bearing diagnostics using the Case Western
   Reserve University data: A benchmark study", Mech. Syst. Signal Process. 64-65 (2015)
   100-131: the envelope analysis of the benchmark, lines judged against the local floor.
.. [3] J. Antoni, "Fast computation of the kurtogram for the detection of transient faults",
   Mech. Syst. Signal Process. 21 (2007) 108-124.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import fftconvolve

from datagen.baseline import choose_segments, recording_text
from datagen.faults import HEALTHY
from datagen.frontend import SPEED_GRID, min_band_hz, ses_orders
from datagen.geometry import BearingGeometry
from datagen.io import Dataset, file_sha256

from .data import WindowDataset, read_metadata
from .estimators import Classifier
from .fitting import log_to_stderr
from .metadata import bearing_mismatch, checkpoint_dict, data_fingerprint, fault_orders

ENVELOPE = "envelope"
"""The method's name (model name in its checkpoint, a method of `diagnosis benchmark`)."""
CLASSES = (HEALTHY, "inner", "outer", "ball")
"""Its classes, healthy first (a tie of the per-recording vote goes to healthy)."""
FAMILIES = ("inner", "outer", "ball")
HARMONICS = 3
SLIP = 0.015
"""Half-width of a line's search interval beyond the resolution, a fraction of its order."""
FLOOR_ORDERS = 2.0
"""Half-width of the running median that is the local floor, orders."""
BINS_PER_RESOLUTION = 4
SHAFT_GUARD = 2.0
"""Half-width around a shaft harmonic that no line is searched in, in resolution cells 1 / R:
the Hann main lobe of a shaft line (its side lobes are 31 dB down)."""
TAIL_SCALE = 1.13
"""Scale of the unit exponential of a bin in the noise model, calibrated once on Gaussian
noise (3420 family statistics: 12 and 64 kHz, 6205 and 6203, windows of 10 and 20
revolutions; at 1.13 the rate of T above its 0.1 ... 0.001 quantile is 0.74-1.17 x the
stated one): the squared envelope spectrum's tail is a little heavier than a Rayleigh
magnitude's, its floor being a median of a few dozen correlated bins and its band the
kurtogram's most impulsive one."""
SPEED_SEARCH = 0.02
"""Default half-width of the speed search, a fraction of the stated speed: narrower than the
front end's 8 %, within which a strong fault's own comb of harmonics can win (MFPT: BPFI / 5
and BPFO / 3 at 94 % and 107 % of the speed; inner recall 2 % at 8 %, 48 % at 2 %)."""
MIN_BACKGROUND = 3
"""Fewest healthy background windows a threshold is set from (the median of three)."""
NULL_STEP = 0.01
"""Grid step of the noise model's law of T (units of ln 2 h^2)."""
MIN_FALSE_ALARM = 1e-12
"""The smallest false-alarm probability a threshold is set for: the noise model's survival,
one minus a sum of its law's bins, is exact to about 1e-14 (its floor in double precision),
and the probability is split over up to 3 families x the channels."""
THRESHOLD_METHODS = ("analytic", "empirical", "scaled")
WINDOW_SECONDS = 1.0
ENVELOPE_WINDOW = f"{WINDOW_SECONDS:g}s"
"""The default window of `diagnosis envelope` and of the line check of `selftrain` and the
``lines`` decision (`diagnosis.selftrain.line_evidence`), seconds: the textbook's (Smith &
Randall 2015), 25-30 revolutions at 1500-1800 rpm, an order resolution of 0.03-0.04, which
separates the fault lines from the shaft harmonics and a drive's comb at 2.1 orders from the
shaft's 2x (chosen by the development-set rule over 10 and 20 revolutions, V23 for the line
check: docs/experiments.md, 2026-12-27)."""
DEMODULATION = ("kurtogram", "full")
"""The squared envelope spectra a window's lines can be searched in, both pre-whitened: of the
kurtogram's most impulsive band, of the whole band (Smith & Randall 2015 combine both)."""
RIG_LINES = ("drop", "keep")
"""`diagnosis envelope --rig-lines`: clear the fault lines of the rig's own combs
(`EnvelopeClassifier.without_rig_lines`), or search them all."""
RIG_LEVEL = 2.5
"""A recording shows a line at an order where the median over its windows of the height
there exceeds this (units of the local floor): a bin of the noise model exceeds it with
probability exp(-RIG_LEVEL^2 ln 2 / TAIL_SCALE) = 2 %, the median of several windows far
more rarely."""
RIG_SHARE = 0.5
"""A line is the rig's own where at least this share of the file's recordings show it."""
COMB_HARMONICS = 3
"""Fewest harmonics of a rig comb present (and at least half of those below the top order)."""
SIDEBAND_ORDERS = 0.5
"""Largest offset of a rig comb's sidebands from its harmonics, orders; a comb's fundamental
lies above it."""
NOT_TRAINED = f"{ENVELOPE}: no weights to train; diagnosis envelope sets its thresholds"


def _subtract(segments: list[list[float]], low: float, high: float) -> list[list[float]]:
    """`segments` ([low, high] order intervals) less the interval [low, high]."""
    rest = []
    for a, b in segments:
        rest += [[a, min(b, low)]] if a < low else []
        rest += [[max(a, high), b]] if b > high else []
    return [[a, b] for a, b in rest if b > a]


def fault_lines(
    orders: dict[str, float], revolutions: float, harmonics: int = HARMONICS, slip: float = SLIP
) -> tuple[dict[str, list[dict]], list[dict]]:
    """The lines of each family (module docstring) for a window of `revolutions` shaft
    revolutions: ({family: [{"name", "order", "segments", "cells"}]}, the excluded lines with
    what they overlap). A line's `segments` are the [low, high] orders it is searched in: its
    interval less those of the other families' lines and less +/- SHAFT_GUARD / R around
    every shaft harmonic; `cells` = their width x R (at least 1); a line left less
    than a bin is excluded. `orders`: `fault_orders`. Raises ValueError where a family keeps
    no line (a window too short to resolve them)."""
    if not revolutions > 0 or harmonics < 1 or not 0 <= slip < 0.5:
        raise ValueError(
            f"envelope lines: revolutions {revolutions!r} > 0, harmonics {harmonics!r} >= 1 and "
            f"slip {slip!r} in [0, 0.5) expected"
        )
    bpfo, bpfi, bsf, ftf = (orders[name] for name in ("bpfo", "bpfi", "bsf", "ftf"))
    wanted = {"outer": [], "inner": [], "ball": [("BSF", bsf)]}
    for k in range(1, harmonics + 1):
        wanted["outer"].append((f"{k}xBPFO", k * bpfo))
        wanted["inner"] += [(f"{k}xBPFI", k * bpfi)]
        wanted["inner"] += [(f"{k}xBPFI{sign}1", k * bpfi + s) for sign, s in (("-", -1), ("+", 1))]
        wanted["ball"] += [(f"{2 * k}xBSF", 2 * k * bsf)]
        wanted["ball"] += [
            (f"{2 * k}xBSF{sign}FTF", 2 * k * bsf + s * ftf) for sign, s in (("-", -1), ("+", 1))
        ]
    resolution = 1.0 / revolutions
    lines = []
    for family in FAMILIES:
        for name, order in wanted[family]:
            tolerance = _tolerance(order, revolutions, slip)
            lines.append((family, name, order, order - tolerance, order + tolerance))
    guard = SHAFT_GUARD * resolution
    top = max(line[-1] for line in lines)
    shafts = [(f"{k}x shaft", k - guard, k + guard) for k in range(1, math.ceil(top + guard) + 1)]
    kept = {family: [] for family in FAMILIES}
    excluded = []
    for family, name, order, low, high in lines:
        segments, near = [[low, high]], []
        others = [(n, a, b) for f, n, _, a, b in lines if f != family] + shafts
        for other, a, b in others:
            if a < high and b > low:
                segments = _subtract(segments, a, b)
                near.append(other)
        line = _line(name, order, segments, revolutions)
        if line is None:
            excluded.append({"family": family, "name": name, "order": order, "near": near})
        else:
            kept[family].append(line)
    empty = [family for family in FAMILIES if not kept[family]]
    if empty:
        raise ValueError(
            f"envelope: a window of {revolutions:.3g} revolutions (order resolution "
            f"{resolution:.3g}) leaves family(ies) {', '.join(empty)} no line clear of the "
            "others' and the shaft harmonics'; use a longer window (e.g. 10rev)"
        )
    return kept, excluded


def _tolerance(order: float, revolutions: float, slip: float) -> float:
    """Half-width of a line's search interval, orders: half the resolution plus the slip."""
    return 0.5 / revolutions + slip * order


def _line(name: str, order: float, segments: list[list[float]], revolutions: float) -> dict | None:
    """A line searched in `segments` with its resolution cells, or None where they are
    narrower than a bin."""
    width = sum(b - a for a, b in segments)
    if width < 1.0 / revolutions / BINS_PER_RESOLUTION:
        return None
    cells = max(1.0, width * revolutions)
    return {"name": name, "order": order, "segments": segments, "cells": cells}


def _demodulation(front_end: dict) -> list[str]:
    """The spectra a model's front end searches (a model written before: the kurtogram's)."""
    return front_end.get("demodulation", list(DEMODULATION[:1]))


def persistent_lines(
    heights: np.ndarray, recordings: np.ndarray, order_axis: np.ndarray
) -> np.ndarray:
    """The orders of the lines that at least RIG_SHARE of the recordings show: `heights`
    [M, n_bins] the windows' `floor_heights` (largest over the channels) at `order_axis`,
    `recordings` [M] their recording ids; a recording shows a line where the median over its
    windows exceeds RIG_LEVEL. One order per run of adjacent bins, that of the largest mean
    height over the recordings. No label is read."""
    ids = np.unique(recordings)
    medians = np.array([np.median(heights[recordings == value], axis=0) for value in ids])
    (bins,) = np.nonzero((medians > RIG_LEVEL).mean(axis=0) >= RIG_SHARE)
    if not bins.size:
        return np.empty(0)
    level = medians.mean(axis=0)
    runs = np.split(bins, np.nonzero(np.diff(bins) > 1)[0] + 1)
    return np.array([order_axis[run[np.argmax(level[run])]] for run in runs])


def rig_combs(
    peaks: np.ndarray,
    line_orders: list[float],
    revolutions: float,
    top: float,
    slip: float = SLIP,
) -> list[dict]:
    """The rig's own combs among the `persistent_lines` `peaks` (orders), read without labels:
    a fundamental f0 is a peak above SIDEBAND_ORDERS, outside the search interval of every
    fault line (`line_orders`: the orders of all the lines of `fault_lines`, kept and
    excluded, so that a fault's own harmonics, persistent where half the recordings carry
    it, are never the rig's) and more than half a resolution cell off a shaft harmonic (the
    shaft's comb, whose lines are never searched), with at least
    COMB_HARMONICS, and half, of its harmonics k f0 below `top` among the peaks (within
    1 / R + slip f0, R = `revolutions`); f0 refined by least squares over them. Its sidebands:
    offsets from the harmonics, from there to SIDEBAND_ORDERS, that recur at COMB_HARMONICS
    harmonics or more (a modulation of the comb). A peak near a multiple of a comb already
    found belongs to it. Returns [{"fundamental", "sidebands", "harmonics" (the k present),
    "of" (the k below `top`)}]."""
    resolution = 1.0 / revolutions
    combs = []
    for f0 in np.sort(peaks):
        near = resolution + slip * f0
        if (
            f0 <= SIDEBAND_ORDERS
            or abs(f0 - round(f0)) <= 0.5 * resolution
            or any(abs(f0 - order) <= _tolerance(order, revolutions, slip) for order in line_orders)
            or any(
                abs(f0 - round(f0 / comb["fundamental"]) * comb["fundamental"]) <= near
                for comb in combs
            )
        ):
            continue
        below = np.arange(1, math.floor(top / f0) + 1)
        distance = np.abs(peaks[None, :] - below[:, None] * f0)
        present = below[distance.min(axis=1) <= near]
        if present.size < max(COMB_HARMONICS, below.size / 2):
            continue
        matched = peaks[distance[present - 1].argmin(axis=1)]
        fundamental = float(matched @ present / (present @ present))
        harmonic = np.round(peaks / fundamental)
        offsets = np.abs(peaks - harmonic * fundamental)
        side = (harmonic >= 1) & (offsets > near) & (offsets <= SIDEBAND_ORDERS)
        sidebands = []
        for offset in np.sort(offsets[side]):
            recurring = np.unique(harmonic[side & (np.abs(offsets - offset) <= resolution)])
            if recurring.size >= COMB_HARMONICS and all(
                abs(offset - known) > resolution for known in sidebands
            ):
                sidebands.append(float(offset))
        combs.append(
            {
                "fundamental": fundamental,
                "sidebands": sidebands,
                "harmonics": present.tolist(),
                "of": int(below.size),
            }
        )
    return combs


def without_combs(
    lines: dict[str, list[dict]], combs: list[dict], revolutions: float, top: float
) -> tuple[dict[str, list[dict]], list[str], list[str]]:
    """(`lines` of `fault_lines` less +/- SHAFT_GUARD / R around every harmonic of the
    `combs` below `top` and its sidebands, cells recomputed; the names of the lines dropped
    whole; the families left as they were because none of their lines would be left, a
    family that cannot be told from the rig's comb at this resolution)."""
    guard = SHAFT_GUARD / revolutions
    rig = [
        k * comb["fundamental"] + offset
        for comb in combs
        for k in range(1, math.floor(top / comb["fundamental"]) + 2)
        for offset in (0.0, *comb["sidebands"], *(-side for side in comb["sidebands"]))
    ]
    kept, dropped, whole = {}, [], []
    for family, group in lines.items():
        cleared = []
        for line in group:
            segments = line["segments"]
            for order in rig:
                segments = _subtract(segments, order - guard, order + guard)
            left = _line(line["name"], line["order"], segments, revolutions)
            if left is None:
                dropped.append(line["name"])
            else:
                cleared.append(left)
        if cleared:
            kept[family] = cleared
        else:
            kept[family] = group
            whole.append(family)
            dropped = [name for name in dropped if name not in {line["name"] for line in group}]
    return kept, dropped, whole


def null_survival(cells, grid: np.ndarray) -> np.ndarray:
    """P(T > grid) under the noise model: T the sum of independent maxima of `cells[l]`
    exponentials of scale TAIL_SCALE each (CDF (1 - exp(-s / TAIL_SCALE))^n). `grid`: 0,
    NULL_STEP, ... (units of ln 2 h^2)."""
    law = np.zeros(grid.size)
    law[0] = 1.0
    for n in cells:
        cdf = (-np.expm1(-grid / TAIL_SCALE)) ** n
        law = fftconvolve(law, np.diff(cdf, prepend=0.0))[: grid.size].clip(0)
    return (1.0 - np.cumsum(law)).clip(0)


def _null_grid(cells) -> np.ndarray:
    top = TAIL_SCALE * (
        40.0 + sum(math.log(n) + 10.0 for n in cells)
    )  # survival far below 1e-9 beyond
    return np.arange(0.0, top, NULL_STEP)


def analytic_threshold(cells, probability: float) -> float:
    """The T exceeded with `probability` under the noise model (`null_survival`). Raises
    ValueError where the survival never falls to `probability` on the grid (below what
    double precision resolves), never a threshold of 0."""
    grid = _null_grid(cells)
    below = null_survival(cells, grid) <= probability
    if not below.any():
        raise ValueError(
            f"a false-alarm probability of {probability:g} per test is below what the noise "
            f"model resolves; use one of at least {MIN_FALSE_ALARM:g}"
        )
    return float(grid[np.argmax(below)])


def check_false_alarm(value: float, name: str) -> None:
    """Raise ValueError naming `name` unless `value` is in [MIN_FALSE_ALARM, 0.5)."""
    if not MIN_FALSE_ALARM <= value < 0.5:
        raise ValueError(f"{name} must be in [{MIN_FALSE_ALARM:g}, 0.5), got {value!r}")


def null_median(cells) -> float:
    """The median of T under the noise model."""
    return analytic_threshold(cells, 0.5)


def floor_heights(spectra: np.ndarray, order_axis: np.ndarray) -> np.ndarray:
    """One window's spectra [C, n_bins] at `order_axis` in units of their local floor (the
    running median over +/- FLOOR_ORDERS, module docstring)."""
    step = order_axis[1] - order_axis[0]
    floor = median_filter(spectra, size=(1, 2 * round(FLOOR_ORDERS / step) + 1), mode="nearest")
    return spectra / np.where(floor > 0, floor, 1.0)


def family_statistics(heights: np.ndarray, order_axis: np.ndarray, lines: dict) -> np.ndarray:
    """[len(FAMILIES)] statistics T of one window's `floor_heights` [C, n_bins] at
    `order_axis` (module docstring), largest over the channels."""
    result = np.empty(len(FAMILIES))
    for f, family in enumerate(FAMILIES):
        terms = [heights[:, _searched(order_axis, line)].max(axis=1) for line in lines[family]]
        result[f] = (math.log(2) * np.square(terms)).sum(axis=0).max()
    return result


def _searched(order_axis: np.ndarray, line: dict) -> np.ndarray:
    """The bins of `order_axis` in the line's segments (at least the nearest one)."""
    inside = np.zeros(order_axis.size, dtype=bool)
    for low, high in line["segments"]:
        inside |= (order_axis >= low) & (order_axis <= high)
    if not inside.any():
        inside[np.argmin(np.abs(order_axis - np.mean(line["segments"][0])))] = True
    return inside


def check_rpm(dataset: WindowDataset) -> np.ndarray:
    """The stated speeds of `dataset`'s windows, rpm; ValueError naming the file where it has
    no condition rpm or a speed that is not > 0."""
    rpm = dataset.conditions.get("rpm")
    if rpm is None or not np.all(rpm > 0):
        raise ValueError(
            f"{dataset.path}: the envelope method needs the condition 'rpm' (> 0, the stated "
            "shaft speed of every sample)"
        )
    return rpm


class EnvelopeClassifier(Classifier):
    """The envelope analysis behind the `Classifier` interface: `model` holds the thresholds
    ({family: T}); its config (``meta["model"]["config"]``) the lines, the front end's
    settings, the false-alarm probability and how the thresholds were set. Saved as JSON
    (``model.json``, `diagnosis.checkpoint`): numbers and names only."""

    kind = ENVELOPE
    file_name = "model.json"
    weights_key = "thresholds"
    distributed = False

    def __init__(self, meta, model=None, path=None, log: Callable[[str], None] = log_to_stderr):
        super().__init__(meta, model, path, log=log)

    @classmethod
    def analytic(
        cls,
        meta: dict,
        geometry: BearingGeometry,
        rpm: float,
        false_alarm: float,
        harmonics: int = HARMONICS,
        slip: float = SLIP,
        speed_search: float | None = SPEED_SEARCH,
        demodulation: tuple[str, ...] = DEMODULATION[:1],
    ) -> EnvelopeClassifier:
        """The model with analytic thresholds. `meta`: `diagnosis.checkpoint.checkpoint_dict`
        of it, whose ``input`` (raw windows) sets the window; `rpm`: the reference speed the
        window's revolutions are counted at; `speed_search`: the front end's (None: every window
        at its stated speed); `demodulation`: the squared envelope spectra of each window, of
        DEMODULATION, whose lines are searched (several: the largest of their statistics, the
        false-alarm probability split between them). Raises ValueError for a false-alarm probability
        outside [MIN_FALSE_ALARM, 0.5), a window too short for the lines or lines too high for
        the sampling rate's band."""
        check_false_alarm(false_alarm, "false-alarm probability")
        window, fs, channels = (meta["input"][key] for key in ("window", "fs", "channels"))
        revolutions = window * rpm / 60 / fs
        orders = fault_orders(geometry)
        lines, excluded = fault_lines(orders, revolutions, harmonics, slip)
        top = max(line["segments"][-1][1] for group in lines.values() for line in group)
        max_order = top + FLOOR_ORDERS
        needed = min_band_hz(max_order, rpm / 60 * (1 + (speed_search or 0.0)))
        if needed > fs / 2:  # the kurtogram's widest band is the whole spectrum
            raise ValueError(
                f"--harmonics {harmonics}: lines up to {max_order:.3g} orders need an envelope "
                f"band {needed:.0f} Hz wide at {rpm:g} rpm, more than fs/2 = {fs / 2:g} Hz "
                "holds; use fewer harmonics"
            )
        if not demodulation or not set(demodulation) <= set(DEMODULATION):
            raise ValueError(
                f"demodulation {demodulation!r}: one or more of {', '.join(DEMODULATION)} expected"
            )
        per_test = false_alarm / (len(FAMILIES) * len(channels) * len(demodulation))
        config = {
            "false_alarm": false_alarm,
            "harmonics": harmonics,
            "slip": slip,
            "rpm": rpm,
            "revolutions": revolutions,
            "bearing": geometry.name,
            "orders": orders,
            "lines": lines,
            "excluded": excluded,
            "front_end": {
                "max_order": max_order,
                "n_bins": math.ceil(max_order * revolutions * BINS_PER_RESOLUTION) + 1,
                "speed_search": speed_search,
                "demodulation": list(demodulation),
            },
            "threshold": {"method": "analytic", "per_test": per_test, "background": None},
        }
        meta = {**meta, "model": {"name": ENVELOPE, "config": config}}
        meta["label_names"] = list(CLASSES)
        thresholds = {
            family: analytic_threshold([line["cells"] for line in lines[family]], per_test)
            for family in FAMILIES
        }
        return cls(meta, thresholds)

    @property
    def config(self) -> dict:
        return self.meta["model"]["config"]

    @property
    def order_axis(self) -> np.ndarray:
        """The orders of the front end's spectrum bins."""
        front = self.config["front_end"]
        return np.linspace(0.0, front["max_order"], front["n_bins"])

    def statistics(self, dataset: WindowDataset) -> np.ndarray:
        """[M, len(FAMILIES)] family statistics of the windows of `dataset` (raw windows, as
        `dataset()` gives them); warns (`log`) naming the recordings scored at the stated
        speed. Raises ValueError naming the file where it has no positive rpm, another
        bearing, or a window the front end cannot take."""
        return self.statistics_of(self.channel_heights(dataset))

    def evidence(self, dataset: WindowDataset) -> tuple[np.ndarray, np.ndarray]:
        """(heights [M, n_bins]: each window's `floor_heights` at `order_axis`, largest over
        the channels and spectra; its family statistics [M, len(FAMILIES)]), as `statistics`."""
        heights = self.channel_heights(dataset)
        return heights.max(axis=1), self.statistics_of(heights)

    def statistics_of(self, heights: np.ndarray) -> np.ndarray:
        """[M, len(FAMILIES)] family statistics of the windows' `channel_heights`."""
        order_axis, lines = self.order_axis, self.config["lines"]
        return np.array([family_statistics(window, order_axis, lines) for window in heights])

    def channel_heights(self, dataset: WindowDataset) -> np.ndarray:
        """[M, channels x spectra, n_bins]: each window's `floor_heights` at `order_axis`, per
        channel and demodulation (the front end: the costly part); warns (`log`) naming the
        recordings scored at the speed given. Raises ValueError as `statistics`."""
        self._check_dataset(dataset)
        front = self.config["front_end"]
        order_axis = self.order_axis
        search = front["speed_search"]
        edge = math.inf if search is None else search * (1 - 1 / (SPEED_GRID - 1))
        stated = []
        bands = [None if name == "full" else name for name in _demodulation(front)]
        heights = np.empty((len(dataset), len(dataset.channels) * len(bands), order_axis.size))
        for i in range(len(dataset)):
            window = dataset[i][0].numpy().astype(np.float64)
            rpm = float(dataset.conditions["rpm"][i])
            spectrum_at = functools.partial(
                ses_orders,
                window,
                dataset.fs,
                max_order=front["max_order"],
                n_bins=front["n_bins"],
            )
            try:
                spectra, speed, _ = spectrum_at(rpm, speed_search=search, band=bands[0])
                trusted = search is None or (speed.found and abs(speed.rpm / rpm - 1) < edge)
                if not trusted:
                    if speed.found:  # the comb's best fit at the search's edge: not trusted
                        spectra, _, _ = spectrum_at(rpm, speed_search=None, band=bands[0])
                    stated.append(i)
                at = speed.rpm if trusted else rpm
                more = [spectrum_at(at, speed_search=None, band=band)[0] for band in bands[1:]]
            except ValueError as error:
                raise ValueError(f"{dataset.path}: sample {dataset.samples[i]}: {error}") from None
            heights[i] = floor_heights(np.concatenate([spectra, *more]), order_axis)
        if stated:
            self.log(
                f"warning: {dataset.path}: {len(stated)} of {len(dataset)} windows scored at the "
                f"speed given (condition rpm: the stated one, or the recording's with --speed "
                f"recording; no shaft comb within +/- {100 * search:g} %, or at its edge): "
                f"recordings {_recordings_text(dataset, stated)}"
            )
        return heights

    def without_rig_lines(
        self, dataset: WindowDataset, heights: np.ndarray | None = None
    ) -> EnvelopeClassifier:
        """This model with its lines cleared of the rig's own combs (`persistent_lines`,
        `rig_combs`, `without_combs`) in the windows of `dataset`, read without labels, and
        analytic thresholds for the lines left; its config's ``rig_lines`` records the combs
        and the lines dropped, and `log` names them. `heights`: the windows'
        `channel_heights`, where the caller has them (None: computed here). Call it before
        `with_background` (which sets thresholds for the lines it is given). Raises ValueError
        as `statistics`."""
        if self.config["threshold"]["method"] != "analytic":
            raise ValueError("without_rig_lines: the thresholds must still be the analytic ones")
        heights = self.channel_heights(dataset) if heights is None else heights
        heights = heights.max(axis=1)
        recordings = dataset.conditions.get("recording")
        recordings = dataset.samples if recordings is None else recordings
        config = self.config
        revolutions, top = config["revolutions"], float(self.order_axis[-1])
        line_orders = [line["order"] for group in config["lines"].values() for line in group]
        line_orders += [line["order"] for line in config["excluded"]]
        peaks = persistent_lines(heights, recordings, self.order_axis)
        combs = rig_combs(peaks, line_orders, revolutions, top, config["slip"])
        lines, dropped, whole = without_combs(config["lines"], combs, revolutions, top)
        for comb in combs:
            sidebands = "".join(f", sidebands +/- {side:.3g}" for side in comb["sidebands"])
            self.log(
                f"{dataset.path}: the rig's own comb at {comb['fundamental']:.4g} orders "
                f"({len(comb['harmonics'])} of {comb['of']} harmonics{sidebands}, in at least "
                f"{RIG_SHARE:.0%} of the recordings): fault lines cleared of it, "
                f"{', '.join(dropped) or 'none'} dropped"
            )
        if whole:
            self.log(
                f"warning: {dataset.path}: every {'/'.join(whole)} line lies on the rig's comb at "
                "this resolution: kept as it is (a longer --window separates them)"
            )
        per_test = config["threshold"]["per_test"]
        thresholds = {
            family: analytic_threshold([line["cells"] for line in lines[family]], per_test)
            for family in FAMILIES
        }
        rig_lines = {"combs": combs, "dropped": dropped, "kept_whole": whole}
        config = {**config, "lines": lines, "rig_lines": rig_lines}
        meta = {**self.meta, "model": {"name": ENVELOPE, "config": config}}
        return type(self)(meta, thresholds, self.path, log=self.log)

    def _check_dataset(self, dataset: WindowDataset) -> None:
        check_rpm(dataset)
        bearing = {"name": self.config["bearing"], "orders": self.config["orders"]}
        model = f"the {ENVELOPE} model" if self.path is None else str(self.path)
        fs = self.input_config["fs"]
        mismatch = bearing_mismatch(model, bearing, fs, dataset.path, dataset.metadata)
        if mismatch is not None:  # its lines are the bearing's: nothing else can be scored
            raise ValueError(mismatch)

    def with_background(self, dataset: WindowDataset) -> EnvelopeClassifier:
        """This model with thresholds from the healthy windows of `dataset` (every window
        taken as healthy): ``empirical`` or ``scaled`` (module docstring). Raises ValueError
        with fewer than MIN_BACKGROUND windows."""
        if len(dataset) < MIN_BACKGROUND:
            raise ValueError(
                f"--background {dataset.path}: {len(dataset)} healthy window(s), fewer than the "
                f"{MIN_BACKGROUND} a threshold is set from; give more healthy recordings or a "
                "shorter --window"
            )
        values = self.statistics(dataset)
        per_family = self.config["false_alarm"] / len(FAMILIES)
        needed = math.ceil(1 / per_family)
        thresholds = {}
        if len(dataset) >= needed:
            method = "empirical"
            for f, family in enumerate(FAMILIES):
                quantile = np.quantile(values[:, f], 1 - per_family, method="higher")
                thresholds[family] = float(quantile)
        else:
            method = "scaled"
            self.log(
                f"warning: --background {dataset.path}: {len(dataset)} healthy windows, fewer "
                f"than the {needed} an empirical (1 - {per_family:.3g}) quantile needs: the "
                "analytic thresholds scaled by the background's median statistic"
            )
            for f, family in enumerate(FAMILIES):
                cells = [line["cells"] for line in self.config["lines"][family]]
                scale = max(1.0, float(np.median(values[:, f])) / null_median(cells))
                thresholds[family] = self.model[family] * scale
        record = {
            "file": dataset.path.name,
            "sha256": file_sha256(dataset.path),  # evaluate leaves these samples out of its scores
            "samples": dataset.samples.tolist(),
            "windows": len(dataset),
            "median": dict(zip(FAMILIES, np.median(values, axis=0).tolist(), strict=True)),
        }
        config = {**self.config, "threshold": {**self.config["threshold"], "method": method}}
        config["threshold"]["background"] = record
        meta = {**self.meta, "model": {"name": ENVELOPE, "config": config}}
        return type(self)(meta, thresholds, self.path, log=self.log)

    @property
    def made_from(self):
        """The background its thresholds were set from (`with_background`'s record, whose
        sha256 a model.json written before lacks), if any."""
        background = self.config["threshold"]["background"]
        return [] if background is None else [background]

    @classmethod
    def model_config(cls, config, dataset):
        raise ValueError(NOT_TRAINED)

    def fit(self, train, val=None):
        raise ValueError(NOT_TRAINED)

    @property
    def torch_threads(self):
        return None

    def decide(self, statistics: np.ndarray) -> np.ndarray:
        """[M] class indices into CLASSES of the family `statistics` [M, len(FAMILIES)]."""
        thresholds = np.array([self.model[family] for family in FAMILIES])
        ratio = statistics / thresholds
        faulty = ratio.max(axis=1) > 1
        families = np.array([CLASSES.index(family) for family in FAMILIES])
        return np.where(faulty, families[ratio.argmax(axis=1)], CLASSES.index(HEALTHY))

    def proba_of(self, statistics: np.ndarray) -> np.ndarray:
        """[M, len(CLASSES)]: the `decide` of family `statistics` [M, len(FAMILIES)], one-hot."""
        return np.eye(len(CLASSES))[self.decide(statistics)]

    def predict_proba(self, dataset, *, batch_size=256, device="cpu"):
        # batch_size and device are a neural model's: the decision is computed window by window
        return self.proba_of(self.statistics(dataset))

    def weights(self):
        return dict(self.model)

    @classmethod
    def from_weights(cls, meta, weights, path):
        """The model of `meta` with thresholds `weights`, once both hold what a model
        writes: a positive finite threshold per family, a method, lines per family."""
        try:
            config = meta["model"]["config"]
            valid = (
                isinstance(weights, dict)
                and set(weights) == set(FAMILIES)
                and all(
                    isinstance(value, int | float) and math.isfinite(value) and value > 0
                    for value in weights.values()
                )
                and config["threshold"]["method"] in THRESHOLD_METHODS
                and all(config["lines"][family] for family in FAMILIES)
                and meta["label_names"] == list(CLASSES)
            )
        except (KeyError, TypeError):
            valid = False
        if not valid:
            raise ValueError(f"not an {ENVELOPE} model (thresholds, lines or classes malformed)")
        return cls(meta, {family: float(weights[family]) for family in FAMILIES}, path)


def envelope_model(
    data: str | Path,
    *,
    window: int,
    rpm: float | None = None,
    hop: int | None = None,
    channels: list[str] | None = None,
    fs: float | None = None,
    false_alarm: float = 0.01,
    harmonics: int = HARMONICS,
    slip: float = SLIP,
    speed_search: float | None = SPEED_SEARCH,
    demodulation: tuple[str, ...] = DEMODULATION[:1],
    training: dict | None = None,
    meta: Dataset | None = None,
) -> EnvelopeClassifier:
    """The analytic model for the files of `data`'s rig: its bearing and channels, raw
    windows of `window` points (hop `hop`) at `fs` Hz (None: the file's rate), revolutions
    counted at `rpm` (rev/min, the reference speed of `diagnosis.training.resolve_windows`;
    None: the median stated speed);
    `false_alarm`, `harmonics`, `slip`, `speed_search`, `demodulation` as in
    `EnvelopeClassifier.analytic`;
    `training`: the record kept as the checkpoint's ``training`` (the options as given);
    `meta`: the file's `read_metadata`, where the caller has read it (None: read here).
    Raises ValueError naming the file (DatasetError, no rpm, a window longer than its
    samples, lines the window cannot resolve)."""
    dataset = WindowDataset(data, channels=channels, window=window, hop=hop, fs=fs, meta=meta)
    rpm = rpm or float(np.median(check_rpm(dataset)))
    checkpoint = checkpoint_dict(
        model_name=ENVELOPE,
        model_config={},
        label_names=CLASSES,
        input_config=dataset.input_config,
        training=training or {},
        data=data_fingerprint(data, dataset.metadata),
    )
    geometry = dataset.metadata.bearing
    try:
        return EnvelopeClassifier.analytic(
            checkpoint, geometry, rpm, false_alarm, harmonics, slip, speed_search, demodulation
        )
    except ValueError as error:
        raise ValueError(f"{data}: {error}") from None


def aligned_envelope(
    dataset: WindowDataset, rpm: float | None = None, false_alarm: float = 0.01
) -> tuple[EnvelopeClassifier, WindowDataset]:
    """(the analytic envelope model, its raw windows) of the very windows of `dataset` (a
    model's: its samples, window, hop, rate and channels), so that its line evidence sits
    beside that model's predictions window by window; `rpm` and `false_alarm` as in
    `envelope_model`. Raises ValueError naming the file where the windows do not align."""
    meta = dataset.metadata
    model = envelope_model(
        dataset.path,
        window=dataset.window,
        hop=dataset.hop,
        channels=dataset.channels,
        fs=dataset.fs,
        rpm=rpm,
        false_alarm=false_alarm,
        meta=meta,
    )
    raw = model.dataset(dataset.path, samples=np.unique(dataset.samples), meta=meta)
    if not (
        np.array_equal(raw.samples, dataset.samples) and np.array_equal(raw.starts, dataset.starts)
    ):
        raise ValueError(f"{dataset.path}: the envelope windows do not align with the model's")
    return model, raw


def healthy_background(
    background: str | Path, data: str | Path, recordings=None
) -> tuple[np.ndarray, bool]:
    """(the healthy samples of `background` a threshold is set from, whether `background` is
    `data` itself). `recordings`: healthy recording ids to use (None: all; where `background`
    is the scored file, the rule of the healthy-baseline mode, `datagen.baseline.
    choose_segments`: half of its healthy recordings, or the first half in time of a single
    one, so that healthy windows are left to score; the caller keeps the used samples out).
    Raises ValueError naming the file (no healthy samples, an unknown recording id)."""
    meta = read_metadata(background)
    same = file_sha256(background) == file_sha256(data)
    n = meta.shape[0]
    conditions = {name: values for name, (values, _) in meta.conditions.items()}
    recording = conditions.get("recording", np.arange(n, dtype=np.float64))
    offset = conditions.get("offset_s", np.zeros(n))
    where = f"--background {background}"
    if same:
        used, *_ = choose_segments(
            meta.labels, meta.label_names, recording, offset, recordings, where
        )
        return np.array(used, dtype=np.int64), True
    if recordings is None:
        recordings = [recording_text(value) for value in np.unique(recording)]
    healthy = meta.label_names.index(HEALTHY) if HEALTHY in meta.label_names else -1
    wanted = {recording_text(value) for value in recordings}
    used = [
        i for i in range(n) if meta.labels[i] == healthy and recording_text(recording[i]) in wanted
    ]
    if not used:
        raise ValueError(f"{where}: no {HEALTHY} samples in recordings {', '.join(sorted(wanted))}")
    return np.array(used, dtype=np.int64), False


def _recordings_text(dataset: WindowDataset, windows: list[int]) -> str:
    ids = dataset.conditions.get("recording")
    values = dataset.samples[windows] if ids is None else ids[windows]
    unique = list(dict.fromkeys(np.asarray(values).tolist()))
    text = ", ".join(f"{value:g}" for value in unique[:20])
    if ids is None:
        text = "(no recording ids) samples " + text
    return text + (f" and {len(unique) - 20} more" if len(unique) > 20 else "")
