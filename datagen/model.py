"""Equations of motion of the 4-DOF shaft + pedestal bearing model.

Degrees of freedom (m, y up): shaft / inner race x_s, y_s; pedestal / outer race x_p, y_p.

    m_s x_s'' + c_s x_s' + k_s (x_s - x_s0) + F_x = U_x(t)
    m_s y_s'' + c_s y_s' + k_s (y_s - y_s0) + F_y = U_y(t) - W
    m_p x_p'' + c_p x_p' + k_p x_p - F_x = 0
    m_p y_p'' + c_p y_p' + k_p y_p - F_y = 0

    F_x = sum_j Q_j cos(theta_j),  F_y = sum_j Q_j sin(theta_j),  Q_j = K delta_j^1.5 (delta_j > 0)
    delta_j = (x_s - x_p) cos(theta_j) + (y_s - y_p) sin(theta_j) - c_r - H_j(t)
    theta_j = theta_0 + 2 pi j / Z + omega_cage t

(reference paper, eqs. 18-21). W is the radial load carried by this bearing, N. Displacements are
measured from the static equilibrium of the unloaded pedestal. The optional shaft support spring
k_s acts about the shaft's static position (x_s0, y_s0), so it carries none of the static load:
the balls carry all of W (load share 100 %) whatever k_s is. U(t) is an optional shaft-rate
excitation: a rotating unbalance force at 1x and a misalignment force at 2x shaft speed.
An optional contact damping c_c adds c_c times the relative shaft-pedestal velocity along
ball j's contact normal to each loaded ball's force (Q_j >= 0; the rotation of the normal and
dH_j/dt are neglected).

The hot functions are numba-compiled and work on plain float64 arrays; `pack` builds the
parameter vector and the defect table they read from a simulation spec (datagen/spec.py).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .defects import PROFILES, BallDefect, Defect, defect_drop
from .geometry import BearingGeometry, kinematic_rates
from .spec import SimulationSpec

# Layout of the packed kernel inputs, read only by the compiled kernels (here, in
# integrator.py and in motion.py); everything else works on the spec dataclasses.

# Indices into the parameter vector p.
(
    P_INV_MS,
    P_INV_MP,
    P_KS,
    P_KP,
    P_CS,
    P_CP,
    P_CC,
    P_K,
    P_CR,
    P_W,
    P_Z,
    P_W_CAGE,
    P_W_SHAFT,
    P_W_SPIN,
    P_THETA0,
    P_XS0,
    P_YS0,
    P_UNBALANCE_C,
    P_UNBALANCE_S,
    P_MISALIGN_C,
    P_MISALIGN_S,
) = range(21)
N_PARAMETERS = 21

# Columns of one row of the defect table.
(
    KIND,
    COS_HALF_WIDTH,
    SIN_HALF_WIDTH,
    DEPTH,
    COS_POSITION,
    SIN_POSITION,
    PROFILE,
    BALL_INDEX,
    BALL_RADIUS,
    OUTER_RADIUS,
    INNER_RADIUS,
    POSITION,
    OUTER_DROP,
    INNER_DROP,
    DIRECTION,
    PASSAGE_RATE,
    PASSAGE_ORIGIN,
) = range(17)
DEFECT_FIELDS = 17

OUTER_CODE, INNER_CODE, BALL_CODE = 0, 1, 2
"""Integer codes of the defect kinds in the KIND column of the defect table (stored as floats)."""
KIND_CODES = {"outer": OUTER_CODE, "inner": INNER_CODE, "ball": BALL_CODE}
"""The code of each defect kind, by its name (Defect.kind, datagen/faults.py)."""
RECTANGULAR_CODE, RESTRESSING_CODE = PROFILES.index("rectangular"), PROFILES.index("restressing")
"""Codes of the profiles the kernel tells apart in the PROFILE column (their index in
defects.PROFILES)."""


def pack(spec: SimulationSpec) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's inputs from a simulation spec: the parameter vector p [N_PARAMETERS] (SI:
    kg, N/m, N s/m, N/m^1.5, m, N; rates in rad/s, angles in rad; P_XS0, P_YS0 are left 0 for
    `integrator.static_equilibrium` to fill in; the masses are stored as their inverses, 1/kg,
    so no step divides) and the defect table [n_defects, DEFECT_FIELDS]
    (lengths in m, angles as their cos/sin), one row per defect in the spec's order. The
    rectangular profile's drop is constant, so it is stored: OUTER_DROP and INNER_DROP hold
    the full drop onto the outer and the inner race (a race spall's on its own race only, the
    other 0), which the restressing profile makes from the middle to the trailing edge too (0
    for the smoothed profile, whose drop the kernel evaluates). DIRECTION is the sign of the
    defect's motion relative to the contacts it passes, +1 or -1: a ball rolls over an
    outer-race spall at the cage rate omega_c (> 0: towards increasing angle), over an
    inner-race spall, which turns with the shaft, at omega_c - omega_shaft (< 0), and a ball
    pit turns past its contacts at the spin rate (the restressing profile's entry and exit
    edges, Singh et al., JSV 333 (2014) 5356; datagen/defects.py). PASSAGE_RATE and
    PASSAGE_ORIGIN count a race defect's ball passages for its per-passage strike shares
    (`race_passage`); 0 for a pit."""
    system, operating, geometry = spec.system, spec.operating, spec.geometry
    rates = kinematic_rates(geometry, operating.rpm)
    p = np.zeros(N_PARAMETERS)
    p[P_INV_MS], p[P_INV_MP] = 1.0 / system.shaft_mass, 1.0 / system.pedestal_mass
    p[P_KS], p[P_KP] = system.shaft_stiffness, system.pedestal_stiffness
    p[P_CS], p[P_CP], p[P_CC] = (
        system.shaft_damping,
        system.pedestal_damping,
        system.contact_damping,
    )
    p[P_K], p[P_CR] = spec.contact_constant, geometry.radial_clearance
    p[P_W], p[P_Z] = operating.load, geometry.n_balls
    p[P_W_CAGE], p[P_W_SHAFT], p[P_W_SPIN] = rates["cage"], rates["shaft"], rates["spin"]
    p[P_THETA0] = spec.cage_angle0
    # Rotating forces at shaft angle 0, as (cos, sin) components of amplitude x phase.
    p[P_UNBALANCE_C] = operating.unbalance * math.cos(operating.unbalance_phase)
    p[P_UNBALANCE_S] = operating.unbalance * math.sin(operating.unbalance_phase)
    p[P_MISALIGN_C] = operating.misalignment * math.cos(operating.misalignment_phase)
    p[P_MISALIGN_S] = operating.misalignment * math.sin(operating.misalignment_phase)
    table = np.zeros((len(spec.defects), DEFECT_FIELDS))
    for row, defect in zip(table, spec.defects, strict=True):
        _pack_defect(row, defect, geometry, rates)
        if defect.kind != "ball":
            _pack_passages(row, defect.kind, geometry.n_balls, rates, spec.cage_angle0)
    return p, table


