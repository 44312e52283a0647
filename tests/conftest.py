"""Shared fixtures: the reference paper's operating point and defects."""

import pytest

from datagen.defects import BallDefect, InnerRaceDefect, OuterRaceDefect
from datagen.geometry import bearing
from datagen.integrator import OperatingPoint

PAPER_OUTER = OuterRaceDefect(width=1.2e-3, depth=0.25e-3)
PAPER_INNER = InnerRaceDefect(width=1.2e-3, depth=0.25e-3)
PAPER_BALL = BallDefect(diameter=1.2e-3)

FAULT_CASES = {
    "healthy": (),
    "outer": (PAPER_OUTER,),
    "inner": (PAPER_INNER,),
    "ball": (PAPER_BALL,),
    "compound": (PAPER_BALL, PAPER_OUTER),
}


@pytest.fixture(scope="session")
def er16k():
    return bearing("ER-16K")


@pytest.fixture(scope="session")
def paper_point():
    return OperatingPoint(rpm=1750, load=50)
