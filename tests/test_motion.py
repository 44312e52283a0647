"""Rotation over time (datagen/motion.py) and shaft-rate forces: exact angle tracks, bounded cage
slip, speed fluctuation, intermittent ball-pit contact, and unbalance / misalignment modulating
the contact forces, each seen where a diagnostician sees it: in the envelope spectrum."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import find_peaks
from scipy.special import jv

from datagen.defects import OuterRaceDefect
from datagen.geometry import (
    bsf,
    cage_frequency,
    characteristic_frequencies,
    kinematic_rates,
    rpm_to_hz,
)
from datagen.integrator import simulate
from datagen.model import A_CAGE, A_SHAFT, A_SPIN, pack, race_passage
from datagen.motion import Motion, angle_track, drawn_motion, ornstein_uhlenbeck, strike_table
from datagen.signals import (
    amplitude_at,
    amplitude_spectrum,
    envelope,
    envelope_spectrum,
    line_prominence,
)
from datagen.spec import SimulationSpec

from .conftest import FAULT_CASES, PAPER_BALL

FS = 25600.0
RUN = {"duration": 2.0, "settle": 0.2, "fs": FS}  # 0.5 Hz envelope resolution
SPAN = 2.5  # s of motion series: settle + duration + the filter tail, with margin
HARMONICS = (1, 2, 3, 4, 5)


def _simulate(er16k, paper_point, defects, motion=None, **forces):
    """A run of RUN, with `forces` (unbalance, misalignment, N) added to the operating point."""
    operating = dataclasses.replace(paper_point, **forces)
    return simulate(SimulationSpec(er16k, operating, defects, **RUN), motion)


def _spectrum(run):
    return envelope_spectrum(run.acceleration[1], FS)


def _line(freqs, amps, frequency):
    """Amplitude in the bin nearest to `frequency`."""
    return amplitude_at(freqs, amps, frequency, freqs[1] / 2)


def _concentration(freqs, amps, frequency):
    """Share of the envelope-spectrum power within 10 Hz of `frequency` that lies in the line's
    Hann main lobe (+-2 bins): about 1 for a sharp line, small for a hump."""
    distance = np.abs(freqs - frequency)
    power = amps**2
    return power[distance <= 2 * freqs[1]].sum() / power[distance <= 10.0].sum()


@pytest.fixture(scope="module")
def outer_steady(er16k, paper_point):
    run = _simulate(er16k, paper_point, FAULT_CASES["outer"])
    return run, *_spectrum(run)


# --- 1. The angle track -------------------------------------------------------------------

# A 1.5 s track on a 1 ms grid that ends exactly with it: N_STEPS * DT rounds to 1.5 + 2e-16 s,
# which a coverage check without tolerance rejects.
DT, N_STEPS, STEP = 1e-5, 150_000, 1e-3
GRID = np.arange(round(N_STEPS * DT / STEP) + 1) * STEP
TIMES = np.arange(2 * N_STEPS + 1) * DT / 2


@pytest.fixture(scope="module")
def params(er16k, paper_point):
    return pack(SimulationSpec(er16k, paper_point, cage_angle0=0.7))[0]


@pytest.fixture(scope="module")
def rates(er16k, paper_point):
    return kinematic_rates(er16k, paper_point.rpm)


def _analytic(rates, shaft):
    """Cage, shaft and spin angles for the shaft angle `shaft` under pure rolling."""
    ratio = shaft / rates["shaft"]
    return np.stack([0.7 + rates["cage"] * ratio, shaft, rates["spin"] * ratio], axis=1)


def test_steady_track_is_the_analytic_angles(params, rates):
    track = angle_track(params, DT, N_STEPS)
    expected = _analytic(rates, rates["shaft"] * TIMES)
    # measured: 4e-12 of the final angles (rounding of the running sum)
    np.testing.assert_allclose(track, expected, rtol=0, atol=1e-10 * expected.max())


def test_constant_speed_ratio_scales_every_angle(params):
    steady = angle_track(params, DT, N_STEPS)
    track = angle_track(params, DT, N_STEPS, Motion(STEP, np.full(GRID.size, 1.01)))
    scaled = steady.copy()
    scaled[:, A_CAGE] = 0.7 + 1.01 * (steady[:, A_CAGE] - 0.7)
    scaled[:, 1:] *= 1.01
    np.testing.assert_allclose(track, scaled, rtol=0, atol=1e-10 * scaled.max())


def test_sinusoidal_speed_integrates_to_the_analytic_phase(params, rates):
    amplitude, rate, phase = 0.003, 2 * math.pi * 3.0, 0.4
    ratio = 1 + amplitude * np.sin(rate * GRID + phase)
    track = angle_track(params, DT, N_STEPS, Motion(STEP, ratio))
    w = rates["shaft"]
    shaft = w * (TIMES - amplitude / rate * (np.cos(rate * TIMES + phase) - math.cos(phase)))
    # The speed is linear between grid points: the shaft-angle error of the interpolant is
    # bounded by step^2 / 6 * max|d(speed)/dt| = 1.73e-6 rad (measured 1.66e-6); cage and spin
    # follow the shaft through the pure-rolling ratios.
    bound = STEP**2 / 6 * w * amplitude * rate
    assert np.abs(track[:, A_SHAFT] - shaft).max() < 1.1 * bound
    np.testing.assert_allclose(track, _analytic(rates, track[:, A_SHAFT]), rtol=1e-13, atol=0)


def test_cage_offset_moves_only_the_cage(params):
    steady = angle_track(params, DT, N_STEPS)
    offset = 0.01 * np.sin(20.0 * GRID)
    track = angle_track(params, DT, N_STEPS, Motion(STEP, cage_offset=offset))
    np.testing.assert_array_equal(track[:, [A_SHAFT, A_SPIN]], steady[:, [A_SHAFT, A_SPIN]])
    np.testing.assert_allclose(
        track[:, A_CAGE] - steady[:, A_CAGE], np.interp(TIMES, GRID, offset), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize(
    "motion, message",
    [
        (Motion(STEP, np.ones(GRID.size - 1)), "needs 1501 points, got shape \\(1500,\\)"),
        (Motion(STEP, cage_offset=np.zeros((GRID.size, 2))), "cage_offset must cover"),
        (Motion(0.0, np.ones(GRID.size)), "step must be a finite number > 0"),
        (Motion(math.nan, np.ones(GRID.size)), "step must be a finite number > 0"),
        (Motion(STEP, np.r_[np.ones(GRID.size - 1), 0.0]), "speed_ratio must be finite and > 0"),
        (Motion(STEP, cage_offset=np.r_[np.nan, np.zeros(GRID.size)]), "must be finite"),
    ],
)
def test_unusable_series_are_rejected(params, motion, message):
    with pytest.raises(ValueError, match=message):
        angle_track(params, DT, N_STEPS, motion)


def test_short_strike_pattern_is_rejected(er16k, paper_point, params):
    track = angle_track(params, DT, N_STEPS)
    needed = math.floor((track[-1, A_SPIN] + math.pi / 2) / (2 * math.pi)) + 1
    _, table = pack(SimulationSpec(er16k, paper_point, [PAPER_BALL]))
    assert strike_table(table, track, np.ones((needed, 2))).shape == (1, 2 * needed)
    for short in (np.ones((needed - 1, 2)), np.ones(needed)):
        with pytest.raises(ValueError, match=rf"needs \[{needed}, 2\]"):
            strike_table(table, track, short)


# --- 2. Cage slip stays bounded -------------------------------------------------------------

SLIP = 0.02  # std of the cage jitter in ball-passage periods: the generator's upper bound


def test_bounded_slip_keeps_sharp_lines_that_a_random_walk_smears(er16k, paper_point, outer_steady):
    """The generator's jitter (an OU process correlated over one ball passage, on a grid of 1/16
    of it) against the random walk driven by the very same innovations (the OU with no
    mean reversion). Over 2 s the walk drifts by about 2.5 rad of BPFO phase (std), and the
    higher harmonics, whose phase wanders k times faster, turn into humps; the bounded jitter
    only takes exp(-(2 pi k SLIP)^2 / 2) off each line (0.93 at 3x)."""
    _, freqs, steady = outer_steady
    bpfo = outer_steady[0].frequencies["bpfo"]
    passage = 1 / (er16k.n_balls * cage_frequency(er16k, rpm_to_hz(paper_point.rpm)))
    step = passage / 16
    sigma = SLIP * 2 * math.pi / er16k.n_balls
    jitter = ornstein_uhlenbeck(np.random.default_rng(0), round(SPAN / step), step, sigma, passage)
    innovations = jitter - math.exp(-step / passage) * np.r_[0.0, jitter[:-1]]
    walk = np.cumsum(innovations)

    def measure(offset):
        run = _simulate(er16k, paper_point, FAULT_CASES["outer"], motion=Motion(step, None, offset))
        f, a = _spectrum(run)
        amplitude = [_line(f, a, k * bpfo) / _line(freqs, steady, k * bpfo) for k in HARMONICS]
        shape = [_concentration(f, a, k * bpfo) for k in HARMONICS]
        return np.array(amplitude), np.array(shape), line_prominence(f, a, bpfo)

    bounded, bounded_shape, prominence = measure(jitter)
    drifting, drifting_shape, _ = measure(walk)
    # Ranges over seeds 0-7 (this test uses seed 0): bounded amplitudes 0.79-0.99 of the
    # no-slip lines and concentration 0.82-0.99 at every harmonic (no-slip: 0.999), 3x-5x
    # means >= 0.86 and 0.89, against 0.12-0.51 and 0.10-0.42 for the walk.
    assert np.all(bounded > 0.7)
    assert np.all(bounded_shape > 0.75)
    assert drifting[2:].mean() < 0.6 < bounded[2:].mean()
    assert drifting_shape[2:].mean() < 0.5 < bounded_shape[2:].mean()
    # The jitter raises the floor around the line from the numerical floor of the exactly
    # periodic no-slip run (prominence 7000) to a physical one; the line still stands two
    # decades above it (measured 102-124).
    assert prominence > 50


# --- 3. Speed fluctuation -----------------------------------------------------------------


def test_speed_fluctuation_keeps_the_line_and_adds_fm_sidebands(er16k, paper_point, outer_steady):
    """A 0.3 % sine at 2 Hz frequency-modulates the k-th BPFO harmonic with index
    beta = 0.003 k BPFO / 2 Hz: the line stays put, shrinks to J0(beta) and grows sidebands at
    +-2 Hz of J1(beta) / J0(beta) of it."""
    amplitude, modulation = 0.003, 2.0
    _, freqs, steady = outer_steady
    bpfo = outer_steady[0].frequencies["bpfo"]
    step = 1 / modulation / 64
    grid = np.arange(round(SPAN / step)) * step
    ratio = 1 + amplitude * np.sin(2 * math.pi * modulation * grid + 1.0)
    run = _simulate(er16k, paper_point, FAULT_CASES["outer"], motion=Motion(step, ratio))
    _, fluctuating = _spectrum(run)
    for k in HARMONICS:
        near = np.abs(freqs - k * bpfo) < 0.25 * bpfo
        peak = freqs[near][fluctuating[near].argmax()]
        assert peak == freqs[near][steady[near].argmax()]
        assert abs(peak - k * bpfo) <= freqs[1]
        beta = amplitude * k * bpfo / modulation
        line, steady_line = _line(freqs, fluctuating, k * bpfo), _line(freqs, steady, k * bpfo)
        sidebands = [_line(freqs, fluctuating, k * bpfo + s * modulation) for s in (-1, 1)]
        steady_sidebands = [_line(freqs, steady, k * bpfo + s * modulation) for s in (-1, 1)]
        # measured: line / steady within 0.05 % of J0(beta) (0.99 at 1x, 0.85 at 5x); sideband
        # ratios within 5 % of J1/J0 (0.078 at 1x .. 0.42 at 5x); steady: < 0.008, at most
        # 0.1 of the modulated ones
        assert line / steady_line == pytest.approx(jv(0, beta), rel=0.01)
        np.testing.assert_allclose(np.array(sidebands) / line, jv(1, beta) / jv(0, beta), rtol=0.15)
        assert max(steady_sidebands) / steady_line < 0.2 * min(sidebands) / line


# --- 4. Intermittent ball-pit contact -----------------------------------------------------


def _revolutions(er16k, paper_point):
    """Ball revolutions in a run of RUN with margin (the strike table rejects fewer)."""
    return int(bsf(er16k, rpm_to_hz(paper_point.rpm)) * SPAN)


def _both_races(pattern):
    """A per-revolution strike pattern [n] as the same share on both races, [n, 2]."""
    return np.repeat(np.asarray(pattern, dtype=float)[:, None], 2, axis=1)


def _pit_impacts(run, threshold=0.3):
    """The envelope peaks of a ball-pit run above `threshold` x the largest: (their revolution
    of the pit, counted from pit angle -pi/2; pit angle within it, rad, in [-pi/2, 3 pi/2))."""
    env = envelope(run.acceleration[1], FS)
    impacts, _ = find_peaks(env, height=threshold * env.max(), distance=round(0.002 * FS))
    spin = PAPER_BALL.angle + 2 * math.pi * run.frequencies["bsf"] * (impacts / FS + RUN["settle"])
    revolution = np.floor((spin + math.pi / 2) / (2 * math.pi)).astype(int)
    return revolution, spin - 2 * math.pi * revolution


def test_strike_probability_scales_the_ball_line(er16k, paper_point):
    ball = FAULT_CASES["ball"]
    n = _revolutions(er16k, paper_point)
    steady = _simulate(er16k, paper_point, ball)
    lines = steady.frequencies
    always = _simulate(er16k, paper_point, ball, motion=Motion(ball_strikes=np.ones((n, 2))))
    never = _simulate(er16k, paper_point, ball, motion=Motion(ball_strikes=np.zeros((n, 2))))
    healthy = _simulate(er16k, paper_point, ())
    pattern = _both_races(np.random.default_rng(0).random(n) < 0.5)
    half = _simulate(er16k, paper_point, ball, motion=Motion(ball_strikes=pattern))
    # Equal to rounding: a steady run turns its angles by constant rotations, a run with a
    # strike pattern by the increments of its angle track (measured: 1.5e-9 of the record's
    # peak for the ball, 2e-8 for the pit that never strikes against the healthy bearing).
    for run, reference in ((always, steady), (never, healthy)):
        scale = np.abs(reference.acceleration).max()
        np.testing.assert_allclose(run.acceleration, reference.acceleration, atol=1e-6 * scale)
    full_line = _line(*_spectrum(steady), lines["ball"])
    half_line = _line(*_spectrum(half), lines["ball"])
    healthy_line = _line(*_spectrum(healthy), lines["ball"])
    # measured, seeds 0-4: half / full = 0.34-0.62; healthy / full = 2e-8
    assert 0.2 * full_line < half_line < 0.8 * full_line
    assert healthy_line < 1e-3 * half_line


@pytest.mark.parametrize("kept", [0, 1])
def test_one_revolution_holds_both_race_strikes(er16k, paper_point, kept):
    """With every other revolution kept, the impacts (envelope peaks) fall at the outer-race
    (pit angle 0) and inner-race (pi) strikes of the kept revolutions only, revolutions being
    counted from pit angle -pi/2 so that each holds one strike on each race."""
    n = _revolutions(er16k, paper_point)
    pattern = (np.arange(n) % 2 == kept).astype(float)
    motion = Motion(ball_strikes=_both_races(pattern))
    revolution, within = _pit_impacts(_simulate(er16k, paper_point, FAULT_CASES["ball"], motion))
    outer = np.abs(within) < 0.3
    inner = np.abs(within - math.pi) < 0.3
    # measured: 19-27 impacts, 9-14 on each race, all 0.16-0.18 rad past the pit centre (as the
    # pit leaves the race), none elsewhere
    assert np.all(pattern[revolution] == 1)
    assert np.all(outer | inner)
    assert outer.sum() >= 5 and inner.sum() >= 5


@pytest.mark.parametrize("race", [0, 1])
def test_a_pass_strikes_only_the_race_its_share_is_given_for(er16k, paper_point, race):
    """Each revolution's pass over the outer race (column 0) and over the inner race (column 1)
    has its own share: with the other race's share 0, every impact is on this race."""
    pattern = np.zeros((_revolutions(er16k, paper_point), 2))
    pattern[:, race] = 1.0
    run = _simulate(er16k, paper_point, FAULT_CASES["ball"], Motion(ball_strikes=pattern))
    _, within = _pit_impacts(run, threshold=0.05)
    struck, spared = (0.0, math.pi) if race == 0 else (math.pi, 0.0)
    # measured: 32 (outer) and 35 (inner) impacts down to 5 % of the largest within 0.3 rad
    # of the struck race's contact, none of the spared one's (the other peaks, 1.2-1.9 rad
    # after a strike, are its ringing)
    assert np.sum(np.abs(within - struck) < 0.3) >= 15
    assert not np.any(np.abs(within - spared) < 0.3)


