"""The output grid of a record: anti-alias decimation of the internal-rate samples."""

import numpy as np
import pytest
from scipy import signal

from datagen.antialias import ANTIALIAS_WINDOW, decimate
from datagen.integrator import SampleGrid


@pytest.mark.parametrize(
    "factor, shape",
    [(2, (50001,)), (3, (301,)), (4, (2, 123000)), (5, (3, 9999)), (8, (2, 2, 4000)), (9, (40,))],
)
def test_decimation_is_resample_poly_to_the_bit(factor, shape):
    # Every length class: shorter than the filter, not a multiple of the factor, long.
    samples = np.random.default_rng(factor).standard_normal(shape)
    expected = signal.resample_poly(samples, 1, factor, axis=-1, window=ANTIALIAS_WINDOW)
    assert np.array_equal(decimate(samples, factor), expected)


@pytest.mark.parametrize("factor, n_settle", [(2, 0), (4, 10), (4, 5120), (9, 2400)])
def test_dropping_the_settling_before_the_filter_changes_no_bit(factor, n_settle):
    grid = SampleGrid(fs=1000.0, factor=factor, n_settle=n_settle, n_out=700)
    internal = np.random.default_rng(factor).standard_normal((2, grid.n_steps))
    whole = decimate(internal, factor)[..., n_settle : n_settle + grid.n_out]
    record = grid.record(internal)
    assert record.shape == (2, grid.n_out) and record.flags.c_contiguous
    assert np.array_equal(record, whole)


def _gain(factor, frequency):
    """Output / input rms of a tone at `frequency` x the output Nyquist frequency (docs/physics.md:
    -6 dB at Nyquist, below -80 dB from 1.27 x Nyquist on)."""
    n_out = 4000
    t = np.arange(n_out * factor) / factor  # in output samples
    tone = np.sin(np.pi * frequency * t)
    out = decimate(tone, factor)[500:-500]
    return np.sqrt(np.mean(out**2)) / np.sqrt(np.mean(tone**2))


@pytest.mark.parametrize("factor", [2, 4, 9])
def test_the_filter_passes_the_band_and_stops_above_1_27_nyquist(factor):
    assert _gain(factor, 0.5) == pytest.approx(1.0, abs=1e-3)
    assert 0.1 < _gain(factor, 1.1) < 0.2  # -17 dB: 1.1 x Nyquist folds back to 0.9 x
    for frequency in (1.28, 1.5, 1.9):
        assert _gain(factor, frequency) < 1e-4  # -80 dB
