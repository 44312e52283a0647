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
from being exactly periodic without the cumulative drift of a random walk, which would smear
every fault line into a hump within a second (Randall & Antoni, MSSP 25 (2011) 485, sec. 2.1).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from .defects import BALL_KIND, KIND, POSITION
from .model import A_CAGE, A_SHAFT, A_SPIN, P_THETA0, P_W_CAGE, P_W_SHAFT, P_W_SPIN


def angle_track(
    p: np.ndarray,
    dt: float,
    n_steps: int,
    speed_ratio: np.ndarray | None = None,
    cage_offset: np.ndarray | None = None,
) -> np.ndarray:
    """Cage, shaft and spin angles (rad) at t_k = k dt/2, k = 0..2 n_steps, shape
    [2 n_steps + 1, 3] (columns A_CAGE, A_SHAFT, A_SPIN).

    speed_ratio: instantaneous shaft speed / nominal speed on the same grid (default 1);
    cage_offset: cage phase jitter j(t_k), rad (default 0)."""
    n_points = 2 * n_steps + 1
    times = np.arange(n_points) * (dt / 2)
    if speed_ratio is None:
        shaft = p[P_W_SHAFT] * times
    else:
        speed = p[P_W_SHAFT] * np.asarray(speed_ratio, dtype=float)
        if speed.shape != (n_points,):
            raise ValueError(f"speed_ratio must have {n_points} points, got {speed.shape}")
        increments = 0.5 * (speed[1:] + speed[:-1]) * (dt / 2)  # trapezoidal integral
        shaft = np.concatenate(([0.0], np.cumsum(increments)))
    track = np.empty((n_points, 3))
    track[:, A_SHAFT] = shaft
    track[:, A_CAGE] = p[P_THETA0] + p[P_W_CAGE] / p[P_W_SHAFT] * shaft
    track[:, A_SPIN] = p[P_W_SPIN] / p[P_W_SHAFT] * shaft
    if cage_offset is not None:
        offset = np.asarray(cage_offset, dtype=float)
        if offset.shape != (n_points,):
            raise ValueError(f"cage_offset must have {n_points} points, got {offset.shape}")
        track[:, A_CAGE] += offset
    return track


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


def strike_table(defects: np.ndarray, track: np.ndarray, pattern=None) -> np.ndarray:
    """Per packed defect and ball revolution, 1.0 where the defect can strike: ones for race
    defects; for ball pits `pattern` (a 1-D 0/1 array over the pit's revolutions, ones when
    None). Shape [n_defects, n_revolutions]."""
    n_revolutions = 1
    for k in range(defects.shape[0]):
        if defects[k, KIND] == BALL_KIND:
            turns = (track[-1, A_SPIN] + defects[k, POSITION] + math.pi / 2) / (2 * math.pi)
            n_revolutions = max(n_revolutions, int(math.floor(turns)) + 1)
    table = np.ones((defects.shape[0], n_revolutions))
    if pattern is not None:
        pattern = np.asarray(pattern, dtype=float)
        if pattern.ndim != 1 or pattern.shape[0] < n_revolutions:
            raise ValueError(
                f"ball strike pattern needs {n_revolutions} revolutions, got {pattern.shape}"
            )
        for k in range(defects.shape[0]):
            if defects[k, KIND] == BALL_KIND:
                table[k] = pattern[:n_revolutions]
    return table