def test_independent_strikes_draw_each_race_on_its_own(er16k):
    """With independent races, outer only, inner only, both and neither each make p (1 - p),
    (1 - p) p, p^2 and (1 - p)^2 of the revolutions, with different shares on the two races;
    drawn together, the two races share every draw."""
    p = 0.5
    strikes = _drawn(er16k, strike_probability=p, strike_races="independent").ball_strikes
    hit = strikes > 0
    counts = [np.mean(hit[:, 0] & ~hit[:, 1]), np.mean(~hit[:, 0] & hit[:, 1])]
    counts += [np.mean(hit[:, 0] & hit[:, 1]), np.mean(~hit[:, 0] & ~hit[:, 1])]
    # about 150 revolutions: each share 0.25 with a standard error of 0.035
    np.testing.assert_allclose(counts, [p * (1 - p), (1 - p) * p, p * p, (1 - p) ** 2], atol=0.12)
    shared = _drawn(er16k, strike_races="independent", strike_share=(0.2, 0.6)).ball_strikes
    both = np.all(shared > 0, axis=1)
    assert np.all((shared[shared > 0] >= 0.2) & (shared[shared > 0] <= 0.6))
    assert np.all(shared[both, 0] != shared[both, 1])
    together = _drawn(er16k, strike_share=(0.2, 0.6)).ball_strikes
    np.testing.assert_array_equal(together[:, 0], together[:, 1])


