"""Independent reference solution of the bearing model with scipy's adaptive DOP853.

The same 4-DOF equations of motion as `datagen.model` (reference paper, eqs. 18-21), written
plainly in NumPy from the dataclasses, vectorized over the balls, and with none of the numba
kernels or packed arrays. Only the shared plumbing is reused: the simulation spec
(datagen/spec.py), the static solution y0 (`model.pack` + `integrator.static_equilibrium`), the
time-grid bookkeeping and the anti-alias decimation, so that a comparison with
`datagen.integrator.simulate` tests the integration alone.

    m_s x_s'' = U_x(t) - c_s x_s' - k_s (x_s - x_s0) - F_x
    m_s y_s'' = U_y(t) - W - c_s y_s' - k_s (y_s - y_s0) - F_y
    m_p x_p'' = F_x - c_p x_p' - k_p x_p
    m_p y_p'' = F_y - c_p y_p' - k_p y_p

    F = sum_j Q_j n_j,  n_j = (cos theta_j, sin theta_j),  theta_j = theta_0 + 2 pi j / Z + w_c t
    Q_j = K delta_j^1.5 for delta_j > 0, else 0
    delta_j = (x_s - x_p, y_s - y_p) . n_j - c_r - H_j(t)

with c_c (x_s' - x_p', y_s' - y_p') . n_j added to Q_j of a loaded ball (clipped at 0) when the
contact damping c_c is set (as in model.py: the approach velocity along the contact normal, not
the dH/dt and ball-rotation parts of d delta/dt). U(t) is the unbalance force of amplitude U at
phase omega_shaft t + phi_U plus the misalignment force M at 2 omega_shaft t + phi_M.

Defect excitation H_j (reference paper, eqs. 1-17): a ball over a defect sinks by

    H = min(h, r - sqrt(r^2 - e^2) - s (R - sqrt(R^2 - e^2)))

against a race of radius R (s = +1 concave outer race, s = -1 convex inner race), where e is the
half chord b/2 for the rectangular profile, and the distance from the nearer edge
R_e (sin(half_angle) - |sin(offset)|) for the smoothed one (R_e the race radius for a spall, the
ball radius r for a pit; offset the angle from the defect centre); the restressing one takes the
smoothed e before the middle and b/2 after it, along the relative motion (a ball over an outer
spall at the cage rate, over an inner spall at cage - shaft rate, a pit past its contact at the
spin rate; Singh et al., JSV 333 (2014) 5356), so H drops to 0 at once at the trailing edge.
A ball is over a spall when
its angular distance to the spall is below the spall's half angle; a pit at spin angle
psi = psi_0 + 2 pi BSF t faces the outer race when psi is within the half angle of 0 and the
inner race when it is within the half angle of pi.

Angular rates: cage w_c = 2 pi FTF, shaft 2 pi f_r, ball spin 2 pi BSF (pure rolling, the
reference paper's eqs. 22-23, from datagen.geometry); the inner-race spall turns with the shaft.

Discontinuities: with the rectangular profile H jumps by ~40 um (200 times the contact
deflection) at every defect entry and exit, and the ball load with it. An error-controlled
solver steps over such a jump only by shrinking its step onto it, with many rejected steps and
an error set by the tolerance; a max_step below the 0.7 ms passage time would not remove the
jump from inside some step either. But every angle is linear in t, so every entry and exit
instant is known in closed form: the integration is split there and restarted, each piece with
the set of covered balls (and the race each pit faces) fixed to its value at the middle of the
piece. On each piece the right-hand side is then smooth except for the contact law's C1 kink at
delta_j = 0 (and, with contact damping, the load step where a ball comes into contact), which
the error control handles. The same split serves the smoothed profile, whose H is continuous
with kinks at the defect edges, and the restressing one, whose H jumps only at the trailing edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .defects import BallDefect, InnerRaceDefect, OuterRaceDefect
from .geometry import BearingGeometry, characteristic_frequencies, kinematic_rates, rpm_to_hz
from .integrator import SampleGrid, Simulation, SimulationError, static_equilibrium
from .model import pack
from .spec import SimulationSpec

_SHORTEST_PIECE = 1e-13  # s; coinciding entry/exit instants split off no piece of their own


def _wrap(angle):
    """Angle(s) mapped to [-pi, pi), rad."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _per_ball(values):
    """A scalar or [n_t] array as a column that broadcasts against per-ball arrays [..., Z]."""
    return np.asarray(values)[..., None]