def _pack_passages(
    row: np.ndarray, kind: str, n_balls: int, rates: dict[str, float], cage_angle0: float
) -> None:
    """PASSAGE_RATE and PASSAGE_ORIGIN of a race defect's row (see `race_passage`): the
    balls' angle relative to the defect, rho = DIRECTION (cage - position (- shaft on the
    inner race)), grows by 2 pi / Z from one ball's passage to the next, any ball's, so
    floor(Z rho / 2 pi + 1/2) counts them; pure rolling ties rho to the ball spin angle psi,
    rho = rho_0 + |omega_c (- omega_shaft)| / omega_spin psi, so the count is
    floor(PASSAGE_RATE psi + PASSAGE_ORIGIN), from 0 at t = 0."""
    relative_rate = rates["cage"] - (rates["shaft"] if kind == "inner" else 0.0)
    scale = n_balls / (2 * math.pi)
    row[PASSAGE_RATE] = scale * abs(relative_rate) / rates["spin"]
    first = scale * row[DIRECTION] * (cage_angle0 - row[POSITION]) + 0.5
    row[PASSAGE_ORIGIN] = first - math.floor(first)


def _pack_defect(
    row: np.ndarray, defect: Defect, geometry: BearingGeometry, rates: dict[str, float]
) -> None:
    """One row of the defect table (see `pack`) at the angular `rates` (rad/s,
    `geometry.kinematic_rates`); a race spall's ball index is -1."""
    half_angle, position = defect.half_angle(geometry), defect.angle
    row[KIND] = KIND_CODES[defect.kind]
    row[COS_HALF_WIDTH], row[SIN_HALF_WIDTH] = math.cos(half_angle), math.sin(half_angle)
    row[DEPTH] = defect.depth
    row[COS_POSITION], row[SIN_POSITION] = math.cos(position), math.sin(position)
    row[POSITION] = position
    row[PROFILE] = PROFILES.index(defect.profile)
    row[BALL_INDEX] = defect.ball if isinstance(defect, BallDefect) else -1
    row[BALL_RADIUS] = geometry.ball_radius
    row[OUTER_RADIUS] = geometry.outer_raceway_radius
    row[INNER_RADIUS] = geometry.inner_raceway_radius
    relative_rate = {
        "outer": rates["cage"],
        "inner": rates["cage"] - rates["shaft"],
        "ball": rates["spin"],
    }[defect.kind]
    row[DIRECTION] = math.copysign(1.0, relative_rate)
    if defect.profile != "smoothed":
        r, depth, pit = geometry.ball_radius, defect.depth, isinstance(defect, BallDefect)
        ro, ri = geometry.outer_raceway_radius, geometry.inner_raceway_radius
        # The half chord as the kernel forms it: (ball or race) radius x sin(half angle).
        if defect.kind != "inner":
            row[OUTER_DROP] = defect_drop(
                (r if pit else ro) * row[SIN_HALF_WIDTH], r, ro, True, depth
            )
        if defect.kind != "outer":
            row[INNER_DROP] = defect_drop(
                (r if pit else ri) * row[SIN_HALF_WIDTH], r, ri, False, depth
            )


