"""The numba RK4 path against the independent scipy reference (datagen.reference): same rms,
same envelope-spectrum fault lines and same waveform for every fault type, and a comparison
sharp enough to reject a too-coarse step or a misplaced defect."""

import dataclasses
import math
from functools import cache

import numpy as np
import pytest

from datagen.defects import BallDefect
from datagen.geometry import bearing
from datagen.integrator import simulate
from datagen.model import P_W_SPIN, Scratch, exact_angles, excitation, pack, place_elements
from datagen.reference import ReferenceModel, simulate_reference
from datagen.signals import envelope_spectrum, harmonic_amplitudes
from datagen.spec import DEFAULT_MAX_STEP, OperatingPoint, SimulationSpec, SystemParameters

from .conftest import FAULT_CASES, PAPER_BALL, PAPER_INNER, PAPER_OUTER

# 0.2 s: 5 Hz envelope resolution, so the 1x-3x lines (104-475 Hz) and the cage sidebands
# (+-11.6 Hz) of the ball line fall in separate bins; the pitted ball crosses the load zone
# twice. The reference takes 10-30 s of wall time per simulated second.
RUN = {"duration": 0.2, "settle": 0.01, "fs": 25600.0}
LINES = {
    "healthy": ("bpfo",),
    "outer": ("bpfo",),
    "inner": ("bpfi",),
    "ball": ("ball",),
    "compound": ("ball", "bpfo"),
}
RMS_TOLERANCE = 0.01
LINE_TOLERANCE = 0.03
# rms(numba - reference) / rms(reference): ~1 % at the default step (the rectangular profile's
# jumps fall between RK4 stages), ~10 % at one step per output sample.
WAVEFORM_TOLERANCE = 0.025
COARSE_STEP = 1 / RUN["fs"]


def _paper_case(defects, **options):
    """The spec of the reference paper's case with `defects`, RUN and the spec fields
    `options`."""
    operating = OperatingPoint(rpm=1750, load=50)
    return SimulationSpec(bearing("ER-16K"), operating, defects, **{**RUN, **options})


@cache
def _reference(fault):
    return simulate_reference(_paper_case(FAULT_CASES[fault]))


def _numba(defects, **options):
    return simulate(_paper_case(defects, **options))


def _rms(x):
    return np.sqrt(np.mean(x**2, axis=-1))


def _fault_lines(run, names):
    """Envelope-spectrum amplitudes of the vertical channel at 1x-3x each named line."""
    freqs, amps = envelope_spectrum(run.acceleration[1], run.fs)
    lines = [harmonic_amplitudes(freqs, amps, run.frequencies[name]) for name in names]
    return np.concatenate([np.empty(0), *lines])


def _discrepancy(run, reference, names):
    """Relative errors of `run` against `reference`: rms per channel, fault lines, waveform."""
    return {
        "rms": np.abs(_rms(run.acceleration) / _rms(reference.acceleration) - 1),
        "lines": np.abs(_fault_lines(run, names) / _fault_lines(reference, names) - 1),
        "waveform": _rms(run.acceleration - reference.acceleration) / _rms(reference.acceleration),
    }


@pytest.mark.slow
@pytest.mark.parametrize("fault", list(FAULT_CASES))
def test_rk4_matches_the_reference(fault):
    reference = _reference(fault)
    run = _numba(FAULT_CASES[fault])
    assert run.dt == reference.dt
    np.testing.assert_array_equal(run.static_state, reference.static_state)
    error = _discrepancy(run, reference, LINES[fault])
    assert error["rms"].max() < RMS_TOLERANCE, error
    assert error["lines"].max() < LINE_TOLERANCE, error
    assert error["waveform"].max() < WAVEFORM_TOLERANCE, error


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["outer", "inner", "ball", "compound"])
def test_comparison_rejects_a_too_coarse_step(fault):
    run = _numba(FAULT_CASES[fault], max_step=COARSE_STEP)
    assert run.dt > 3 * DEFAULT_MAX_STEP
    error = _discrepancy(run, _reference(fault), LINES[fault])
    assert error["waveform"].min() > 2 * WAVEFORM_TOLERANCE, error