@pytest.mark.parametrize("races", [None, "independent"])
def test_a_pit_strikes_only_in_the_load_zone(er16k, paper_point, races):
    """The kernel loads (and so lets strike) only the balls the shaft presses on: the faulty
    ball's impacts fall in the load zone, once per cage turn, so the envelope spectrum holds
    2 BSF with sidebands at +/- FTF (Randall & Antoni, MSSP 25 (2011) 485, sec. 2.1), also
    where the spin axis wanders and each pass strikes at random."""
    motion = None
    if races is not None:
        draws = dict(fluctuation=0.0, fluctuation_frequency=1.0, fluctuation_phase=0.0, slip=0.0)
        motion = drawn_motion(er16k, paper_point.rpm, SPAN - 1.0, 0, fluctuation_kind="none",
                              slip_correlation=1.0, strike_probability=0.6,
                              strike_share=(0.5, 1.0), strike_races=races,
                              race_strike_share=(1.0, 1.0), race_defects=0, **draws)  # fmt: skip
    run = _simulate(er16k, paper_point, FAULT_CASES["ball"], motion)
    env = envelope(run.acceleration[1], FS)
    impacts, _ = find_peaks(env, height=0.1 * env.max(), distance=round(0.002 * FS))
    cage = 2 * math.pi * run.frequencies["ftf"] * (impacts / FS + RUN["settle"])
    from_bottom = np.abs(np.angle(np.exp(1j * (cage + math.pi / 2))))  # ball 0, cage angle 0
    # measured: 90 (steady) and 52 impacts down to 10 % of the largest, all within 42 degrees
    # of 6 o'clock
    assert impacts.size >= 30
    assert np.all(from_bottom < math.radians(60))
    freqs, amps = envelope_spectrum(run.acceleration[1], FS)
    lines = run.frequencies
    prominence = [
        line_prominence(freqs, amps, lines["ball"] + s * lines["ftf"]) for s in (-1, 0, 1)
    ]
    # measured: steady, 2 BSF and its sidebands 106-112 x their floor; random passes 4.9-13
    # (drawing seeds 0-7; this test uses seed 0: 6.4-7.1)
    assert min(prominence) > (30 if races is None else 3)