# Rows of the angle array: the kernel sees time only through these rotating angles.
A_CAGE, A_SHAFT, A_SPIN = range(3)


class Scratch:
    """Work arrays of the kernel for one bearing and defect table.

    pitch_cos, pitch_sin: cos/sin of each ball's pitch angle 2 pi j / Z (constant);
    ball_cos, ball_sin: cos/sin of the ball angles theta_j at the current instant;
    phases: [n_defects, 3] cos/sin of each defect's current angle, and the share of its full
    drop the defect makes now (for a race defect, its share this ball passage, 1 unless drawn;
    for a ball pit, its share this half ball revolution: 0 where it misses the race);
    loads: ball loads Q_j, N, of the last force evaluation.
    """

    def __init__(self, p: np.ndarray, defects: np.ndarray):
        n_balls = int(p[P_Z])
        pitch = 2 * np.pi * np.arange(n_balls) / n_balls
        self.pitch_cos, self.pitch_sin = np.cos(pitch), np.sin(pitch)
        self.ball_cos, self.ball_sin = np.zeros(n_balls), np.zeros(n_balls)
        self.phases = np.zeros((defects.shape[0], 3))
        self.loads = np.zeros(n_balls)


@kernel
def exact_angles(t, p, angles):
    """(cos, sin) of the cage angle theta_0 + omega_cage t, the shaft angle omega_shaft t and
    the ball spin angle omega_spin t (rad) at time t (s) into `angles` [3, 2]."""
    cage = p[P_THETA0] + p[P_W_CAGE] * t
    shaft = p[P_W_SHAFT] * t
    spin = p[P_W_SPIN] * t
    angles[A_CAGE, 0], angles[A_CAGE, 1] = math.cos(cage), math.sin(cage)
    angles[A_SHAFT, 0], angles[A_SHAFT, 1] = math.cos(shaft), math.sin(shaft)
    angles[A_SPIN, 0], angles[A_SPIN, 1] = math.cos(spin), math.sin(spin)


