"""Rotation over time: the angle tracks that drive the model, with speed fluctuation, cage
slip and intermittent ball-pit contact.

The compiled model sees time only through three angles (rad): the cage angle (ball 0's angle
theta_0 + ...), the shaft angle and the ball spin angle. `angle_track` tabulates them at every
half RK4 step, t_k = k dt/2, so that any slow variation of speed or cage phase is exact at the
stage times:

    shaft(t) = integral of omega_shaft (1 + e(t)) dt                speed fluctuation e(t)
    cage(t)  = theta_0 + (omega_cage / omega_shaft) shaft(t) + j(t)  cage slip jitter j(t)
    spin(t)  = (omega_spin / omega_shaft) shaft(t)

The kinematic ratios are those of pure rolling (geometry.py), so every defect frequency follows
the instantaneous shaft speed. Slip is a bounded jitter of the cage phase (an Ornstein-Uhlenbeck
process): real rolling elements slip by 1-2 % of a ball-passage period, which keeps impacts
from being exactly periodic (Randall & Antoni, MSSP 25 (2011) 485, sec. 2.1) without the
cumulative drift of a random walk. Driven by the same innovations, a walk at 2 % slip drifts by
about 2.5 rad of BPFO phase in 2 s and smears the 3x-5x fault harmonics into humps, while the
bounded jitter keeps every line sharp (tests/test_motion.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from ._jit import kernel
from .geometry import BearingGeometry, bpfi, bsf, cage_frequency, rpm_to_hz
from .model import (
    A_CAGE,
    A_SHAFT,
    A_SPIN,
    BALL_CODE,
    KIND,
    P_THETA0,
    P_W_CAGE,
    P_W_SHAFT,
    P_W_SPIN,
    POSITION,
    race_passage,
)

FLUCTUATION_KINDS = ("none", "sine", "random_walk")
"""The speed fluctuations of `drawn_motion` (``randomize.speed_fluctuation_kind``)."""
STRIKE_RACES = ("together", "independent")
"""How `drawn_motion` draws a ball pit's strikes on the two races (``randomize.ball_strike_races``):
one draw per ball revolution for both, or one per pass over each race."""


@dataclass(frozen=True)
class Motion:
    """Departures from steady rolling, each on a coarse time grid from t = 0 (start of settling)
    with spacing `step` (s), linearly interpolated to the RK4 stage times: `speed_ratio`
    (instantaneous shaft speed / nominal, > 0), `cage_offset` (cage slip jitter j(t), rad); and
    `ball_strikes` [n_revolutions, 2] (per ball revolution, the share of a pit's full drop in
    [0, 1] on its pass over the outer race, column 0, and over the inner race, column 1: 0
    where it misses that race; `strike_table`); `race_strikes` [n_passages, n_race_defects]
    (per ball passage over each race defect of the spec, in its order, the share of its full
    drop). None = steady, full drops.
    A series must reach the end of the simulated span (in integrator.simulate: settle + duration
    + the anti-alias filter tail of 16 output points)."""

    step: float = 1.0
    speed_ratio: np.ndarray | None = None
    cage_offset: np.ndarray | None = None
    ball_strikes: np.ndarray | None = None
    race_strikes: np.ndarray | None = None


_NO_SERIES = np.zeros(0)


def angle_track(p: np.ndarray, dt: float, n_steps: int, motion: Motion | None = None):
    """Cage, shaft and spin angles (rad) at t_k = k dt/2, k = 0..2 n_steps, shape
    [2 n_steps + 1, 3] (columns A_CAGE, A_SHAFT, A_SPIN)."""
    motion = motion or Motion()
    span = n_steps * dt
    series = [_series(motion, name, span) for name in ("speed_ratio", "cage_offset")]
    track = np.empty((2 * n_steps + 1, 3))
    _fill_track(p, dt, series[0], series[1], motion.step, track)
    return track


def _series(motion: Motion, name: str, span: float) -> np.ndarray:
    """The validated series `name` of `motion` as contiguous floats (empty when None)."""
    values = getattr(motion, name)
    if values is None:
        return _NO_SERIES
    step = motion.step
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"motion.step must be a finite number > 0 s, got {step!r}")
    values = np.ascontiguousarray(values, dtype=float)
    # Grid points up to t = span; the relative 1e-12 absorbs the rounding of span / step.
    needed = math.ceil(span / step * (1 - 1e-12)) + 1
    if values.ndim != 1 or values.size < needed:
        raise ValueError(
            f"motion.{name} must cover the simulated span, {span:.6g} s from t = 0 (settle + "
            f"duration + filter tail), at {step:.6g} s spacing: needs {needed} points, got "
            f"shape {values.shape}"
        )
    if not np.all(np.isfinite(values)) or (name == "speed_ratio" and not np.all(values > 0)):
        bound = "finite and > 0" if name == "speed_ratio" else "finite"
        raise ValueError(f"motion.{name} must be {bound} everywhere")
    return values


@kernel
def _interpolate(series, position):
    """Linear interpolation of `series` at fractional index `position`."""
    k = min(int(position), series.shape[0] - 2)
    fraction = position - k
    return series[k] + fraction * (series[k + 1] - series[k])


@kernel
def _fill_track(p, dt, speed_ratio, cage_offset, step, track):
    """Integrate the shaft angle (trapezoidal rule on the half-step grid) and derive the cage and
    spin angles through the pure-rolling ratios."""
    half = 0.5 * dt
    cage_ratio = p[P_W_CAGE] / p[P_W_SHAFT]
    spin_ratio = p[P_W_SPIN] / p[P_W_SHAFT]
    has_speed = speed_ratio.shape[0] > 0
    has_offset = cage_offset.shape[0] > 0
    shaft = 0.0
    previous = _interpolate(speed_ratio, 0.0) if has_speed else 1.0
    for k in range(track.shape[0]):
        t = k * half
        if k > 0:
            current = _interpolate(speed_ratio, t / step) if has_speed else 1.0
            shaft += 0.5 * (previous + current) * p[P_W_SHAFT] * half
            previous = current
        jitter = _interpolate(cage_offset, t / step) if has_offset else 0.0
        track[k, A_CAGE] = p[P_THETA0] + cage_ratio * shaft + jitter
        track[k, A_SHAFT] = shaft
        track[k, A_SPIN] = spin_ratio * shaft


def ornstein_uhlenbeck(
    rng: np.random.Generator, n_points: int, step: float, sigma: float, correlation_time: float
) -> np.ndarray:
    """Stationary Ornstein-Uhlenbeck process on a grid of `step` seconds: standard deviation
    `sigma`, autocorrelation exp(-|lag| / correlation_time) (exact discretization)."""
    if sigma == 0.0:
        return np.zeros(n_points)
    decay = math.exp(-step / correlation_time)
    shocks = rng.standard_normal(n_points) * sigma * math.sqrt(1 - decay**2)
    shocks[0] = rng.standard_normal() * sigma
    # x_k = decay x_{k-1} + shock_k, as a linear recursive filter
    return lfilter([1.0], [1.0, -decay], shocks)


def strike_table(
    defects: np.ndarray, track: np.ndarray, pattern=None, race_pattern=None
) -> np.ndarray:
    """Per row of the kernel's defect table `defects` (model.pack), the share of its full
    drop the defect makes, per half ball revolution of a ball pit and per ball passage of a
    race defect (model.place_elements), until the end of `track` (angles, rad).

    Ball pits: `pattern` ([n_revolutions, 2] shares in [0, 1] over the pit's revolutions, on
    its outer-race pass and its inner-race pass, 0 where it misses that race; ones when None).
    Revolutions count from pit angle -pi/2 along the spin angles; half 2n of revolution n
    holds its outer-race strike, half 2n + 1 its inner-race strike. Race defects:
    `race_pattern` ([n_passages, n_race_defects] shares, column r for the table's r-th race
    defect; ones when None), passages counted by `model.race_passage` from 0 at t = 0. Shape
    [n_defects, the most columns any row needs]; a row's columns beyond its own are never
    read."""
    pits = [k for k in range(defects.shape[0]) if defects[k, KIND] == BALL_CODE]
    races = [k for k in range(defects.shape[0]) if defects[k, KIND] != BALL_CODE]
    n_revolutions = 1
    for k in pits:
        turns = (track[-1, A_SPIN] + defects[k, POSITION] + math.pi / 2) / (2 * math.pi)
        n_revolutions = max(n_revolutions, int(math.floor(turns)) + 1)
    n_passages = 1
    for k in races:
        last = race_passage(defects, k, track[-1, A_SPIN])
        n_passages = max(n_passages, last + 1)
    table = np.ones((defects.shape[0], max(2 * n_revolutions, n_passages)))
    if pattern is not None:
        pattern = _pattern(
            pattern, "ball strike", n_revolutions, 2, "revolutions; outer, inner race"
        )
        for k in pits:
            table[k, : 2 * n_revolutions] = pattern[:n_revolutions].ravel()
    if race_pattern is not None and races:
        race_pattern = _pattern(
            race_pattern, "race strike", n_passages, len(races), "passages; race defects"
        )
        for column, k in enumerate(races):
            table[k, :n_passages] = race_pattern[:n_passages, column]
    return table


def _pattern(values, name: str, rows: int, columns: int, axes: str) -> np.ndarray:
    """`values` as floats, checked to hold at least [rows, columns] (`axes` name them)."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 2 or values.shape[1] != columns or values.shape[0] < rows:
        raise ValueError(
            f"{name} pattern needs [{rows}, {columns}] ({axes}), got shape {values.shape}"
        )
    return values


