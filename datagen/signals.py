"""Signal analysis helpers: amplitude spectrum, Hilbert envelope spectrum, line amplitudes.

Amplitudes are single-sided peak amplitudes in the unit of the signal (a sinusoid of amplitude A
reads A at its frequency), computed with a Hann window and its coherent-gain correction.
Frequencies in Hz.
"""

from __future__ import annotations

import numpy as np
from scipy import signal as sps


def rms(x: np.ndarray) -> np.ndarray:
    """Root mean square of `x` along the last axis, kept as [..., 1] (the unit of x)."""
    return np.sqrt(np.mean(np.square(x), axis=-1, keepdims=True))


def kurtosis(x: np.ndarray) -> np.ndarray:
    """Pearson's kurtosis (3 for Gaussian noise) of `x` [..., L] along its last axis, its mean
    removed first."""
    x = np.asarray(x, dtype=np.float64)
    x = x - x.mean(axis=-1, keepdims=True)
    return np.mean(x**4, axis=-1) / np.mean(x**2, axis=-1) ** 2


def amplitude_spectrum(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum of `x` (last axis) sampled at `fs` Hz, Hann window.

    Returns (frequencies in Hz, amplitudes in the unit of x)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    window = np.hanning(n)
    spectrum = np.abs(np.fft.rfft(x * window, axis=-1)) * 2 / window.sum()
    spectrum[..., 0] /= 2
    return np.fft.rfftfreq(n, 1 / fs), spectrum


def bandpass(x: np.ndarray, fs: float, band: tuple[float, float], order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth band-pass of `x` (last axis) between band = (low, high) Hz."""
    low, high = band
    if not 0 < low < high < fs / 2:
        raise ValueError(f"band must satisfy 0 < low < high < fs/2 = {fs / 2} Hz, got {band}")
    sos = sps.butter(order, [low, high], btype="bandpass", fs=fs, output="sos")
    return sps.sosfiltfilt(sos, x, axis=-1)


def envelope(x: np.ndarray, fs: float, band: tuple[float, float] | None = None) -> np.ndarray:
    """Hilbert envelope |x + j H(x)| of `x` (last axis), optionally band-passed first."""
    x = np.asarray(x, dtype=float)
    if band is not None:
        x = bandpass(x, fs, band)
    x = x - x.mean(axis=-1, keepdims=True)
    return np.abs(sps.hilbert(x, axis=-1))


def envelope_spectrum(
    x: np.ndarray, fs: float, band: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum of the Hilbert envelope of a signal: the standard bearing-diagnosis
    spectrum, where a repetitive impact shows a line at its repetition rate.

    Parameters
    ----------
    x : numpy.ndarray
        The signal, along the last axis (e.g. m/s^2).
    fs : float
        Its sampling rate, Hz.
    band : tuple of float or None
        (low, high), Hz: a zero-phase 4th-order Butterworth band-pass before the envelope,
        around the resonances the impacts excite; None: the whole band.

    Returns
    -------
    freqs : numpy.ndarray
        Frequencies, Hz (resolution fs / N for N points).
    amplitudes : numpy.ndarray
        Single-sided peak amplitudes of the envelope (its mean removed), in the unit of x,
        Hann window, coherent-gain corrected.

    References
    ----------
    .. [1] R. B. Randall, J. Antoni, "Rolling element bearing diagnostics - a tutorial",
       Mech. Syst. Signal Process. 25 (2011) 485-520: envelope analysis.
    """
    env = envelope(x, fs, band)
    return amplitude_spectrum(env - env.mean(axis=-1, keepdims=True), fs)


def amplitude_at(
    freqs: np.ndarray, amplitudes: np.ndarray, frequency: float, tolerance: float | None = None
) -> np.ndarray:
    """Largest amplitude within +/- `tolerance` Hz of `frequency` (default: 2 frequency bins,
    covering the Hann main lobe). Works on the last axis of `amplitudes`."""
    resolution = freqs[1] - freqs[0]
    tolerance = 2 * resolution if tolerance is None else max(tolerance, resolution / 2)
    mask = np.abs(freqs - frequency) <= tolerance
    if not mask.any():
        raise ValueError(f"{frequency} Hz lies outside the spectrum (0..{freqs[-1]} Hz)")
    return amplitudes[..., mask].max(axis=-1)


def harmonic_amplitudes(
    freqs: np.ndarray,
    amplitudes: np.ndarray,
    fundamental: float,
    n_harmonics: int = 3,
    tolerance: float | None = None,
) -> np.ndarray:
    """Amplitudes at 1x..n x `fundamental` Hz, stacked on a new last axis."""
    return np.stack(
        [
            amplitude_at(freqs, amplitudes, k * fundamental, tolerance)
            for k in range(1, n_harmonics + 1)
        ],
        axis=-1,
    )


def line_prominence(
    freqs: np.ndarray, amplitudes: np.ndarray, frequency: float, tolerance: float | None = None
) -> float:
    """Amplitude at `frequency` divided by the median amplitude of the spectrum between
    0.5x and 1.5x that frequency (excluding the line): > 1 means a line stands out of its
    neighbourhood. Works on a 1-D spectrum."""
    line = amplitude_at(freqs, amplitudes, frequency, tolerance)
    resolution = freqs[1] - freqs[0]
    guard = 3 * resolution if tolerance is None else tolerance + resolution
    around = (np.abs(freqs - frequency) > guard) & (np.abs(freqs - frequency) < 0.5 * frequency)
    return float(line / np.median(amplitudes[around]))