@kernel
def place_elements(
    angles, spin_angle, defects, strikes, pitch_cos, pitch_sin, ball_cos, ball_sin, phases
):
    """Ball angles theta_j = cage + 2 pi j / Z and defect angles (a fixed outer-race position,
    an inner-race position turning with the shaft, a pit angle turning at the ball spin rate)
    as (cos, sin) pairs, from the cage/shaft/spin `angles`; `spin_angle` is the absolute spin
    angle, rad.

    A ball pit drops strikes[k, h] x its full drop in half revolution h (h counts half
    revolutions of the pit from angle -pi/2, so that half 2n of revolution n holds its
    outer-race strike at 0 and half 2n + 1 its inner-race strike at pi; 0: no strike). A
    spin axis that wanders keeps a real pit off a race on some passes, and on others moves its
    track off the centre line of the contact, where the race meets less of it. A race defect
    drops strikes[k, n] x its full drop in its ball passage n (`race_passage`), where the
    table has more than one column: the impacts of real spalls scatter in amplitude from
    passage to passage (datagen.motion.strike_table)."""
    c0, s0 = angles[A_CAGE, 0], angles[A_CAGE, 1]
    for j in range(pitch_cos.shape[0]):
        ball_cos[j], ball_sin[j] = rotate(c0, s0, pitch_cos[j], pitch_sin[j])
    shaft_c, shaft_s = angles[A_SHAFT, 0], angles[A_SHAFT, 1]
    spin_c, spin_s = angles[A_SPIN, 0], angles[A_SPIN, 1]
    for k in range(defects.shape[0]):
        place_defect(k, shaft_c, shaft_s, spin_c, spin_s, spin_angle, defects, strikes, phases)


@kernel
def rotate(c, s, turn_cos, turn_sin):
    """(cos, sin) of an angle with (cos, sin) = (c, s) turned by one of (turn_cos, turn_sin)."""
    return c * turn_cos - s * turn_sin, s * turn_cos + c * turn_sin


@kernel
def place_defect(k, shaft_c, shaft_s, spin_c, spin_s, spin_angle, defects, strikes, phases):
    """Row k of `phases` (see place_elements) for the shaft and spin angles (cos, sin) and the
    absolute spin angle `spin_angle` (rad)."""
    kind = defects[k, KIND]
    cp, sp = defects[k, COS_POSITION], defects[k, SIN_POSITION]
    if kind == OUTER_CODE:
        phases[k, 0], phases[k, 1] = cp, sp
    elif kind == INNER_CODE:
        phases[k, 0], phases[k, 1] = rotate(shaft_c, shaft_s, cp, sp)
    else:
        phases[k, 0], phases[k, 1] = rotate(spin_c, spin_s, cp, sp)
        half_turn = (defects[k, POSITION] + spin_angle + 0.5 * math.pi) / math.pi
        half = min(max(int(math.floor(half_turn)), 0), strikes.shape[1] - 1)
        phases[k, 2] = strikes[k, half]
        return
    # Unconditional: one column (steady rolling) clamps to it, the full drop. Skipping the
    # lookup there behind a branch made the compiled step loop about 2x slower (the paper's
    # compound fault on one core).
    passage = race_passage(defects, k, spin_angle)
    phases[k, 2] = strikes[k, min(max(passage, 0), strikes.shape[1] - 1)]


@kernel
def race_passage(defects, k, spin_angle):
    """The ball passage under way over race defect k at the absolute spin angle `spin_angle`
    (rad): any ball's, counted from 0 at t = 0, the count changing halfway between two balls,
    where no ball is over a defect narrower than the ball spacing (`_pack_passages`). Counted
    along the spin, which pure rolling ties to the shaft angle and the cage's nominal angle:
    the cage slip's jitter (1-2 % of a passage) moves no change of count near a ball."""
    return int(math.floor(defects[k, PASSAGE_RATE] * spin_angle + defects[k, PASSAGE_ORIGIN]))


