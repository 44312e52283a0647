"""Kinematic frequencies and Hertz constants against published values."""

import math

import pytest

from datagen.contact import (
    combined_contact_constant,
    inner_contact_constant,
    outer_contact_constant,
)
from datagen.geometry import (
    CATALOGUE,
    BearingGeometry,
    ball_defect_frequency,
    bearing,
    bpfi,
    bpfo,
    bsf,
    cage_frequency,
    rpm_to_hz,
)

PAPER_SHAFT_HZ = rpm_to_hz(1750)


def test_er16k_matches_the_reference_paper():
    er16k = bearing("ER-16K")
    assert bpfo(er16k, PAPER_SHAFT_HZ) == pytest.approx(104.19, abs=0.005)
    assert bpfo(er16k, 1.0) == pytest.approx(3.572, abs=0.0005)
    assert ball_defect_frequency(er16k, PAPER_SHAFT_HZ) == pytest.approx(135.5, abs=0.05)
    # impulse spacings quoted by the paper: 9.6 ms and 7.38 ms
    assert 1e3 / bpfo(er16k, PAPER_SHAFT_HZ) == pytest.approx(9.6, abs=0.05)
    assert 1e3 / ball_defect_frequency(er16k, PAPER_SHAFT_HZ) == pytest.approx(7.38, abs=0.01)


def test_6205_matches_the_cwru_defect_orders():
    # CWRU Bearing Data Center: multiples of shaft speed for the drive-end SKF 6205-2RS
    skf = bearing("6205")
    assert bpfi(skf, 1.0) == pytest.approx(5.4152, abs=2e-4)
    assert bpfo(skf, 1.0) == pytest.approx(3.5848, abs=2e-4)
    assert ball_defect_frequency(skf, 1.0) == pytest.approx(4.7135, abs=2e-4)
    assert cage_frequency(skf, 1.0) == pytest.approx(0.39828, abs=5e-5)


def test_pure_rolling_identities():
    for geometry in CATALOGUE.values():
        f = 29.0
        assert bpfo(geometry, f) + bpfi(geometry, f) == pytest.approx(geometry.n_balls * f)
        assert bpfo(geometry, f) == pytest.approx(geometry.n_balls * cage_frequency(geometry, f))
        assert ball_defect_frequency(geometry, f) == pytest.approx(2 * bsf(geometry, f))


def test_contact_angle_lowers_bpfo_and_raises_bpfi():
    base = bearing("6204")
    tilted = BearingGeometry(**{**base.to_dict(), "contact_angle": math.radians(15)})
    assert bpfo(tilted, 30) > bpfo(base, 30)
    assert bpfi(tilted, 30) < bpfi(base, 30)


@pytest.mark.parametrize("name", ["6205", "6205-2RS", "6205-2rs", "er16k", "ER-16K", " 6203 "])
def test_catalogue_names_are_case_insensitive_with_short_forms(name):
    assert bearing(name) in CATALOGUE.values()


def test_unknown_bearing_names_the_catalogue():
    with pytest.raises(KeyError, match="known: ER-16K"):
        bearing("6209")


def test_invalid_geometry_is_rejected():
    with pytest.raises(ValueError, match="pitch_diameter"):
        BearingGeometry("bad", 9, 8e-3, 7e-3)
    with pytest.raises(ValueError, match="outer_groove_curvature"):
        BearingGeometry("bad", 9, 8e-3, 39e-3, outer_groove_curvature=0.5)


def test_hertz_constants_are_of_the_published_order():
    # Harris & Kotzalas: deep-groove ball bearings of this size have K ~ 1e10 N/m^1.5,
    # the convex inner contact being more compliant than the conformal outer one.
    for name in ("ER-16K", "6205"):
        geometry = bearing(name)
        k_inner, k_outer = inner_contact_constant(geometry), outer_contact_constant(geometry)
        combined = combined_contact_constant(geometry)
        assert 5e9 < combined < 2e10
        assert k_inner < k_outer
        # series combination: equal load, deflections add
        delta = (1 / k_inner) ** (2 / 3) + (1 / k_outer) ** (2 / 3)
        assert combined == pytest.approx(delta ** (-1.5))
        assert combined < min(k_inner, k_outer)


def test_conformity_stiffens_the_contact():
    base = bearing("6205")
    loose = BearingGeometry(**{**base.to_dict(), "outer_groove_curvature": 0.56})
    assert outer_contact_constant(loose) < outer_contact_constant(base)