@pytest.mark.slow
def test_comparison_rejects_a_defect_moved_by_its_half_width():
    geometry = bearing("ER-16K")
    moved = dataclasses.replace(
        PAPER_OUTER, angle=PAPER_OUTER.angle + PAPER_OUTER.half_angle(geometry)
    )
    error = _discrepancy(_numba((moved,)), _reference("outer"), LINES["outer"])
    # off the load-zone centre the impacts push sideways: the horizontal rms changes
    assert error["rms"].max() > 5 * RMS_TOLERANCE, error
    assert error["waveform"].min() > 20 * WAVEFORM_TOLERANCE, error


@pytest.mark.slow
def test_smoothed_profiles_and_the_optional_terms_match_too():
    """What the paper case leaves out: smoothed profiles, unbalance and misalignment forces, a
    shaft support spring and contact damping."""
    defects = (
        dataclasses.replace(PAPER_OUTER, profile="smoothed"),
        dataclasses.replace(PAPER_BALL, profile="smoothed"),
    )
    # the pitted ball (ball 0) starts at the bottom of the load zone
    without = _paper_case(defects, duration=0.03, cage_angle0=-math.pi / 2)
    forces = {"unbalance": 2.0, "unbalance_phase": 0.3, "misalignment": 1.0}
    spec = dataclasses.replace(
        without,
        system=SystemParameters(shaft_stiffness=1e6, contact_damping=100.0),
        operating=dataclasses.replace(without.operating, **forces, misalignment_phase=-1.0),
    )
    reference = simulate_reference(spec)
    error = _discrepancy(simulate(spec), reference, ())
    assert error["rms"].max() < RMS_TOLERANCE, error
    assert error["waveform"].max() < WAVEFORM_TOLERANCE, error
    plain = simulate(without)
    assert _discrepancy(plain, reference, ())["waveform"].max() > 10 * WAVEFORM_TOLERANCE


@pytest.mark.slow
def test_reference_is_converged_in_its_tolerance():
    spec = _paper_case(FAULT_CASES["compound"], duration=0.02)
    tight = simulate_reference(spec, rtol=1e-12, atol=1e-17)
    default = simulate_reference(spec)
    assert _discrepancy(default, tight, ())["waveform"].max() < 1e-6


def _model(defects):
    return ReferenceModel(_paper_case(defects, hertz_constant=1e10), np.zeros(8))


def test_drops_are_the_dataclasses_max_drop():
    geometry = bearing("ER-16K")
    model = _model((PAPER_OUTER, PAPER_BALL))
    # at t = 0 the pit of ball 0 faces the outer race, half a spin turn later the inner race
    facing_outer = model.excitation(0.0, model.sides(0.0))
    assert facing_outer[0] == pytest.approx(PAPER_BALL.max_drop(geometry)[0], rel=1e-12)
    assert not facing_outer[1:].any()
    half_spin_turn = math.pi / model.rates["spin"]
    facing_inner = model.excitation(half_spin_turn, model.sides(half_spin_turn))
    assert facing_inner[0] == pytest.approx(PAPER_BALL.max_drop(geometry)[1], rel=1e-12)
    # ball 4 is over the spall centre when the cage has carried it to the spall's angle
    to_spall = (PAPER_OUTER.angle - model.ball_angles0[4]) % (2 * math.pi) / model.rates["cage"]
    over_spall = model.excitation(to_spall, model.sides(to_spall))
    assert over_spall[4] == pytest.approx(PAPER_OUTER.max_drop(geometry), rel=1e-12)


def test_smoothed_drop_rises_from_the_edge_to_the_full_drop():
    geometry = bearing("ER-16K")
    outer = dataclasses.replace(PAPER_OUTER, profile="smoothed")
    model = _model((outer,))
    half = outer.half_angle(geometry)
    centre = (outer.angle - model.ball_angles0[0]) % (2 * math.pi) / model.rates["cage"]
    offsets = np.array([-0.999, -0.5, 0.0, 0.5, 0.999]) * half
    t = centre + offsets / model.rates["cage"]
    drops = model.excitation(t, model.sides(t))[:, 0]
    assert drops[2] == pytest.approx(outer.max_drop(geometry), rel=1e-9)
    assert drops[0] == pytest.approx(drops[-1]) and drops[1] == pytest.approx(drops[3])
    assert 0 < drops[0] < 0.01 * drops[2] and drops[0] < drops[1] < drops[2]