@kernel
def _drop(defects, k, radius, travel, race, outer):
    """Drop (m) of a ball into defect k onto the race of radius `race` (m; outer: the outer
    race), its contact at sin(offset) `travel` from the defect centre on a circle of `radius`
    (m), signed along the contact's motion over the defect (< 0 before the middle, DIRECTION
    of `pack`): the stored full drop for the rectangular profile; for the smoothed one the
    geometric drop at the contact's distance from the nearer edge, radius (sin(half width) -
    |sin(offset)|), which shrinks to 0 at the edges; for the restressing one that drop up to
    the middle and the full drop from there to the trailing edge (Singh et al., JSV 333
    (2014) 5356: gradual entry, abrupt re-stressing exit)."""
    profile = defects[k, PROFILE]
    if profile == RECTANGULAR_CODE or (profile == RESTRESSING_CODE and travel >= 0.0):
        return defects[k, OUTER_DROP] if outer else defects[k, INNER_DROP]
    half_chord = radius * defects[k, SIN_HALF_WIDTH]
    edge = half_chord - radius * abs(travel)
    return defect_drop(edge, defects[k, BALL_RADIUS], race, outer, defects[k, DEPTH])


@kernel
def excitation(ball, cos_ball, sin_ball, defects, phases):
    """Total time-varying displacement H_j(t) (m) of ball `ball` at angle theta_j, summed over
    all defects (a compound fault is the sum on the faulty ball). Defect angles at t are read
    from `phases` (see place_elements). Indexes the table element-wise: row views would cost
    reference counting in the hot loop."""
    total = 0.0
    for k in range(defects.shape[0]):
        kind = defects[k, KIND]
        cos_def = phases[k, 0]
        sin_def = phases[k, 1]
        if kind == BALL_CODE:
            # The pit faces the outer race near spin angle 0 and the inner race near pi.
            if (
                ball != int(defects[k, BALL_INDEX])
                or phases[k, 2] == 0.0
                or abs(cos_def) <= defects[k, COS_HALF_WIDTH]
            ):
                continue
            # sin of the pit angle from its contact (0 or pi), along the spin
            r, travel = defects[k, BALL_RADIUS], defects[k, DIRECTION] * sin_def
            share = phases[k, 2]  # of the full drop, this pass
            if cos_def > 0.0:
                total += share * _drop(defects, k, r, travel, defects[k, OUTER_RADIUS], True)
            else:
                total += share * _drop(defects, k, r, -travel, defects[k, INNER_RADIUS], False)
        elif cos_ball * cos_def + sin_ball * sin_def > defects[k, COS_HALF_WIDTH]:
            outer = kind == OUTER_CODE
            race = defects[k, OUTER_RADIUS] if outer else defects[k, INNER_RADIUS]
            # sin of the ball's angle from the defect centre, along its motion over the race
            travel = defects[k, DIRECTION] * (sin_ball * cos_def - cos_ball * sin_def)
            total += phases[k, 2] * _drop(defects, k, race, travel, race, outer)
    return total


@kernel
def ball_deflection(dx, dy, cos_ball, sin_ball, clearance):
    """Deflection (m; < 0: out of contact) of a ball at angle theta_j, (cos, sin) = (cos_ball,
    sin_ball), for the shaft-pedestal offset (dx, dy) (m) and the radial clearance (m), before
    any defect excitation."""
    return dx * cos_ball + dy * sin_ball - clearance


@kernel
def ball_load(delta, stiffness, damping, normal_velocity):
    """Load Q (N) of a ball of deflection `delta` (m; < 0: out of contact) with Hertz constant
    `stiffness` (N/m^1.5), contact damping `damping` (N s/m) and relative velocity
    `normal_velocity` (m/s) along its contact normal; never negative."""
    delta = max(delta, 0.0)
    q = stiffness * delta * math.sqrt(delta)
    if damping > 0.0 and delta > 0.0:
        q = max(0.0, q + damping * normal_velocity)
    return q


