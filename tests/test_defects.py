"""Defect geometry and the time-varying displacement it imposes on the balls."""

import math
from dataclasses import replace

import numpy as np
import pytest

from datagen.defects import BallDefect, InnerRaceDefect, OuterRaceDefect
from datagen.integrator import SimulationError, simulate
from datagen.model import (
    A_CAGE,
    A_SHAFT,
    A_SPIN,
    BALL_INDEX,
    INNER_DROP,
    KIND,
    KIND_CODES,
    OUTER_DROP,
    POSITION,
    excitation,
    pack,
    place_elements,
)
from datagen.spec import SimulationSpec


def test_outer_race_drop_follows_the_issue_formula(er16k):
    b, r, ro = 1.2e-3, er16k.ball_radius, er16k.outer_raceway_radius
    expected = r - math.sqrt(r**2 - (b / 2) ** 2) - (ro - math.sqrt(ro**2 - (b / 2) ** 2))
    assert OuterRaceDefect(b, 0.25e-3).max_drop(er16k) == pytest.approx(expected)
    assert expected == pytest.approx(37.8e-6, rel=0.01)  # the paper's spall: ball bridges it
    assert OuterRaceDefect(b, 10e-6).max_drop(er16k) == pytest.approx(10e-6)  # depth caps it


def test_inner_race_is_convex_so_the_ball_sinks_deeper(er16k):
    b, r, ri = 1.2e-3, er16k.ball_radius, er16k.inner_raceway_radius
    expected = r - math.sqrt(r**2 - (b / 2) ** 2) + (ri - math.sqrt(ri**2 - (b / 2) ** 2))
    inner = InnerRaceDefect(b, 0.25e-3).max_drop(er16k)
    assert inner == pytest.approx(expected)
    assert inner > OuterRaceDefect(b, 0.25e-3).max_drop(er16k)


def test_angular_extent_is_the_chord_on_the_raceway(er16k):
    outer = OuterRaceDefect(1.2e-3, 0.25e-3)
    assert 2 * er16k.outer_raceway_radius * math.sin(outer.half_angle(er16k)) == pytest.approx(
        1.2e-3
    )
    pit = BallDefect(1.2e-3)
    assert er16k.ball_diameter * math.sin(pit.half_angle(er16k)) == pytest.approx(1.2e-3)


