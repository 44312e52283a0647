"""Fixed-step RK4 integration of the bearing model, from static equilibrium to a sampled
accelerometer signal.

The model is integrated at an internal rate M x fs (M an integer, so the internal step is
dt = 1/(M fs) <= `max_step`), the pedestal acceleration (m/s^2, what a housing accelerometer
sees) is taken at every internal step, low-pass filtered and decimated by M with a polyphase
FIR (datagen.antialias: Kaiser window, -6 dB at the output Nyquist frequency, below -80 dB from
1.27 x Nyquist on; docs/physics.md), and the first `settle` seconds are discarded. The default
internal step (spec.DEFAULT_MAX_STEP) comes from the convergence study in
tests/test_convergence.py. A run is described by a simulation spec (datagen/spec.py), packed
for the kernel by `model.pack`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._jit import kernel
from .antialias import decimate
from .geometry import characteristic_frequencies, rpm_to_hz
from .model import (
    A_CAGE,
    A_SHAFT,
    A_SPIN,
    DEFECT_FIELDS,
    P_CR,
    P_K,
    P_KP,
    P_W,
    P_W_CAGE,
    P_W_SHAFT,
    P_W_SPIN,
    P_XS0,
    P_YS0,
    P_Z,
    Scratch,
    contact_forces,
    derivatives,
    exact_angles,
    pack,
    place_elements,
    rotate,
)
from .motion import Motion, angle_track, strike_table
from .spec import SimulationSpec

# Output points simulated beyond the end so the FIR tail is not cut off, and kept before the
# start of the record when the settling is dropped before filtering: more than the FIR's half
# length (10 output points, datagen.antialias), so the record is the same to the bit.
_FILTER_TAIL = 16


class SimulationError(RuntimeError):
    """The integration diverged or the static equilibrium could not be found."""


@dataclass(frozen=True)
class Simulation:
    """A simulated accelerometer record (what `simulate` and `simulate_reference` return).

    Attributes
    ----------
    acceleration : numpy.ndarray
        Pedestal acceleration [2, L], rows x (horizontal) and y (vertical, up), m/s^2: what a
        housing accelerometer sees; L = round(duration x fs).
    fs : float
        Sampling rate, Hz.
    dt : float
        Internal integration step, s.
    frequencies : dict of str to float
        The kinematic defect frequencies at this speed, Hz
        (`datagen.geometry.characteristic_frequencies`: shaft, ftf, bpfo, bpfi, bsf, ball).
    hertz_constant : float
        The load-deflection constant K used, N/m^1.5.
    static_state : numpy.ndarray
        The state the run started from at t = 0, the static equilibrium of the defect-free
        bearing: displacements (m) and velocities (m/s) of shaft and pedestal.
    """

    acceleration: np.ndarray
    fs: float
    dt: float
    frequencies: dict
    hertz_constant: float
    static_state: np.ndarray = field(repr=False)

    @property
    def time(self) -> np.ndarray:
        """The time points of the record, s (0 at the end of the settling period)."""
        return np.arange(self.acceleration.shape[1]) / self.fs


def static_equilibrium(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Static state y0 (m, m/s) at t = 0 of the defect-free bearing, and the ball loads (N).

    Solves F_x = 0, F_y = -W for the shaft-pedestal offset, then places the pedestal on its
    spring (k_p x_p = F_x). The shaft spring k_s is referenced to the solution, so the balls
    carry all of W. Writes the shaft rest position into `p`."""
    no_defects = np.zeros((0, DEFECT_FIELDS))
    w = Scratch(p, no_defects)
    angles = np.empty((3, 2))
    exact_angles(0.0, p, angles)
    place_elements(
        angles,
        0.0,
        no_defects,
        np.ones((0, 1)),
        w.pitch_cos,
        w.pitch_sin,
        w.ball_cos,
        w.ball_sin,
        w.phases,
    )
    load = p[P_W]

    normals = np.stack([w.ball_cos, w.ball_sin])

    def gradient(offset):
        """(F_x, F_y + W) / W: the contact forces from the kernel, balanced against the load."""
        fx, fy = contact_forces(
            offset[0],
            offset[1],
            0.0,
            0.0,
            w.ball_cos,
            w.ball_sin,
            p,
            no_defects,
            w.phases,
            w.loads,
        )
        return np.array([fx, fy + load]) / load

    def deflections(offset):
        return np.clip(offset @ normals - p[P_CR], 0.0, None)

    def potential(offset):
        """Elastic energy of the contacts plus the work of the load, / W (m): convex, and its
        gradient is `gradient`, so its minimum is the equilibrium."""
        return 0.4 * p[P_K] * np.sum(deflections(offset) ** 2.5) / load + offset[1]

    def hessian(offset):
        """Contact stiffness sum over loaded balls of 1.5 K sqrt(delta) n n^T, / W (1/m)."""
        return (normals * 1.5 * p[P_K] * np.sqrt(deflections(offset))) @ normals.T / load

    # Damped Newton on the convex potential from Stribeck's estimate (Q_max ~ 4.37 W/Z), the
    # lowest ball at t = 0 put in contact. The damping term lets a single loaded ball roll
    # the shaft sideways until a second one takes load (the Hessian is singular there).
    max_ball = 4.37 * load / p[P_Z]
    lowest = max(-w.ball_sin.min(), 0.5)
    scale = p[P_CR] + (max_ball / p[P_K]) ** (2 / 3)
    offset = np.array([0.0, -scale / lowest])
    for _ in range(200):
        slope = gradient(offset)
        if np.abs(slope).max() < 1e-12:
            break
        curvature = hessian(offset)
        stiffest = np.linalg.eigvalsh(curvature).max()
        if stiffest == 0.0:  # no ball in contact: move towards the load by one deflection
            step = -slope * scale
        else:
            softest = np.linalg.eigvalsh(curvature).min()
            damping = 1e-3 * stiffest if softest < 1e-6 * stiffest else 0.0
            step = -np.linalg.solve(curvature + damping * np.eye(2), slope)
        # Keep a step that reduces the imbalance; otherwise backtrack on the potential (Armijo).
        if np.abs(gradient(offset + step)).max() >= np.abs(slope).max():
            start = potential(offset)
            for _ in range(60):
                if potential(offset + step) <= start + 1e-4 * slope @ step:
                    break
                step /= 2
        offset = offset + step
    error = np.abs(gradient(offset)).max()
    if not error < 1e-9:
        raise SimulationError(
            f"static equilibrium not found for load {load} N (residual {error:.2e} of W)"
        )
    dx, dy = offset
    fx, fy = gradient(offset) * load - np.array([0.0, load])
    xp, yp = fx / p[P_KP], fy / p[P_KP]
    p[P_XS0], p[P_YS0] = xp + dx, yp + dy
    state = np.array([xp + dx, yp + dy, xp, yp, 0.0, 0.0, 0.0, 0.0])
    return state, w.loads.copy()