def _edge(half_chord, radius, travel, profile):
    """e (m) of a contact at sin(offset) `travel` from a defect's centre on a circle of
    `radius` (m), signed along the contact's motion (< 0 before the middle), for `profile`."""
    if profile == "rectangular":
        return half_chord
    inside = half_chord - radius * np.abs(travel)
    if profile == "restressing":
        return np.where(travel >= 0, half_chord, inside)
    return inside


@dataclass(frozen=True)
class _Spall:
    """A race spall: centre at angle + rate t (rad; rate 0 on the outer race, omega_shaft on
    the inner), half angle (rad), race radius (m), race sign s (+1 outer, -1 inner), depth (m),
    profile, and the sign of the balls' motion over it (that of omega_cage - rate)."""

    angle: float
    rate: float
    half_angle: float
    race_radius: float
    race_sign: int
    depth: float
    profile: str
    direction: float

    def offsets(self, t, theta):
        """Angle (rad) of each ball (angles theta, [..., Z]) from the spall centre at t."""
        return _wrap(theta - (self.angle + self.rate * _per_ball(t)))

    def sides(self, t, theta):
        """Race sign where a ball is over the spall, 0 elsewhere, [..., Z]."""
        return np.where(np.abs(self.offsets(t, theta)) < self.half_angle, self.race_sign, 0)

    def edge_distance(self, t, theta):
        """e (m), broadcastable to [..., Z]."""
        half_chord = self.race_radius * math.sin(self.half_angle)
        travel = self.direction * np.sin(self.offsets(t, theta))
        return _edge(half_chord, self.race_radius, travel, self.profile)

    def crossings(self, ball_angles0, cage_rate, t_end):
        """Entry and exit instants (s) in (0, t_end) of every ball; ball_angles0 [Z], rad."""
        return np.concatenate(
            [
                _crossing_times(angle0 - self.angle, cage_rate - self.rate, 2 * np.pi, self, t_end)
                for angle0 in ball_angles0
            ]
        )


@dataclass(frozen=True)
class _Pit:
    """A pit on ball `ball`: spin angle angle + rate t (rad; 0 facing the outer race), half
    angle seen from the ball centre (rad), ball radius (m), depth (m), profile."""

    ball: int
    angle: float
    rate: float
    half_angle: float
    ball_radius: float
    depth: float
    profile: str

    def spin_angle(self, t):
        return self.angle + self.rate * np.asarray(t)

    def sides(self, t, theta):
        """+1 on the pitted ball while the pit faces the outer race, -1 while it faces the inner
        race, 0 elsewhere, [..., Z]."""
        psi = self.spin_angle(t)
        facing = np.where(
            np.abs(_wrap(psi)) < self.half_angle,
            1,
            np.where(np.abs(_wrap(psi - np.pi)) < self.half_angle, -1, 0),
        )
        sides = np.zeros(theta.shape, dtype=int)
        sides[..., self.ball] = facing
        return sides

    def edge_distance(self, t, theta):
        """e (m), broadcastable to [..., Z]."""
        half_chord = self.ball_radius * math.sin(self.half_angle)
        psi = _per_ball(self.spin_angle(t))
        # the pit's angle from the contact it faces (0 or pi), along the spin
        face = np.where(np.cos(psi) > 0, 1.0, -1.0)
        travel = np.sign(self.rate) * face * np.sin(psi)
        return _edge(half_chord, self.ball_radius, travel, self.profile)

    def crossings(self, ball_angles0, cage_rate, t_end):
        """Instants (s) in (0, t_end) at which the pit starts or stops facing a race."""
        return _crossing_times(self.angle, self.rate, np.pi, self, t_end)


def _crossing_times(phase0, rate, period, defect, t_end):
    """Instants in (0, t_end) where phase0 + rate t = +-half_angle (mod period), s."""
    times = []
    for boundary in (-defect.half_angle, defect.half_angle):
        # phase0 + rate t = boundary + n period for integer n
        first, last = sorted((phase0 + rate * t - boundary) / period for t in (0.0, t_end))
        n = np.arange(math.ceil(first), math.floor(last) + 1)
        times.append((boundary + n * period - phase0) / rate)
    times = np.concatenate(times)
    return times[(times > 0) & (times < t_end)]