@kernel
def contact_forces(dx, dy, dvx, dvy, ball_cos, ball_sin, p, defects, phases, loads):
    """Resultant ball force (F_x, F_y), N, for relative displacement (dx, dy) = shaft - pedestal
    (m) and relative velocity (dvx, dvy) (m/s), with the balls and defects placed by
    `place_elements`; the ball loads Q_j (N) go to `loads`."""
    clearance, stiffness, damping = p[P_CR], p[P_K], p[P_CC]
    has_defects = defects.shape[0] > 0
    fx = 0.0
    fy = 0.0
    for j in range(ball_cos.shape[0]):
        c = ball_cos[j]
        s = ball_sin[j]
        delta = ball_deflection(dx, dy, c, s, clearance)
        q = 0.0
        # H >= 0 only lowers delta: balls outside the load zone need neither the defect lookup
        # nor the Hertz law, whose square root is the step's costliest operation (skipping it
        # for unloaded balls sped the kernel up, docs/performance.md; an unloaded ball adds 0 to the
        # sums, so the result is the same to the bit).
        if delta > 0.0:
            if has_defects:
                delta -= excitation(j, c, s, defects, phases)
            q = ball_load(delta, stiffness, damping, dvx * c + dvy * s)
            fx += q * c
            fy += q * s
        loads[j] = q
    return fx, fy


@kernel
def derivatives(y, shaft_cos, shaft_sin, ball_cos, ball_sin, p, defects, phases, loads, out):
    """State derivative of y = [x_s, y_s, x_p, y_p, x_s', y_s', x_p', y_p'] (SI) into `out`, at
    the instant where the shaft angle has (cos, sin) = (shaft_cos, shaft_sin) and balls and
    defects are placed by `place_elements`."""
    fx, fy = contact_forces(
        y[0] - y[2],
        y[1] - y[3],
        y[4] - y[6],
        y[5] - y[7],
        ball_cos,
        ball_sin,
        p,
        defects,
        phases,
        loads,
    )
    ux, uy = shaft_forces(
        shaft_cos, shaft_sin, p[P_UNBALANCE_C], p[P_UNBALANCE_S], p[P_MISALIGN_C], p[P_MISALIGN_S]
    )
    out[0] = y[4]
    out[1] = y[5]
    out[2] = y[6]
    out[3] = y[7]
    out[4], out[5], out[6], out[7] = accelerations(
        y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], fx, fy, ux, uy, p[P_W],
        p[P_INV_MS], p[P_INV_MP], p[P_KS], p[P_KP], p[P_CS], p[P_CP], p[P_XS0], p[P_YS0],
    )  # fmt: skip


@kernel
def shaft_forces(c, s, unbalance_c, unbalance_s, misalign_c, misalign_s):
    """Shaft-rate forces (U_x, U_y), N, at shaft angle (cos, sin) = (c, s): the unbalance at 1x
    and the misalignment at 2x, their amplitude x phase given as (cos, sin) parts."""
    c2, s2 = c * c - s * s, 2.0 * c * s
    ux = unbalance_c * c - unbalance_s * s + misalign_c * c2 - misalign_s * s2
    uy = unbalance_s * c + unbalance_c * s + misalign_s * c2 + misalign_c * s2
    return ux, uy


@kernel
def accelerations(xs, ys, xp, yp, vxs, vys, vxp, vyp, fx, fy, ux, uy, w, inv_ms, inv_mp, ks, kp,
                  cs, cp, xs0, ys0):  # fmt: skip
    """Accelerations (x_s'', y_s'', x_p'', y_p''), m/s^2, of the equations of motion (module
    docstring) at displacements (m) and velocities (m/s) of shaft and pedestal, ball force
    (fx, fy) and shaft-rate force (ux, uy) (N), load w (N), inverse masses (1/kg), stiffnesses
    (N/m), damping (N s/m) and the shaft's rest position (xs0, ys0) (m). Multiplying by the
    stored inverse is what the compiler made of the division before (fast-math 'arcp'), so the
    bytes are the same; it keeps the division out of every step (docs/performance.md)."""
    return (
        (ux - cs * vxs - ks * (xs - xs0) - fx) * inv_ms,
        (uy - w - cs * vys - ks * (ys - ys0) - fy) * inv_ms,
        (fx - cp * vxp - kp * xp) * inv_mp,
        (fy - cp * vyp - kp * yp) * inv_mp,
    )