@pytest.mark.parametrize(
    "defects", [(PAPER_OUTER,), FAULT_CASES["inner"], (BallDefect(1.2e-3, ball=3, angle=1.0),)]
)
def test_coverage_changes_only_at_the_breakpoints(defects):
    model = _model(defects)
    t_end = 0.05
    breaks = model.breakpoints(t_end)
    assert breaks[0] == 0.0 and breaks[-1] == t_end and np.all(np.diff(breaks) > 0)
    t = np.linspace(0.0, t_end, 200_001)
    sides = np.stack(model.sides(t), axis=1)  # [n_t, defects, Z]
    changed = np.any(sides[1:] != sides[:-1], axis=(1, 2))
    piece = np.searchsorted(breaks, t, side="right")
    # every change of coverage between two samples is matched by a breakpoint between them
    assert changed.any()
    assert np.all(piece[1:][changed] != piece[:-1][changed])
    # and every interior breakpoint is a change (within the sampling)
    assert np.count_nonzero(changed) == len(breaks) - 2


def _restressing(*defects):
    return tuple(dataclasses.replace(defect, profile="restressing") for defect in defects)


def test_the_restressing_drop_is_the_kernels():
    """The reference's restressing H (its own direction of motion over each defect, from the
    rates) against the kernel's excitation at the same instants: every ball, an outer and an
    inner spall and a ball pit, over a spin turn and a half of passes, entry and exit
    included."""
    inner = dataclasses.replace(PAPER_INNER, angle=-math.pi / 2 + 0.4)
    spec = _paper_case(_restressing(PAPER_OUTER, inner, PAPER_BALL), cage_angle0=-math.pi / 2)
    model = ReferenceModel(spec, np.zeros(8))
    p, table = pack(spec)
    w, angles = Scratch(p, table), np.empty((3, 2))
    t = np.linspace(0.0, 0.012, 24001)
    reference = model.excitation(t, model.sides(t))
    kernel = np.empty_like(reference)
    strikes = np.ones((table.shape[0], 1))
    for i, instant in enumerate(t):
        exact_angles(instant, p, angles)
        place_elements(
            angles, p[P_W_SPIN] * instant, table, strikes, w.pitch_cos, w.pitch_sin,
            w.ball_cos, w.ball_sin, w.phases,
        )  # fmt: skip
        for j in range(kernel.shape[1]):
            kernel[i, j] = excitation(j, w.ball_cos[j], w.ball_sin[j], table, w.phases)
    covered = reference > 0
    assert covered[:, 0].sum() > 1000 and covered[:, 1:].any()  # the pit and the spalls
    # the same H but within a few samples at the edges, where the two place the defect
    # angles by different roundings; the steps (H_max to 0) are the exits
    np.testing.assert_allclose(kernel, reference, rtol=1e-9, atol=1e-15 + 1e-3 * reference.max())
    steps = np.abs(np.diff(reference, axis=0)) > 0.5 * reference.max()
    assert steps.sum() >= 3  # exits of the pit and of the spalls
    assert np.all(reference[:-1][steps] > reference[1:][steps])  # every step is a drop to 0


@pytest.mark.slow
def test_restressing_profiles_match_too():
    """The restressing profile (Singh et al. 2014) on an outer and an inner spall and a ball
    pit together, the pitted ball and the inner spall through the load zone."""
    inner = dataclasses.replace(PAPER_INNER, angle=-math.pi / 2 + 0.4)
    spec = _paper_case(
        _restressing(PAPER_OUTER, inner, PAPER_BALL), duration=0.03, cage_angle0=-math.pi / 2
    )
    reference = simulate_reference(spec)
    error = _discrepancy(simulate(spec), reference, ())
    assert error["rms"].max() < RMS_TOLERANCE, error
    assert error["waveform"].max() < WAVEFORM_TOLERANCE, error
    rectangular = dataclasses.replace(spec, defects=(PAPER_OUTER, inner, PAPER_BALL))
    assert _discrepancy(simulate(rectangular), reference, ())["waveform"].max() > 0.1, error
