"""Static load distribution: the load reaches the balls, centred at the bottom."""

import math

import numpy as np
import pytest

from datagen.geometry import BearingGeometry, bearing
from datagen.integrator import static_equilibrium
from datagen.model import pack
from datagen.spec import OperatingPoint, SimulationSpec, SystemParameters


def _static(geometry, load=50.0, system=None, cage_angle0=-math.pi / 2):
    spec = SimulationSpec(
        geometry,
        OperatingPoint(1750, load),
        system=system or SystemParameters(),
        cage_angle0=cage_angle0,
    )
    state, loads = static_equilibrium(pack(spec)[0])
    angles = cage_angle0 + 2 * np.pi * np.arange(geometry.n_balls) / geometry.n_balls
    return state, loads, angles


def _with_clearance(geometry, clearance):
    return BearingGeometry(**{**geometry.to_dict(), "radial_clearance": clearance})


@pytest.mark.parametrize("cage_angle0", [-math.pi / 2, -math.pi / 2 + 0.3, 1.0])
@pytest.mark.parametrize("load", [10.0, 50.0, 150.0])
def test_ball_loads_balance_the_radial_load(load, cage_angle0):
    _, loads, angles = _static(bearing("ER-16K"), load, cage_angle0=cage_angle0)
    assert np.sum(loads * np.sin(angles)) == pytest.approx(-load, rel=1e-9)
    assert np.sum(loads * np.cos(angles)) == pytest.approx(0.0, abs=1e-9 * load)


def test_load_zone_is_centred_at_the_bottom():
    _, loads, angles = _static(bearing("ER-16K"))
    loaded = loads > 0
    assert np.argmax(loads) == 0  # ball 0 sits at 6 o'clock
    assert np.all(np.sin(angles[loaded]) < 0)  # only the lower half carries load
    np.testing.assert_allclose(loads[1], loads[-1])  # symmetric about the vertical


def test_stribeck_maximum_ball_load():
    # Stribeck: Q_max ~ 4.37 W / Z for zero clearance; clearance narrows the zone, raises Q_max.
    geometry = bearing("6205")
    load = 100.0
    _, tight, _ = _static(_with_clearance(geometry, 0.0), load)
    _, loose, _ = _static(_with_clearance(geometry, 10e-6), load)
    assert tight.max() / (load / geometry.n_balls) == pytest.approx(4.37, rel=0.02)
    assert loose.max() > tight.max() * 1.1
    assert np.count_nonzero(loose) < np.count_nonzero(tight)


def test_shaft_support_spring_takes_no_static_load():
    geometry = bearing("ER-16K")
    _, free, _ = _static(geometry)
    _, supported, _ = _static(geometry, system=SystemParameters(shaft_stiffness=5e7))
    np.testing.assert_allclose(supported, free, rtol=1e-9)


def test_pedestal_sits_on_its_spring():
    state, _, _ = _static(bearing("ER-16K"), load=50.0)
    x_s, y_s, x_p, y_p = state[:4]
    assert y_p == pytest.approx(-50.0 / SystemParameters().pedestal_stiffness, rel=1e-9)
    assert x_p == pytest.approx(0.0, abs=1e-15)
    assert y_s < y_p  # the shaft sinks into the bearing below the pedestal


def test_static_solution_is_bit_identical_wherever_the_arrays_sit():
    # Reproducible datasets need bit-identical results: no summation order that depends on
    # memory alignment (fast-math reassociation) may creep into the kernel.
    reference = None
    spacers = []
    for size in range(1, 120):
        spacers.append(np.empty(size))  # shifts where the next arrays are allocated
        state, _, _ = _static(bearing("ER-16K"), cage_angle0=0.3)
        if reference is None:
            reference = state
        np.testing.assert_array_equal(state, reference)
