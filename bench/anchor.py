"""The speed anchor of bench/simulate.py: the 4-DOF bearing model as a user would write it.

The equations of datagen/model.py (reference paper, eqs. 18-21, defects eqs. 1-17) in NumPy,
the right-hand side vectorized over the balls, integrated by scipy's `solve_ivp` with its
default RK45 at rtol 1e-6, atol 1e-12 and max_step 20 us, from the static equilibrium. No
splitting at the defect edges, no compiled code: what a user without this package would run,
and what the package's speed is measured against. (datagen.reference is the accuracy
reference instead: DOP853 at rtol 1e-10, split at every defect edge, much slower.)
"""

import math

import numpy as np
from scipy.integrate import solve_ivp

from datagen.geometry import kinematic_rates
from datagen.integrator import static_equilibrium
from datagen.model import pack

RTOL, ATOL, MAX_STEP = 1e-6, 1e-12, 20e-6


def _sag(half_chord, ball_radius, race_radius, concave, depth):
    """Drop (m) of a ball into a gap of half chord `half_chord` (m), capped at `depth` (m)."""
    ball = ball_radius - np.sqrt(ball_radius**2 - half_chord**2)
    race = race_radius - np.sqrt(race_radius**2 - half_chord**2)
    return np.minimum(depth, ball - race if concave else ball + race)


def anchor_rhs(spec):
    """The right-hand side f(t, y) of y = [x_s, y_s, x_p, y_p, x_s', y_s', x_p', y_p'] (SI)."""
    system, operating, geometry = spec.system, spec.operating, spec.geometry
    rates = kinematic_rates(geometry, operating.rpm)
    n_balls = geometry.n_balls
    pitch = 2 * np.pi * np.arange(n_balls) / n_balls
    r, outer_r, inner_r = (
        geometry.ball_radius,
        geometry.outer_raceway_radius,
        geometry.inner_raceway_radius,
    )
    p, _ = pack(spec)
    y0, _ = static_equilibrium(p)
    rest = y0[:2]
    defects = [(d, d.half_angle(geometry)) for d in spec.defects]

    def excitation(t, theta):
        h = np.zeros(n_balls)
        for defect, half in defects:
            smooth = defect.profile == "smoothed"
            if defect.kind == "ball":
                psi = defect.angle + rates["spin"] * t  # 0: facing the outer race
                if abs(math.cos(psi)) <= math.cos(half):
                    continue
                concave = math.cos(psi) > 0
                edge = r * (math.sin(half) - (abs(math.sin(psi)) if smooth else 0.0))
                race = outer_r if concave else inner_r
                h[defect.ball] += _sag(edge, r, race, concave, defect.depth)
                continue
            concave = defect.kind == "outer"
            position = defect.angle + (0.0 if concave else rates["shaft"] * t)
            offset = np.angle(np.exp(1j * (theta - position)))
            over = np.abs(offset) < half
            race = outer_r if concave else inner_r
            edge = race * (math.sin(half) - (np.abs(np.sin(offset[over])) if smooth else 0.0))
            h[over] += _sag(edge, r, race, concave, defect.depth)
        return h

    def rhs(t, y):
        theta = spec.cage_angle0 + rates["cage"] * t + pitch
        c, s = np.cos(theta), np.sin(theta)
        delta = (y[0] - y[2]) * c + (y[1] - y[3]) * s - geometry.radial_clearance
        if defects:
            delta = delta - excitation(t, theta)
        delta = np.maximum(delta, 0.0)
        q = spec.contact_constant * delta**1.5
        if system.contact_damping > 0:
            approach = (y[4] - y[6]) * c + (y[5] - y[7]) * s
            q = np.where(delta > 0, np.maximum(q + system.contact_damping * approach, 0.0), 0.0)
        fx, fy = q @ c, q @ s
        shaft = rates["shaft"] * t
        ux = operating.unbalance * math.cos(shaft + operating.unbalance_phase)
        uy = operating.unbalance * math.sin(shaft + operating.unbalance_phase)
        ux += operating.misalignment * math.cos(2 * shaft + operating.misalignment_phase)
        uy += operating.misalignment * math.sin(2 * shaft + operating.misalignment_phase)
        ms, mp = system.shaft_mass, system.pedestal_mass
        return np.array(
            [
                y[4],
                y[5],
                y[6],
                y[7],
                (ux - system.shaft_damping * y[4] - system.shaft_stiffness * (y[0] - rest[0]) - fx)
                / ms,
                (
                    uy
                    - operating.load
                    - system.shaft_damping * y[5]
                    - system.shaft_stiffness * (y[1] - rest[1])
                    - fy
                )
                / ms,
                (fx - system.pedestal_damping * y[6] - system.pedestal_stiffness * y[2]) / mp,
                (fy - system.pedestal_damping * y[7] - system.pedestal_stiffness * y[3]) / mp,
            ]
        )

    return rhs, y0


def simulate_anchor(spec, duration):
    """Pedestal acceleration [2, L] (m/s^2) at spec.fs over `duration` s from t = 0 (no
    settling, no anti-aliasing: the states at the sample times, from the solver's dense
    output), integrated by solve_ivp's RK45."""
    rhs, y0 = anchor_rhs(spec)
    times = np.arange(round(duration * spec.fs)) / spec.fs
    solution = solve_ivp(
        rhs,
        (0.0, times[-1]),
        y0,
        method="RK45",
        t_eval=times,
        rtol=RTOL,
        atol=ATOL,
        max_step=MAX_STEP,
    )
    if not solution.success:
        raise RuntimeError(f"anchor: {solution.message}")
    return np.stack([rhs(t, y)[6:] for t, y in zip(times, solution.y.T, strict=True)], axis=1)