def drawn_motion(
    geometry: BearingGeometry,
    rpm: float,
    span: float,
    seed: int,
    *,
    fluctuation_kind: str,
    fluctuation: float,
    fluctuation_frequency: float,
    fluctuation_phase: float,
    slip: float,
    slip_correlation: float,
    strike_probability: float,
    strike_share: tuple[float, float],
    strike_races: str,
    race_strike_share: tuple[float, float],
    race_defects: int,
) -> Motion:
    """The random departures from steady rolling of one run of `span` s (settle + duration)
    at `rpm` (rev/min) of the bearing `geometry`, from the random stream `seed`.

    Speed: `fluctuation_kind` "sine" (relative amplitude `fluctuation` at
    `fluctuation_frequency` Hz, phase `fluctuation_phase` rad), "random_walk" (bounded: an
    Ornstein-Uhlenbeck process of std `fluctuation`, correlation time 1 / frequency) or
    "none". Slip: a cage-phase jitter of std `slip` ball-passage periods (2 pi / Z of cage
    angle), correlated over `slip_correlation` passages at the nominal speed. Strikes
    (`strike_races`): "together", per ball revolution the pit meets both races with
    probability `strike_probability`, with a share of its full drop drawn uniformly from
    `strike_share` (low, high) anew every revolution; "independent", each pass over each
    race is drawn so on its own: a revolution strikes the outer race, the inner race, both
    or neither, with different shares (Buzzoni, D'Elia & Cocconcelli, MSSP 2020: the
    rolling element's spin axis wanders). Race strikes: each ball passage over each of
    `race_defects` race defects drops a share of its full drop drawn uniformly from
    `race_strike_share` (low, high) anew, on its own: the impulses of a spall scatter in
    amplitude from passage to passage by tens of per cent (Buzzoni, D'Elia & Cocconcelli,
    MSSP 2020; Niu et al., JSV 2015). They are drawn after everything else, and only where
    high > low, so the other draws are those of the shares' default (1, 1). Speed and slip
    are slow against the RK4 step: a grid of 1/16 of the shortest time scale, reaching 1 s
    past `span`, suffices."""
    rng = np.random.default_rng(seed)
    shaft_hz = rpm_to_hz(rpm)
    passage_time = 1 / (geometry.n_balls * cage_frequency(geometry, shaft_hz))
    correlation = slip_correlation * passage_time
    step = min(correlation, 1 / fluctuation_frequency) / 16
    span = span + 1.0
    times = np.arange(int(span / step) + 2) * step
    if fluctuation_kind == "sine":
        speed = 1 + fluctuation * np.sin(
            2 * math.pi * fluctuation_frequency * times + fluctuation_phase
        )
    elif fluctuation_kind == "random_walk":  # bounded: mean-reverting, correlation 1/frequency
        speed = 1 + ornstein_uhlenbeck(
            rng, times.size, step, fluctuation, 1 / fluctuation_frequency
        )
    else:
        speed = None
    jitter = ornstein_uhlenbeck(
        rng, times.size, step, slip * 2 * math.pi / geometry.n_balls, correlation
    )
    revolutions = int(bsf(geometry, shaft_hz) * (1 + 5 * fluctuation) * span) + 16
    if strike_races not in STRIKE_RACES:
        raise ValueError(
            f"strike_races must be one of {', '.join(STRIKE_RACES)}, got {strike_races!r}"
        )
    draws = revolutions if strike_races == "together" else 2 * revolutions
    strikes = (rng.random(draws) < strike_probability).astype(float)
    low, high = strike_share
    if high > low:  # the share of the pit's full drop, anew every draw
        strikes *= rng.uniform(low, high, draws)
    else:
        strikes *= low
    if strike_races == "together":  # one draw serves the revolution's passes over both races
        strikes = np.repeat(strikes, 2)
    passages = int(bpfi(geometry, shaft_hz) * (1 + 5 * fluctuation) * span) + 16
    low, high = race_strike_share
    if high > low:  # the share of a race defect's full drop, anew every passage
        race = rng.uniform(low, high, (passages, race_defects))
    else:
        race = np.full((passages, race_defects), float(low))
    return Motion(step, speed, jitter, strikes.reshape(revolutions, 2), race)