# --- 5. Race defects' strike shares per passage ---------------------------------------------


@pytest.mark.parametrize("kind", ["outer", "inner"])
def test_race_passages_count_every_balls_passage(er16k, paper_point, kind):
    """model.race_passage counts the passages of any ball over a race defect, from 0 at
    t = 0, one a ball spacing of relative angle: BPFO (BPFI) of them a second, each change
    halfway between two balls, where no ball is over the defect."""
    defect = dataclasses.replace(FAULT_CASES[kind][0], angle=0.4)
    spec = SimulationSpec(er16k, paper_point, [defect], cage_angle0=0.7)
    p, table = pack(spec)
    dt, n_steps = 1e-5, 100_000  # 1 s
    track = angle_track(p, dt, n_steps)
    passages = np.array([race_passage(table, 0, spin) for spin in track[:, A_SPIN]])
    assert passages[0] == 0 and set(np.diff(passages)) == {0, 1}
    frequencies = characteristic_frequencies(er16k, rpm_to_hz(paper_point.rpm))
    rate = frequencies["bpfo" if kind == "outer" else "bpfi"]
    assert abs(passages[-1] - rate * n_steps * dt) <= 1
    changes = np.flatnonzero(np.diff(passages)) + 1
    defect_angle = defect.angle + track[changes, A_SHAFT] * (kind == "inner")
    balls = track[changes, A_CAGE, None] + 2 * np.pi * np.arange(er16k.n_balls) / er16k.n_balls
    nearest = np.abs(np.angle(np.exp(1j * (balls - defect_angle[:, None])))).min(axis=1)
    np.testing.assert_allclose(nearest, np.pi / er16k.n_balls, atol=1e-3)