_RESYNC = 1023  # re-evaluate the angles exactly every 1024 steps, against rounding drift


@kernel
def integrate_rk4(y0, p, defects, strikes, pitch_cos, pitch_sin, track, dt, n_steps):
    """Classical RK4 from y0 at t = 0; returns the pedestal acceleration [2, n_steps] (m/s^2;
    rows x, y) at t = i dt and the index of the first non-finite step (-1 if none).

    track: cage, shaft and spin angles at every half step (motion.angle_track), or empty for
    steady rolling at the rates in `p`; strikes: per defect, the share of its full drop per
    half ball revolution of a ball pit (one pass of the pit over the outer, then the inner
    race; 0: it misses the race) and per ball passage of a race defect (motion.strike_table;
    one column of ones: the full drops of steady rolling);
    pitch_cos/sin: cos/sin of the ball pitch angles 2 pi j / Z.

    Between exact evaluations every 1024 steps, the angles are advanced by rotation through
    the (small) track increments, or the constant half-step increments of steady rolling, and
    balls and defects are placed once per distinct stage time, so a step costs no
    trigonometric call. The placement at t + dt serves both the last stage of a step and the
    first of the next, so a step places twice, except at the exact re-evaluations."""
    n = 8  # state size, a literal so the stage loops unroll
    n_balls = pitch_cos.shape[0]
    accel = np.empty((2, n_steps))  # channels first: the decimation reads rows
    y = y0.copy()
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    stage = np.empty(n)
    ball_cos = np.empty(n_balls)
    ball_sin = np.empty(n_balls)
    loads = np.empty(n_balls)
    phases = np.empty((defects.shape[0], 3))
    angles = np.empty((3, 2))
    half = 0.5 * dt
    steady = track.shape[0] == 0
    half_turn = np.empty((3, 2))
    _half_turns(p, half, half_turn)
    for i in range(n_steps):
        start = 2 * i
        if (i & _RESYNC) == 0:
            if steady:
                exact_angles(i * dt, p, angles)
            else:
                for row in range(3):
                    angles[row, 0] = math.cos(track[start, row])
                    angles[row, 1] = math.sin(track[start, row])
            if not np.all(np.isfinite(y)):
                return accel, i
            # Elsewhere the previous step's last placement, at this same instant, still holds.
            # The three placements are written out on purpose: folding them into a helper
            # that returns the shaft angle slowed the compiled loop (docs/performance.md).
            place_elements(
                angles,
                _spin(track, p, start, half),
                defects,
                strikes,
                pitch_cos,
                pitch_sin,
                ball_cos,
                ball_sin,
                phases,
            )
        shaft_c, shaft_s = angles[A_SHAFT, 0], angles[A_SHAFT, 1]
        derivatives(y, shaft_c, shaft_s, ball_cos, ball_sin, p, defects, phases, loads, k1)
        for m in range(n):
            stage[m] = y[m] + half * k1[m]
        _advance(angles, track, start, half_turn)
        place_elements(
            angles,
            _spin(track, p, start + 1, half),
            defects,
            strikes,
            pitch_cos,
            pitch_sin,
            ball_cos,
            ball_sin,
            phases,
        )
        shaft_c, shaft_s = angles[A_SHAFT, 0], angles[A_SHAFT, 1]
        derivatives(stage, shaft_c, shaft_s, ball_cos, ball_sin, p, defects, phases, loads, k2)
        for m in range(n):
            stage[m] = y[m] + half * k2[m]
        derivatives(stage, shaft_c, shaft_s, ball_cos, ball_sin, p, defects, phases, loads, k3)
        for m in range(n):
            stage[m] = y[m] + dt * k3[m]
        _advance(angles, track, start + 1, half_turn)
        place_elements(
            angles,
            _spin(track, p, start + 2, half),
            defects,
            strikes,
            pitch_cos,
            pitch_sin,
            ball_cos,
            ball_sin,
            phases,
        )
        shaft_c, shaft_s = angles[A_SHAFT, 0], angles[A_SHAFT, 1]
        derivatives(stage, shaft_c, shaft_s, ball_cos, ball_sin, p, defects, phases, loads, k4)
        accel[0, i] = k1[6]
        accel[1, i] = k1[7]
        for m in range(n):
            y[m] += _increment(k1[m], k2[m], k3[m], k4[m], dt)
    if not np.all(np.isfinite(y)):
        return accel, n_steps - 1
    return accel, -1