def _prepare(defect, geometry: BearingGeometry, rates: dict):
    if isinstance(defect, OuterRaceDefect | InnerRaceDefect):
        outer = isinstance(defect, OuterRaceDefect)
        rate = 0.0 if outer else rates["shaft"]
        return _Spall(
            angle=defect.angle,
            rate=rate,
            half_angle=defect.half_angle(geometry),
            race_radius=geometry.outer_raceway_radius if outer else geometry.inner_raceway_radius,
            race_sign=1 if outer else -1,
            depth=defect.depth,
            profile=defect.profile,
            direction=float(np.sign(rates["cage"] - rate)),
        )
    if isinstance(defect, BallDefect):
        return _Pit(
            ball=defect.ball,
            angle=defect.angle,
            rate=rates["spin"],
            half_angle=defect.half_angle(geometry),
            ball_radius=geometry.ball_radius,
            depth=defect.depth,
            profile=defect.profile,
        )
    raise TypeError(f"not a defect: {defect!r}")


class ReferenceModel:
    """Right-hand side of the equations of motion (module docstring).

    Works at one instant (t scalar, y [8]) or vectorized over time (t [n_t], y [8, n_t]); per-ball
    arrays are [..., Z]. State y = [x_s, y_s, x_p, y_p, x_s', y_s', x_p', y_p'] (m, m/s); the
    shaft position of the static state `y0` is the rest point of the shaft spring. Planar
    vectors are handled as complex numbers x + i y.
    """

    def __init__(self, spec: SimulationSpec, y0: np.ndarray):
        geometry, operating = spec.geometry, spec.operating
        self.rates = kinematic_rates(geometry, operating.rpm)
        self.geometry = geometry
        self.system = spec.system
        self.load = operating.load
        self.hertz_constant = spec.contact_constant
        n_balls = geometry.n_balls
        self.ball_angles0 = spec.cage_angle0 + 2 * np.pi * np.arange(n_balls) / n_balls
        self.shaft_rest = complex(y0[0], y0[1])
        self.unbalance = operating.unbalance * np.exp(1j * operating.unbalance_phase)
        self.misalignment = operating.misalignment * np.exp(1j * operating.misalignment_phase)
        self.defects = [_prepare(defect, geometry, self.rates) for defect in spec.defects]

    def ball_angles(self, t):
        """theta_j at time(s) t, rad, [..., Z]."""
        return self.ball_angles0 + self.rates["cage"] * _per_ball(t)

    def sides(self, t):
        """Per defect, which balls it acts on at time(s) t and against which race (+1 outer,
        -1 inner, 0 none), [..., Z] each."""
        theta = self.ball_angles(t)
        return [defect.sides(t, theta) for defect in self.defects]

    def breakpoints(self, t_end):
        """0, every defect entry/exit instant in between, and t_end, sorted, s."""
        crossings = [
            d.crossings(self.ball_angles0, self.rates["cage"], t_end) for d in self.defects
        ]
        times = np.unique(np.concatenate([[], *crossings]))
        apart = (np.diff(times, prepend=0.0) > _SHORTEST_PIECE) & (t_end - times > _SHORTEST_PIECE)
        return np.concatenate([[0.0], times[apart], [t_end]])

    def excitation(self, t, sides):
        """H_j (m) of every ball at time(s) t, summed over the defects, with the balls each
        defect acts on given by `sides` (see `sides`), [..., Z]."""
        r = self.geometry.ball_radius
        theta = self.ball_angles(t)
        total = np.zeros(theta.shape)
        for defect, side in zip(self.defects, sides, strict=True):
            edge = np.maximum(defect.edge_distance(t, theta), 0.0)
            race = np.where(
                side > 0, self.geometry.outer_raceway_radius, self.geometry.inner_raceway_radius
            )
            ball_sag = r - np.sqrt(r * r - edge * edge)
            race_sag = race - np.sqrt(race * race - edge * edge)
            drop = np.minimum(defect.depth, ball_sag - side * race_sag)
            total += np.where(side != 0, drop, 0.0)
        return total

    def derivative(self, t, y, excitation):
        """dy/dt (SI, shaped like y) at time(s) t, with H_j = `excitation` (m, [..., Z])."""
        s = self.system
        shaft, shaft_velocity = y[0] + 1j * y[1], y[4] + 1j * y[5]
        pedestal, pedestal_velocity = y[2] + 1j * y[3], y[6] + 1j * y[7]
        normals = np.exp(1j * self.ball_angles(t))
        # the component of a planar vector v along n_j is Re(v conj(n_j))
        towards = normals.conj()
        approach = (_per_ball(shaft - pedestal) * towards).real
        delta = np.maximum(approach - self.geometry.radial_clearance - excitation, 0.0)
        loads = self.hertz_constant * delta * np.sqrt(delta)
        if s.contact_damping > 0:
            rate = (_per_ball(shaft_velocity - pedestal_velocity) * towards).real
            loads = np.where(delta > 0, np.maximum(loads + s.contact_damping * rate, 0.0), loads)
        force = (loads * normals).sum(axis=-1)

        turn = np.exp(1j * self.rates["shaft"] * np.asarray(t))
        forcing = turn * (self.unbalance + self.misalignment * turn)  # 1x and 2x shaft rate
        shaft_accel = (
            forcing
            - 1j * self.load
            - s.shaft_damping * shaft_velocity
            - s.shaft_stiffness * (shaft - self.shaft_rest)
            - force
        ) / s.shaft_mass
        pedestal_accel = (
            force - s.pedestal_damping * pedestal_velocity - s.pedestal_stiffness * pedestal
        ) / s.pedestal_mass
        return np.array(
            [
                *y[4:8],
                shaft_accel.real,
                shaft_accel.imag,
                pedestal_accel.real,
                pedestal_accel.imag,
            ]
        )

    def integrate(self, y0, t_points, *, rtol, atol):
        """States at the sorted instants t_points (from 0), [8, n]: DOP853 on each piece between
        consecutive breakpoints, restarted from the end state of the previous piece."""
        t_end = t_points[-1]
        states = np.empty((8, t_points.size))
        y = y0
        breaks = self.breakpoints(t_end)
        for start, stop in zip(breaks[:-1], breaks[1:], strict=True):
            sides = self.sides(0.5 * (start + stop))
            # H is constant on a piece unless a non-rectangular defect covers a ball there.
            covered = zip(self.defects, sides, strict=True)
            varies = any(d.profile != "rectangular" and side.any() for d, side in covered)
            constant = None if varies else self.excitation(start, sides)

            def rhs(t, state, sides=sides, constant=constant):
                excitation = self.excitation(t, sides) if constant is None else constant
                return self.derivative(t, state, excitation)

            inside = (t_points >= start) & (t_points < stop)
            piece = solve_ivp(
                rhs,
                (start, stop),
                y,
                method="DOP853",
                t_eval=np.append(t_points[inside], stop),
                rtol=rtol,
                atol=atol,
            )
            if piece.status != 0:
                raise SimulationError(
                    f"reference solver failed at t = {start:.6g} s: {piece.message}"
                )
            states[:, inside] = piece.y[:, :-1]
            y = piece.y[:, -1]
        states[:, -1] = y
        return states