def _race_drawn(er16k, share):
    """Motion with the race shares `share` for one race defect, steady otherwise (no slip)."""
    return drawn_motion(er16k, 1750.0, SPAN - 1.0, 3, fluctuation_kind="none", fluctuation=0.0,
                        fluctuation_frequency=1.0, fluctuation_phase=0.0, slip=0.0,
                        slip_correlation=1.0, strike_probability=1.0, strike_share=(1.0, 1.0),
                        strike_races="together", race_strike_share=share,
                        race_defects=1)  # fmt: skip


def test_a_race_defect_strikes_with_a_share_drawn_anew_every_passage(er16k, paper_point):
    """Impact amplitudes of a spall scatter from passage to passage (Buzzoni et al. 2020, Niu
    et al. 2015): with shares drawn from [0.5, 1] the largest acceleration of each BPFO
    period follows the passage's share and scatters with a coefficient of variation over 0.1
    (measured 0.17, against 0.04 at full drops); the BPFO line stays. Shares of [1, 1] give the
    records of full drops to the bit, and a spall the ball drops into deeper than its contact
    deflection (a few um) unloads the ball at any share of the drawn ones: the paper's
    1.2 mm spall (38 um) gives the same record to the bit, only shallow drops spread."""
    small = OuterRaceDefect(0.25e-3, 0.25e-3)  # H_max 1.6 um, below the deflection
    full, spread = _race_drawn(er16k, (1.0, 1.0)), _race_drawn(er16k, (0.5, 1.0))
    np.testing.assert_array_equal(full.race_strikes, 1.0)
    assert full.race_strikes.shape[1] == 1 and spread.race_strikes.shape == full.race_strikes.shape
    assert 0.5 <= spread.race_strikes.min() and spread.race_strikes.max() <= 1.0
    assert np.std(spread.race_strikes) == pytest.approx(0.5 / math.sqrt(12), rel=0.1)
    for name in ("cage_offset", "ball_strikes"):  # drawn after everything else
        np.testing.assert_array_equal(getattr(spread, name), getattr(full, name))
    unshared = dataclasses.replace(full, race_strikes=None)
    runs = {
        "full": _simulate(er16k, paper_point, [small], full),
        "spread": _simulate(er16k, paper_point, [small], spread),
        "none": _simulate(er16k, paper_point, [small], unshared),
    }
    np.testing.assert_array_equal(runs["full"].acceleration, runs["none"].acceleration)
    rates = kinematic_rates(er16k, paper_point.rpm)
    period = 1 / runs["full"].frequencies["bpfo"]
    # passage n: a ball over the spall centre, cage angle (theta_0 = 0) - angle = (n + n0) 2 pi / Z
    spacing = 2 * np.pi / er16k.n_balls
    first = math.floor(-small.angle / spacing + 0.5)
    n = np.arange(400)
    centres = ((n + first) * spacing + small.angle) / rates["cage"]
    t = RUN["settle"] + np.arange(runs["full"].acceleration.shape[1]) / FS
    inside = (centres - 0.3 * period > t[0]) & (centres + 0.6 * period < t[-1])
    variation, lines = {}, {}
    for name in ("full", "spread"):
        a = runs[name].acceleration[1]
        peaks = np.array(
            [
                np.abs(a[(t > c - 0.3 * period) & (t < c + 0.6 * period)]).max()
                for c in centres[inside]
            ]
        )
        variation[name] = peaks.std() / peaks.mean()
        freqs, amps = envelope_spectrum(a, FS)
        lines[name] = (_line(freqs, amps, 1 / period), line_prominence(freqs, amps, 1 / period))
        if name == "spread":
            assert np.corrcoef(peaks, spread.race_strikes[n[inside], 0])[0, 1] > 0.9
    assert variation["spread"] > 0.1 > 2 * variation["full"], variation
    assert lines["spread"][0] > 0.6 * lines["full"][0] and lines["spread"][1] > 10, lines
    deep = [_simulate(er16k, paper_point, FAULT_CASES["outer"], m) for m in (full, spread)]
    np.testing.assert_array_equal(deep[0].acceleration, deep[1].acceleration)


