"""Between the bearing and the recording: the housing's structural resonances, the sensor's
gain, and measurement noise.

The 4-DOF model has a single pedestal mode (~175 Hz on the reference paper's rig); real housings
ring at several kHz when struck, which is where envelope analysis looks for impacts (Randall &
Antoni, MSSP 25 (2011) 485, sec. 3). `transmission_path` passes the simulated pedestal acceleration
through a direct path plus one to three resonances, each a second-order band-pass

    R_k(s) = g_k Q_k (2 zeta_k w_k s) / (s^2 + 2 zeta_k w_k s + w_k^2),    Q_k = 1 / (2 zeta_k)

(unit-gain band-pass scaled by the resonance's quality factor Q_k and a gain g_k), discretized by
the bilinear transform with the resonance frequency pre-warped. Noise is Gaussian, a mix of white
and pink (1/f power) noise, scaled to an exact signal-to-noise ratio per channel.
"""

from __future__ import annotations

import numpy as np
from scipy import signal as sps


def resonance_filter(frequency: float, damping: float, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Digital (b, a) of the band-pass resonance R(s) above with g = 1: peak gain Q = 1/(2 zeta)
    at `frequency` Hz; `damping` zeta, dimensionless; `fs` in Hz."""
    if not 0 < frequency < fs / 2:
        raise ValueError(f"resonance frequency must be in (0, fs/2 = {fs / 2}) Hz, got {frequency}")
    if not damping > 0:
        raise ValueError(f"resonance damping must be > 0, got {damping}")
    # R(s) = w s / (s^2 + 2 zeta w s + w^2) (Q 2 zeta = 1) with s = k (1 - 1/z) / (1 + 1/z),
    # k = w / tan(pi f / fs): the bilinear transform pre-warped to map `frequency` exactly,
    # written out (scipy.signal.bilinear's polynomial algebra is slow: docs/performance.md).
    omega = 2 * np.pi * frequency
    k = omega / np.tan(np.pi * frequency / fs)
    a0 = k * k + 2 * damping * omega * k + omega**2
    b = np.array([omega * k, 0.0, -omega * k]) / a0
    a = np.array(
        [1.0, (2 * omega**2 - 2 * k * k) / a0, (k * k - 2 * damping * omega * k + omega**2) / a0]
    )
    return b, a


def transmission_path(
    acceleration: np.ndarray,
    fs: float,
    frequencies,
    dampings,
    gains,
) -> np.ndarray:
    """Direct path plus the resonances (Hz, zeta, g), applied along the last axis. Each
    resonance starts in its steady state for the first input value: the record is a window of
    a running machine, so the housing must not ring at its start as if struck by a step."""
    acceleration = np.asarray(acceleration, dtype=float)
    out = acceleration.copy()
    for frequency, damping, gain in zip(frequencies, dampings, gains, strict=True):
        b, a = resonance_filter(frequency, damping, fs)
        initial = sps.lfilter_zi(b, a) * acceleration[..., :1]
        out += gain * sps.lfilter(b, a, acceleration, axis=-1, zi=initial)[0]
    return out


def pink_noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Gaussian noise with a 1/f power spectrum (unit variance) along the last axis."""
    n = shape[-1]
    spectrum = np.fft.rfft(rng.standard_normal(shape), axis=-1)
    freqs = np.fft.rfftfreq(n)
    freqs[0] = freqs[1]
    spectrum /= np.sqrt(freqs)
    noise = np.fft.irfft(spectrum, n, axis=-1)
    noise -= noise.mean(axis=-1, keepdims=True)
    return noise / noise.std(axis=-1, keepdims=True)


def measurement_noise(
    rng: np.random.Generator, shape: tuple[int, ...], colour: float
) -> np.ndarray:
    """Gaussian noise of `shape`, a mix of white and pink (1/f power) noise of which `colour`
    in [0, 1] is the pink share of the power (unscaled: `with_noise` sets its level)."""
    white = rng.standard_normal(shape)
    white /= white.std(axis=-1, keepdims=True)
    return np.sqrt(1 - colour) * white + np.sqrt(colour) * pink_noise(rng, shape)


def with_noise(signal: np.ndarray, noise: np.ndarray, snr_db: float) -> np.ndarray:
    """`signal` [C, L] plus `noise` [C, L] scaled to exactly `snr_db` dB per channel (signal
    power over the realized noise power)."""
    power = np.mean(signal**2, axis=-1, keepdims=True)
    noise = noise * np.sqrt(power / 10 ** (snr_db / 10) / np.mean(noise**2, axis=-1, keepdims=True))
    return signal + noise


def add_noise(
    signal: np.ndarray, rng: np.random.Generator, snr_db: float, colour: float
) -> np.ndarray:
    """`signal` [C, L] plus Gaussian noise at exactly `snr_db` dB per channel (signal power over
    the realized noise power); `colour` in [0, 1] is the pink share of the noise power."""
    return with_noise(signal, measurement_noise(rng, signal.shape, colour), snr_db)
