"""Convergence study of the fixed RK4 step: the default step is within 2 % of a run at a
quarter of it, for the rms and the fault-line amplitudes of every fault type."""

import numpy as np
import pytest

from datagen.integrator import simulate
from datagen.signals import envelope_spectrum, harmonic_amplitudes
from datagen.spec import DEFAULT_MAX_STEP, SimulationSpec

from .conftest import FAULT_CASES

FS = 25600.0
LINES = {
    "healthy": ("bpfo",),
    "outer": ("bpfo",),
    "inner": ("bpfi",),
    "ball": ("ball",),
    "compound": ("bpfo", "ball"),
}


def _measure(er16k, paper_point, defects, lines, max_step):
    spec = SimulationSpec(er16k, paper_point, defects, duration=1.0, fs=FS, max_step=max_step)
    run = simulate(spec)
    signal = run.acceleration[1]
    freqs, amps = envelope_spectrum(signal, FS)
    amplitudes = [harmonic_amplitudes(freqs, amps, run.frequencies[n], 3) for n in lines]
    return np.sqrt(np.mean(signal**2)), np.concatenate(amplitudes), run.dt


@pytest.mark.parametrize("fault", list(FAULT_CASES))
def test_default_step_is_converged(er16k, paper_point, fault):
    defects, lines = FAULT_CASES[fault], LINES[fault]
    rms, amps, dt = _measure(er16k, paper_point, defects, lines, DEFAULT_MAX_STEP)
    fine_rms, fine_amps, fine_dt = _measure(er16k, paper_point, defects, lines, dt / 4)
    assert fine_dt == pytest.approx(dt / 4)
    assert rms == pytest.approx(fine_rms, rel=0.02)
    np.testing.assert_allclose(amps, fine_amps, rtol=0.02)


def test_a_coarse_step_is_detectably_wrong(er16k, paper_point):
    # The study has teeth: a step 20x the default misses the contact dynamics.
    defects, lines = FAULT_CASES["compound"], LINES["compound"]
    rms, amps, _ = _measure(er16k, paper_point, defects, lines, DEFAULT_MAX_STEP)
    coarse_rms, coarse_amps, _ = _measure(er16k, paper_point, defects, lines, 20 * DEFAULT_MAX_STEP)
    assert abs(coarse_rms / rms - 1) > 0.02 or np.max(np.abs(coarse_amps / amps - 1)) > 0.02