# --- 6. Shaft-rate forces -----------------------------------------------------------------


def _shaft_orders(freqs, amps, lines):
    """Envelope lines at 1x and 2x shaft speed and the mean BPFO +- 1x, +- 2x sidebands, each
    relative to the BPFO line."""
    bpfo, shaft = lines["bpfo"], lines["shaft"]
    line = _line(freqs, amps, bpfo)
    orders = {}
    for k in (1, 2):
        orders[k] = _line(freqs, amps, k * shaft) / line
        orders[k, "sidebands"] = (
            np.mean([_line(freqs, amps, bpfo + s * k * shaft) for s in (-1, 1)]) / line
        )
    return orders


def _shaft_sine(run, order):
    """The sinusoid at `order` x shaft speed that the shaft-rate force puts in the run's
    spectrum: added to a steady run, it gives the same line without modulating the impacts."""
    shaft = order * run.frequencies["shaft"]
    freqs, amps = amplitude_spectrum(run.acceleration[1], FS)
    return _line(freqs, amps, shaft) * np.sin(2 * math.pi * shaft * run.time)


def test_unbalance_modulates_the_contact_forces_at_shaft_rate(er16k, paper_point, outer_steady):
    steady_run, freqs, steady = outer_steady
    lines = steady_run.frequencies
    load = paper_point.load
    runs = {
        u: _simulate(er16k, paper_point, FAULT_CASES["outer"], unbalance=u * load)
        for u in (0.1, 0.2)
    }
    orders = {u: _shaft_orders(*_spectrum(run), lines) for u, run in runs.items()}
    plain = _shaft_orders(freqs, steady, lines)
    added = steady_run.acceleration[1] + _shaft_sine(runs[0.2], 1)
    additive = _shaft_orders(*envelope_spectrum(added, FS), lines)
    # measured (x the BPFO line): steady 1x 1.6e-4, sidebands 3.1e-4; unbalance 0.1 W: 0.052,
    # 0.034; 0.2 W: 0.113, 0.068; the added sine: 5.1e-4, 4.6e-4
    for quiet in (plain, additive):
        assert quiet[1] < 2e-3 and quiet[1, "sidebands"] < 2e-3
    assert orders[0.1][1] > 0.02 and orders[0.1][1, "sidebands"] > 0.015
    for key in (1, (1, "sidebands")):
        assert orders[0.2][key] / orders[0.1][key] == pytest.approx(2.0, rel=0.2)