@pytest.mark.parametrize(
    "defect",
    [OuterRaceDefect(8e-3, 1e-4), InnerRaceDefect(8e-3, 1e-4), BallDefect(8e-3)],
)
def test_defect_wider_than_the_ball_is_rejected(er16k, paper_point, defect):
    with pytest.raises(ValueError, match=f"defects.{defect.kind}.* smaller than the ball diameter"):
        SimulationSpec(er16k, paper_point, [defect])


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: OuterRaceDefect(1e-3, 1e-4, profile="sine"), "rectangular, smoothed"),
        (lambda: InnerRaceDefect(0.0, 1e-4), "defects.inner.width must be > 0 m"),
        (lambda: BallDefect(1e-3, depth=-1e-4), "defects.ball.depth must be > 0 m"),
        (lambda: BallDefect(1e-3, ball=-1), "defects.ball.ball must be an index >= 0"),
        (lambda: OuterRaceDefect(1e-3, 1e-4, angle=math.nan), "angle must be finite"),
    ],
)
def test_a_defect_checks_itself_when_made(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_a_pit_on_a_ball_the_bearing_lacks_is_rejected(er16k, paper_point):
    with pytest.raises(ValueError, match="0..8"):
        SimulationSpec(er16k, paper_point, [BallDefect(1e-3, ball=9)])


def test_the_packed_table_holds_each_defect_in_the_specs_order(er16k, paper_point):
    defects = (BallDefect(1e-3, ball=4), OuterRaceDefect(1e-3, 1e-4), InnerRaceDefect(1e-3, 1e-4))
    _, table = pack(SimulationSpec(er16k, paper_point, defects))
    assert table[:, KIND].tolist() == [KIND_CODES[kind] for kind in ("ball", "outer", "inner")]
    assert table[:, BALL_INDEX].tolist() == [4, -1, -1]  # race spalls sit on no ball
    assert table[:, POSITION].tolist() == [d.angle for d in defects]


@pytest.mark.parametrize(
    "profile, stored", [("rectangular", 1.0), ("smoothed", 0.0), ("restressing", 1.0)]
)
def test_the_table_stores_the_rectangular_drop_onto_each_race(er16k, paper_point, profile, stored):
    pit = BallDefect(1.2e-3, profile=profile)
    outer = OuterRaceDefect(1.2e-3, 0.25e-3, profile=profile)
    inner = InnerRaceDefect(1.2e-3, 0.25e-3, profile=profile)
    _, table = pack(SimulationSpec(er16k, paper_point, (pit, outer, inner)))
    onto_outer = [pit.max_drop(er16k)[0], outer.max_drop(er16k), 0.0]  # a spall: its race only
    onto_inner = [pit.max_drop(er16k)[1], 0.0, inner.max_drop(er16k)]
    np.testing.assert_allclose(table[:, OUTER_DROP], stored * np.array(onto_outer), rtol=1e-12)
    np.testing.assert_allclose(table[:, INNER_DROP], stored * np.array(onto_inner), rtol=1e-12)


def _race_drop_along(er16k, paper_point, defect, offsets, *others):
    """H of ball 0 as it sits at the given angular offsets (rad) from the defect centre, with
    the further race defects `others`."""
    defects = [defect, *others]
    _, table = pack(SimulationSpec(er16k, paper_point, defects))
    angles = np.zeros((3, 2))
    angles[A_SHAFT] = angles[A_SPIN] = (1.0, 0.0)
    n = er16k.n_balls
    pitch = 2 * np.pi * np.arange(n) / n
    cos_b, sin_b, phases = np.zeros(n), np.zeros(n), np.zeros((len(defects), 3))
    drops = []
    for offset in offsets:
        ball_angle = defect.angle + offset
        angles[A_CAGE] = (math.cos(ball_angle), math.sin(ball_angle))
        strikes = np.ones((len(defects), 1))
        place_elements(
            angles, 0.0, table, strikes, np.cos(pitch), np.sin(pitch), cos_b, sin_b, phases
        )
        drops.append(excitation(0, cos_b[0], sin_b[0], table, phases))
    return np.array(drops)


def test_rectangular_profile_is_a_step_over_the_defect(er16k, paper_point):
    defect = OuterRaceDefect(1.2e-3, 0.25e-3)
    half = defect.half_angle(er16k)
    offsets = np.array([-1.01, -0.99, -0.5, 0.0, 0.5, 0.99, 1.01]) * half
    drops = _race_drop_along(er16k, paper_point, defect, offsets)
    expected = defect.max_drop(er16k) * np.array([0, 1, 1, 1, 1, 1, 0])
    np.testing.assert_allclose(drops, expected, rtol=1e-9, atol=1e-15)


def test_smoothed_profile_rises_from_the_edges_to_the_full_drop(er16k, paper_point):
    defect = OuterRaceDefect(1.2e-3, 0.25e-3, profile="smoothed")
    half = defect.half_angle(er16k)
    offsets = np.linspace(-0.999, 0.999, 41) * half
    drops = _race_drop_along(er16k, paper_point, defect, offsets)
    assert drops[20] == pytest.approx(defect.max_drop(er16k), rel=1e-6)
    assert drops[0] < 0.01 * drops[20] and drops[-1] < 0.01 * drops[20]
    assert np.all(np.diff(drops[:21]) > 0) and np.all(np.diff(drops[20:]) < 0)


@pytest.mark.parametrize("make, direction", [(OuterRaceDefect, 1), (InnerRaceDefect, -1)])
def test_restressing_profile_enters_gradually_and_exits_at_once(
    er16k, paper_point, make, direction
):
    """Singh et al. (JSV 2014): the ball de-stresses gradually into a line spall and is
    re-stressed at once at its trailing edge. The ball rolls over an outer-race spall towards
    increasing angle (cage rate), over an inner-race spall towards decreasing angle (cage -
    shaft rate < 0): the gradual side and the step swap between the races."""
    defect = make(1.2e-3, 0.25e-3, 0.3, profile="restressing")
    half = defect.half_angle(er16k)
    in_time = direction * np.linspace(-0.999, 0.999, 41) * half  # the ball's offsets in turn
    drops = _race_drop_along(er16k, paper_point, defect, in_time)
    full = defect.max_drop(er16k)
    smoothed = _race_drop_along(er16k, paper_point, replace(defect, profile="smoothed"), in_time)
    np.testing.assert_array_equal(drops[:20], smoothed[:20])  # the geometric path in
    assert drops[0] < 0.01 * full and np.all(np.diff(drops[:21]) > 0)
    assert drops[20] == pytest.approx(full, rel=1e-6)
    np.testing.assert_array_equal(drops[20:], full)  # the full drop to the trailing edge
    beyond = _race_drop_along(
        er16k, paper_point, defect, direction * np.array([-1.01, 1.01]) * half
    )
    np.testing.assert_array_equal(beyond, 0.0)  # and 0 past it: a step of H_max at the exit


@pytest.mark.parametrize("make", [OuterRaceDefect, InnerRaceDefect])
def test_pits_side_by_side_drop_the_ball_in_turn(er16k, paper_point, make):
    """A race's damage as a row of pits (`beside`): the ball drops into the first over its
    extent, rides the gap between them at full height and drops into the next, each pit by
    its own full drop (no sum where they would overlap: they do not)."""
    first = make(1.2e-3, 0.25e-3, 0.3)
    second = first.beside(0.8e-3, 0.01e-3, 0.5e-3, er16k)  # shallow: its depth limits the drop
    third = second.beside(1.0e-3, 0.25e-3, 0.0, er16k)  # edge to edge with the second
    radius = first.raceway_radius(er16k)
    gap_angle = 2 * math.asin(0.5e-3 / (2 * radius))
    half = [pit.half_angle(er16k) for pit in (first, second, third)]
    assert second.angle - first.angle == pytest.approx(half[0] + gap_angle + half[1], rel=1e-12)
    assert third.angle - second.angle == pytest.approx(half[1] + half[2], rel=1e-12)
    assert (second.width, second.depth, second.profile) == (0.8e-3, 0.01e-3, first.profile)
    centres = [0.0, second.angle - first.angle, third.angle - first.angle]
    offsets = [centres[0], half[0] * 1.01, 0.5 * (half[0] + centres[1] - half[1])]
    offsets += [centres[1], centres[2], centres[2] + half[2] * 1.01]
    drops = _race_drop_along(er16k, paper_point, first, offsets, second, third)
    full = [pit.max_drop(er16k) for pit in (first, second, third)]
    assert full[1] == 0.01e-3  # the depth, below the geometric drop
    np.testing.assert_allclose(drops, [full[0], 0, 0, full[1], full[2], 0], rtol=1e-9, atol=1e-15)
    with pytest.raises(ValueError, match="gap between two pits must be >= 0"):
        first.beside(0.8e-3, 0.1e-3, -1e-4, er16k)


def test_two_spalls_half_a_ball_spacing_apart_strike_at_twice_bpfo(er16k, paper_point):
    """Two equal outer-race spalls pi / Z apart, either side of 6 o'clock: every ball strikes
    both, half a ball-passage period apart, so the impact train runs at 2 BPFO: the odd BPFO
    harmonics cancel and the even ones double (each pit of a cluster strikes on its own)."""
    from datagen.signals import envelope_spectrum, harmonic_amplitudes

    spacing = math.pi / er16k.n_balls
    one = OuterRaceDefect(1.2e-3, 0.25e-3, -math.pi / 2 - spacing / 2)
    radius = one.raceway_radius(er16k)
    gap = 2 * radius * math.sin(spacing / 2 - one.half_angle(er16k))  # the edge-to-edge chord
    two = one.beside(one.width, one.depth, gap, er16k)
    assert two.angle - one.angle == pytest.approx(spacing, rel=1e-12)
    record = {"fs": 25600.0, "duration": 1.0, "settle": 0.2}
    lines = []
    for defects in ([one], [one, two]):
        run = simulate(SimulationSpec(er16k, paper_point, defects, **record))
        freqs, amps = envelope_spectrum(run.acceleration[1], run.fs)
        lines.append(harmonic_amplitudes(freqs, amps, run.frequencies["bpfo"], 4))
    ratio = lines[1] / lines[0]
    # measured: 0.070, 1.80, 0.056, 2.01 (1x .. 4x)
    assert np.all(ratio[[0, 2]] < 0.25)
    assert np.all(ratio[[1, 3]] > 1.5)


def test_a_ball_pit_strikes_twice_per_ball_revolution(er16k, paper_point):
    # One pit, two impact sites: the fault line is at 2 x BSF, not at BSF.
    from datagen.signals import amplitude_at, envelope_spectrum

    run = simulate(SimulationSpec(er16k, paper_point, [BallDefect(1.2e-3)], fs=25600.0))
    freqs, amps = envelope_spectrum(run.acceleration[1], run.fs)
    at_bsf = amplitude_at(freqs, amps, run.frequencies["bsf"])
    at_twice = amplitude_at(freqs, amps, run.frequencies["ball"])
    assert at_twice > 5 * at_bsf


def test_divergence_raises_a_simulation_error_naming_the_parameters(er16k, paper_point):
    with pytest.raises(SimulationError, match="non-finite state.*ER-16K.*1750"):
        simulate(
            SimulationSpec(
                er16k, paper_point, duration=0.05, fs=2000.0, max_step=1e-3, hertz_constant=1e13
            )
        )


@pytest.mark.parametrize("make", [OuterRaceDefect, InnerRaceDefect])
def test_the_restressing_profiles_largest_impact_is_at_the_exit_edge(er16k, paper_point, make):
    """With the gradual entry, the impact is the re-stressing at the trailing edge (Singh et
    al. 2014): every passage's largest acceleration in the load zone falls within 0.1 ms of
    the instant the ball leaves the spall, and the entry, a low-frequency event, holds little
    of the high-frequency (> 4 kHz) ringing the exit impact starts: under 0.3 of it (measured
    0.13-0.23; the profile turned the wrong way round, a step in and the geometric path out,
    0.34-1.07)."""
    from scipy.signal import butter, sosfiltfilt

    from datagen.geometry import kinematic_rates

    defect = make(1.2e-3, 0.25e-3, -math.pi / 2, profile="restressing")
    spec = SimulationSpec(er16k, paper_point, [defect], fs=25600.0, duration=0.3, settle=0.05)
    run = simulate(spec)
    rates = kinematic_rates(er16k, paper_point.rpm)
    turning = 0.0 if make is OuterRaceDefect else rates["shaft"]  # the spall's own rate
    relative = rates["cage"] - turning  # of the balls over the spall: < 0 on the inner race
    half, spacing = defect.half_angle(er16k), 2 * math.pi / er16k.n_balls
    # a ball leaves the spall where its offset from the spall centre reaches +-half, along
    # its motion: cage_angle0 + 2 pi j / Z + relative t - angle = sign(relative) half
    trailing = math.copysign(half, relative) + defect.angle - spec.cage_angle0
    passage = 2 * half / abs(relative)
    exits = (trailing + spacing * np.arange(-200, 200)) / relative
    t = spec.settle + run.time
    exits = exits[(exits > t[0] + 2 * passage) & (exits < t[-1] - 0.003)]
    bottom = np.abs(_wrap(defect.angle + turning * exits + math.pi / 2)) < math.radians(30)
    assert np.count_nonzero(bottom) >= 6
    high = np.abs(
        sosfiltfilt(butter(4, 4000, "highpass", fs=run.fs, output="sos"), run.acceleration[1])
    )
    lags, entries = [], []
    for leave in exits[bottom]:
        window = (t > leave - passage - 0.5e-3) & (t < leave + 3e-3)
        lags.append(t[window][np.argmax(np.abs(run.acceleration[1, window]))] - leave)
        into = (t >= leave - passage) & (t < leave - passage / 2)
        entries.append(high[into].max() / high[(t > leave - 1e-4) & (t < leave + 3e-3)].max())
    assert np.all(np.abs(lags) < 0.1e-3), np.round(np.array(lags) * 1e3, 3)
    assert np.all(np.array(entries) < 0.3), np.round(entries, 3)


def _wrap(angle):
    """Angle(s) to [-pi, pi), rad."""
    return (angle + np.pi) % (2 * np.pi) - np.pi