def simulate_reference(
    spec: SimulationSpec, *, rtol: float = 1e-10, atol: float = 1e-15
) -> Simulation:
    """The run of `datagen.integrator.simulate` (steady rolling), by an independent solver.

    The same equations, written plainly in NumPy (module docstring), integrated with scipy's
    adaptive DOP853, split at every defect entry and exit. The pedestal acceleration is
    evaluated where the RK4 path records it, t = i dt with dt = 1/(M fs) <= ``spec.max_step``,
    then decimated and trimmed identically: ``max_step`` only sets the sample grid, not the
    solver's step. Much slower than `simulate` (docs/performance.md): a check of it.

    Parameters
    ----------
    spec : SimulationSpec
        The run.
    rtol : float
        DOP853's relative tolerance.
    atol : float
        Its absolute tolerance, m and m/s (displacements are ~1e-6 m).

    Returns
    -------
    Simulation
        As `simulate` returns it: pedestal acceleration (x, y), m/s^2, at ``spec.fs`` Hz.

    Raises
    ------
    SimulationError
        When the solver fails or the static equilibrium is not found.

    References
    ----------
    .. [1] The reference paper, [1] of docs/physics.md (Shock and Vibration 2020,
       article 8861899): eqs. 1-21.
    .. [2] E. Hairer, S. P. Norsett, G. Wanner, *Solving Ordinary Differential Equations I*,
       2nd ed., Springer, 1993: DOP853 (`scipy.integrate.solve_ivp`).
    """
    y0, _ = static_equilibrium(pack(spec)[0])
    model = ReferenceModel(spec, y0)
    grid = SampleGrid.for_record(spec.fs, spec.duration, spec.settle, spec.max_step)
    t_points = grid.times
    states = model.integrate(y0, t_points, rtol=rtol, atol=atol)
    excitation = model.excitation(t_points, model.sides(t_points))
    accel = model.derivative(t_points, states, excitation)[6:8]
    return Simulation(
        acceleration=grid.record(accel),
        fs=float(spec.fs),
        dt=grid.dt,
        frequencies=characteristic_frequencies(spec.geometry, rpm_to_hz(spec.operating.rpm)),
        hertz_constant=float(model.hertz_constant),
        static_state=y0,
    )
