"""The load zone follows the resultant radial load (issue 26, item 3): the balls the kernel
loads are those the shaft-pedestal offset presses on, so a rotating unbalance larger than the
static load sweeps the load zone round the whole ring. An outer-race defect outside the static
load zone (3 or 12 o'clock) is then struck once per shaft turn, at BPFO with +/- 1x sidebands in
the squared envelope spectrum, and is silent under the static load alone; one at 6 o'clock is
struck under either."""

import numpy as np
import pytest

from datagen.defects import OuterRaceDefect, clock_to_angle
from datagen.integrator import simulate
from datagen.ranges import check_value
from datagen.signals import amplitude_at, amplitude_spectrum, envelope
from datagen.spec import OperatingPoint, SimulationSpec

FS = 25600.0
RUN = {"fs": FS, "duration": 0.5, "settle": 0.2}  # 2 Hz resolution: 1x = 29.2 Hz apart
LOAD = 50.0  # N, the reference paper's


def _run(er16k, clock, unbalance_fraction):
    """A paper-case run (1750 rpm, 50 N) with a 1.2 mm outer spall at `clock` (None: healthy)
    and a rotating unbalance of `unbalance_fraction` x the load."""
    defects = () if clock is None else (OuterRaceDefect(1.2e-3, 0.25e-3, clock_to_angle(clock)),)
    operating = OperatingPoint(1750.0, LOAD, unbalance=unbalance_fraction * LOAD)
    return simulate(SimulationSpec(er16k, operating, defects, **RUN))


def _bpfo_lines(run):
    """(BPFO line, mean of its +/- 1x sidebands / the line) of the squared envelope spectrum
    of the vertical channel (Randall & Antoni, MSSP 25 (2011) 485, sec. 3.2)."""
    squared = envelope(run.acceleration[1], FS) ** 2
    freqs, amps = amplitude_spectrum(squared - squared.mean(), FS)
    bpfo, shaft = run.frequencies["bpfo"], run.frequencies["shaft"]
    line = amplitude_at(freqs, amps, bpfo)
    sidebands = [amplitude_at(freqs, amps, bpfo + s * shaft) for s in (-1, 1)]
    return float(line), float(np.mean(sidebands) / line)


@pytest.fixture(scope="module")
def struck_at_six(er16k):
    return _bpfo_lines(_run(er16k, 6, 0.0))


def test_a_defect_outside_the_static_load_zone_is_silent(er16k, struck_at_six):
    healthy = _run(er16k, None, 0.0)
    for clock in (12, 3):
        run = _run(er16k, clock, 0.0)
        # never under a loaded ball: the kernel adds nothing, the record is the healthy one
        np.testing.assert_array_equal(run.acceleration, healthy.acceleration)
    line, _ = _bpfo_lines(healthy)
    # measured: 1.7e-4 (the healthy bearing's ball-pass line) against 14.3 m^2/s^4 at 6 o'clock
    assert line < 1e-4 * struck_at_six[0]


def test_a_defect_at_six_oclock_is_struck_under_the_static_load(er16k, struck_at_six):
    line, sidebands = struck_at_six
    healthy, _ = _bpfo_lines(_run(er16k, None, 0.0))
    # measured: 8.4e4 x the healthy line; sidebands 1e-3 of the line (no modulation)
    assert line > 1e3 * healthy
    assert sidebands < 0.01


@pytest.mark.parametrize("clock", [12, 3])
def test_an_unbalance_above_the_load_sweeps_the_defect_once_per_turn(er16k, clock):
    """Unbalance 2 W: the resultant W + U turns through every direction once per shaft turn,
    so the balls over the defect are loaded for part of each turn: BPFO impacts gated at 1x."""
    line, sidebands = _bpfo_lines(_run(er16k, clock, 2.0))
    healthy, _ = _bpfo_lines(_run(er16k, None, 2.0))  # the same unbalance, no defect
    # measured: 12 o'clock 0.83 (140 x healthy), sidebands 0.92 of the line; 3 o'clock 0.90
    # (150 x), 0.80
    assert line > 30 * healthy
    assert sidebands > 0.5


@pytest.mark.parametrize("clock", [12, 3])
def test_an_unbalance_below_the_load_does_not_reach_the_top(er16k, clock):
    """Unbalance 0.5 W: the resultant stays within asin(0.5) = 30 degrees of 6 o'clock, and the
    load zone (under 90 degrees either side of it with clearance) never reaches 3 or 12."""
    run, healthy = _run(er16k, clock, 0.5), _run(er16k, None, 0.5)
    np.testing.assert_array_equal(run.acceleration, healthy.acceleration)


def test_unbalance_fractions_above_one_are_allowed():
    assert check_value("randomize", "unbalance_fraction", [1.5, 3.0]) == (1.5, 3.0)