@kernel
def _increment(k1, k2, k3, k4, dt):
    """The RK4 increment of one state over a step dt from its four stage slopes."""
    return dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)


@kernel
def _half_turns(p, half, half_turn):
    """(cos, sin) of the cage, shaft and spin angles turned in a half step `half` (s) of
    steady rolling at the rates in `p`, into `half_turn` [3, 2]."""
    for row, rate in ((A_CAGE, p[P_W_CAGE]), (A_SHAFT, p[P_W_SHAFT]), (A_SPIN, p[P_W_SPIN])):
        half_turn[row, 0], half_turn[row, 1] = math.cos(rate * half), math.sin(rate * half)


@kernel
def _spin(track, p, k, half):
    """Absolute ball spin angle (rad) at half step k."""
    return track[k, A_SPIN] if track.shape[0] > 0 else p[P_W_SPIN] * k * half


@kernel
def _advance(angles, track, k, half_turn):
    """Rotate each (cos, sin) row of `angles` from half step k to k + 1: by the constant
    `half_turn` in steady rolling, else by the track increment, which is small (< 0.01 rad),
    so a 5th-order Taylor series gives its cos/sin to machine precision."""
    for row in range(3):
        if track.shape[0] == 0:
            dc, ds = half_turn[row, 0], half_turn[row, 1]
        else:
            dc, ds = _small_turn(track[k + 1, row] - track[k, row])
        angles[row, 0], angles[row, 1] = rotate(angles[row, 0], angles[row, 1], dc, ds)


@kernel
def _small_turn(x):
    """(cos, sin) of a small angle x (|x| < 0.01 rad) by the 5th-order Taylor series."""
    x2 = x * x
    return 1.0 - x2 * (0.5 - x2 * (1.0 / 24.0)), x * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0)))