def test_misalignment_adds_twice_shaft_order(er16k, paper_point, outer_steady):
    steady_run, freqs, steady = outer_steady
    lines = steady_run.frequencies
    run = _simulate(er16k, paper_point, FAULT_CASES["outer"], misalignment=0.1 * paper_point.load)
    orders = _shaft_orders(*_spectrum(run), lines)
    added = steady_run.acceleration[1] + _shaft_sine(run, 2)
    additive = _shaft_orders(*envelope_spectrum(added, FS), lines)
    plain = _shaft_orders(freqs, steady, lines)
    # measured (x the BPFO line): 2x 0.055, BPFO +- 2x 0.036, 1x and BPFO +- 1x 6e-5 and 3.4e-4
    # (steady: 1.1e-4, 4.8e-5 at 2x); the added 2x sine: 1.5e-3, 8.7e-4
    assert orders[2] > 0.02 and orders[2, "sidebands"] > 0.015
    assert additive[2] < 5e-3 and additive[2, "sidebands"] < 5e-3
    assert plain[2] < 2e-3 and plain[2, "sidebands"] < 2e-3
    assert orders[1] < 2e-3 and orders[1, "sidebands"] < 2e-3


# --- 7. The Ornstein-Uhlenbeck jitter ------------------------------------------------------


def test_ornstein_uhlenbeck_has_the_stationary_statistics():
    sigma, step, correlation = 0.05, 1 / 16, 1.0
    x = ornstein_uhlenbeck(np.random.default_rng(1), 200_000, step, sigma, correlation)

    def autocorrelation(lag):
        return np.corrcoef(x[:-lag], x[lag:])[0, 1]

    # sampling errors (AR(1), phi = 0.939, N = 2e5): std 0.6 %, lag 1 8e-4, lag 16 7e-3
    assert x.std() == pytest.approx(sigma, rel=0.03)
    assert autocorrelation(1) == pytest.approx(math.exp(-step / correlation), abs=0.004)
    assert autocorrelation(16) == pytest.approx(math.exp(-1), abs=0.03)
    # stationary from the first point: an ensemble has std sigma at the start and the end
    rng = np.random.default_rng(2)
    ensemble = np.array(
        [ornstein_uhlenbeck(rng, 32, step, sigma, correlation) for _ in range(4000)]
    )
    np.testing.assert_allclose(ensemble[:, [0, -1]].std(axis=0), sigma, rtol=0.06)  # se 1.1 %
    assert np.abs(ensemble[:, [0, -1]].mean(axis=0)).max() < 4 * sigma / math.sqrt(4000)


def test_ornstein_uhlenbeck_without_slip_is_zero():
    x = ornstein_uhlenbeck(np.random.default_rng(0), 100, 0.01, 0.0, 1.0)
    np.testing.assert_array_equal(x, np.zeros(100))


def _drawn(er16k, **changes):
    values = dict(
        fluctuation_kind="sine",
        fluctuation=0.01,
        fluctuation_frequency=2.0,
        fluctuation_phase=0.0,
        slip=0.02,
        slip_correlation=1.0,
        strike_probability=0.5,
        strike_share=(1.0, 1.0),
        strike_races="together",
        race_strike_share=(1.0, 1.0),
        race_defects=1,
    )
    return drawn_motion(er16k, 1750.0, 1.0, 7, **(values | changes))


def test_drawn_motion_reaches_past_the_run_and_draws_what_its_ranges_say(er16k):
    motion = _drawn(er16k)
    assert motion.step * motion.cage_offset.size > 2.0  # the run (1 s) and 1 s beyond
    assert np.ptp(motion.speed_ratio) == pytest.approx(0.02, rel=1e-3)  # a 1 % sine
    passage = 2 * math.pi / er16k.n_balls  # the jitter's std: slip x a ball passage
    assert np.std(motion.cage_offset) == pytest.approx(0.02 * passage, rel=0.3)
    assert set(np.unique(motion.ball_strikes)) == {0.0, 1.0}  # full strikes or misses
    assert abs(np.mean(motion.ball_strikes) - 0.5) < 0.1
    shares = _drawn(er16k, strike_share=(0.2, 0.6), strike_probability=1.0).ball_strikes
    assert 0.2 <= shares.min() and shares.max() <= 0.6
    assert _drawn(er16k, fluctuation_kind="none").speed_ratio is None
    walk = _drawn(er16k, fluctuation_kind="random_walk").speed_ratio
    assert np.all(walk > 0.9) and np.all(walk < 1.1)  # bounded: mean-reverting
    same = _drawn(er16k)
    assert np.array_equal(same.cage_offset, motion.cage_offset)  # a function of its seed