@dataclass(frozen=True)
class SampleGrid:
    """The internal and output time grids of one record: `factor` internal RK4 steps per
    output point at `fs` Hz, `n_settle` output points discarded, `n_out` kept, and a short
    FIR tail simulated beyond the end so the anti-aliasing filter is not cut off."""

    fs: float
    factor: int
    n_settle: int
    n_out: int

    @classmethod
    def for_record(cls, fs: float, duration: float, settle: float, max_step: float):
        """The grid of a `duration` s record after `settle` s, RK4 step <= `max_step` s."""
        return cls(fs, internal_factor(fs, max_step), round(settle * fs), round(duration * fs))

    @property
    def dt(self) -> float:
        """Internal RK4 step, s."""
        return 1.0 / (self.factor * self.fs)

    @property
    def n_steps(self) -> int:
        """Internal steps integrated, settling and FIR tail included."""
        return (self.n_settle + self.n_out + _FILTER_TAIL) * self.factor

    @property
    def times(self) -> np.ndarray:
        """Internal time points t = i dt, s (from the start of settling)."""
        return np.arange(self.n_steps) * self.dt

    def record(self, internal: np.ndarray) -> np.ndarray:
        """Internal-rate points [..., n_steps] -> the anti-aliased record [..., n_out]. The
        settling is dropped before the filter, all but a FIR length of it."""
        skip = max(self.n_settle - _FILTER_TAIL, 0)
        sampled = decimate(internal[..., skip * self.factor :], self.factor)
        start = self.n_settle - skip
        return np.ascontiguousarray(sampled[..., start : start + self.n_out])


def internal_factor(fs: float, max_step: float) -> int:
    """Integer oversampling factor M so that dt = 1/(M fs) <= max_step."""
    return max(1, math.ceil(1.0 / (fs * max_step) - 1e-9))


def simulate(spec: SimulationSpec, motion: Motion | None = None) -> Simulation:
    """Simulate one run of the bearing model: the pedestal acceleration of a spec.

    From the static equilibrium under the load, the 4 degrees of freedom (shaft and pedestal,
    x and y) are integrated with fixed RK4 steps of at most ``spec.max_step`` (compiled), the
    acceleration is anti-alias filtered and decimated to ``spec.fs`` and the first
    ``spec.settle`` seconds are discarded (module docstring). Deterministic.

    Parameters
    ----------
    spec : SimulationSpec
        The bearing, operating point, defects, system and record.
    motion : Motion or None
        Speed fluctuation, cage slip and intermittent pit strikes (`datagen.motion.Motion`,
        from t = 0 at the start of settling); None: steady rolling at the kinematic rates.

    Returns
    -------
    Simulation
        ``spec.duration`` s of pedestal acceleration (x, y), m/s^2, at ``spec.fs`` Hz.

    Raises
    ------
    SimulationError
        When the integration diverges (a non-finite state; the message gives the time, step
        and spec) or the static equilibrium is not found.

    See Also
    --------
    datagen.reference.simulate_reference : the same equations with an adaptive solver.

    References
    ----------
    .. [1] The reference paper, [1] of docs/physics.md (Shock and Vibration 2020,
       article 8861899): eqs. 18-21 (the equations of motion) and 1-17 (the defects).
    .. [2] B. J. Hamrock, D. E. Brewe, "Simplified solution for stresses and deformations",
       J. Lubrication Technology 105 (1983) 171-177: the Hertz contact constant.
    """
    p, table = pack(spec)
    y0, _ = static_equilibrium(p)
    grid = SampleGrid.for_record(spec.fs, spec.duration, spec.settle, spec.max_step)
    dt, n_steps = grid.dt, grid.n_steps
    scratch = Scratch(p, table)
    if motion is None:  # steady rolling: the kernel advances the angles at constant rates
        track = np.zeros((0, 3))
        strikes = np.ones((table.shape[0], 1))
    else:
        track = angle_track(p, dt, n_steps, motion)
        strikes = strike_table(table, track, motion.ball_strikes, motion.race_strikes)
    accel, bad_step = integrate_rk4(
        y0, p, table, strikes, scratch.pitch_cos, scratch.pitch_sin, track, dt, n_steps
    )
    geometry, operating = spec.geometry, spec.operating
    if bad_step >= 0:
        raise SimulationError(
            f"non-finite state at t = {bad_step * dt:.6g} s (dt = {dt:.3g} s) for "
            f"{geometry.name} at {operating.rpm} rpm, {operating.load} N, "
            f"K = {p[P_K]:.4g} N/m^1.5, "
            f"clearance {geometry.radial_clearance:.3g} m, {spec.system}, "
            f"defects {list(spec.defects)}"
        )
    return Simulation(
        acceleration=grid.record(accel),
        fs=float(spec.fs),
        dt=dt,
        frequencies=characteristic_frequencies(geometry, rpm_to_hz(operating.rpm)),
        hertz_constant=float(p[P_K]),
        static_state=y0,
    )
