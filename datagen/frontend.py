"""The diagnosis front end: one path from a window of vibration to its squared envelope
spectrum in shaft orders, the same for simulated and measured windows.

Steps, each a pure function on arrays (the last axis is time; frequencies in Hz, speeds in
rev/min, orders in multiples of the shaft frequency):

1. `refine_speed`: the shaft speed from the signal, the comb of shaft harmonics in the
   amplitude spectrum searched within +/- a stated fraction of the nominal speed (real
   nominal speeds are off by up to 6 %);
2. `prewhiten`: cepstral pre-whitening, the spectrum's magnitude set to one (every real
   cepstral coefficient but the zeroth removed), which flattens discrete components (drive
   lines, shaft harmonics, gear mesh) and keeps the phase-coherent impulses of a defect
   (Borghesani et al. 2013);
3. `kurtogram_band`: the demodulation band of largest spectral kurtosis over a 1/3-binary tree
   of bands (Antoni 2007's fast kurtogram, each band's complex envelope taken from the FFT
   bins directly), restricted to bands wide enough to hold the orders analysed;
4. `squared_envelope_spectrum`: the spectrum of the band's squared envelope evaluated at the
   orders 0 .. max_order (order resampling at the window's constant estimated speed: a chirp-z
   zoom at order x shaft frequency), in units of its median (the noise floor).

`ses_orders` chains them. Windows are short (about ten revolutions), so the speed is taken as
constant within one: a speed that drifts within a window smears its lines as it would after
angular resampling from a constant-speed estimate.

References
----------
.. [1] P. Borghesani, P. Pennacchi, R. B. Randall, N. Sawalhi, R. Ricci, "Application of
   cepstrum pre-whitening for the diagnosis of bearing faults under variable speed
   conditions", Mech. Syst. Signal Process. 36 (2013) 370-384.
.. [2] J. Antoni, "Fast computation of the kurtogram for the detection of transient faults",
   Mech. Syst. Signal Process. 21 (2007) 108-124.
.. [3] R. B. Randall, J. Antoni, "Rolling element bearing diagnostics - a tutorial", Mech.
   Syst. Signal Process. 25 (2011) 485-520: the squared envelope spectrum.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import zoom_fft
from scipy.signal.windows import tukey

SPEED_SEARCH = 0.08
"""Default half-width of the speed search, a fraction of the nominal speed."""
SPEED_HARMONICS = 40
"""Shaft harmonics in the speed comb."""
MIN_REVOLUTIONS = 2
"""Least shaft revolutions of a window the speed search takes: fewer cannot resolve the shaft
line from its neighbours."""
HEIGHT_CLIP = 1.0
"""Each harmonic's log10 height is clipped to +/- HEIGHT_CLIP, so that one strong line (a
supply harmonic near a shaft harmonic) cannot carry the comb alone."""
SPEED_GRID = 321
"""Candidate speeds in the search range."""
SPEED_PADDING = 8
"""Zero padding of the speed spectrum (finer frequency grid than fs / W)."""
SHAFT_LINE_MIN = 0.12
"""Least comb score (mean clipped log10 height of the harmonics over the local median
spectrum) that counts as a shaft comb found: Gaussian noise scores at most 0.11 (200 windows
of 4000 to 25600 points, 99th percentile 0.08-0.09; tests/test_frontend.py)."""
FLOOR_WIDTH_HZ = 20.0
"""Width of the running median that sets the local floor of the speed spectrum (and of
`datagen.baseline.at_speed`'s line search), Hz."""
KURTOGRAM_LEVELS = 6
"""Deepest level of the kurtogram's 1/3-binary tree (bands of fs / 2 / 2**6 at the finest)."""
EDGE_TAPER = 0.1
"""Share of a window tapered (Tukey) before its FFT in pre-whitening and the kurtogram: the
jump between a window's ends would otherwise whiten into an impulse that the kurtogram picks."""
BAND_MARGIN = 1.2
"""A band must be at least BAND_MARGIN x 2 x max_order x shaft frequency wide, so that its
envelope holds the orders analysed (sampling theorem, with a margin)."""


@dataclass(frozen=True)
class SpeedEstimate:
    """A speed refined from a window: `rpm` (rev/min; the nominal speed where no comb was
    found), `score` (the comb's mean log10 height over the local floor) and `found`
    (score >= SHAFT_LINE_MIN)."""

    rpm: float
    score: float
    found: bool


def refine_speed(
    x: np.ndarray,
    fs: float,
    nominal_rpm: float,
    search: float = SPEED_SEARCH,
    harmonics: int = SPEED_HARMONICS,
) -> SpeedEstimate:
    """The shaft speed of `x` [..., W] (channels summed) within +/- `search` x `nominal_rpm`.

    The amplitude spectrum (Hann window, zero-padded x SPEED_PADDING) is taken in log10 and
    its floor (medians over FLOOR_WIDTH_HZ, `block_median_floor`) subtracted; each candidate
    speed scores the mean of that height, clipped to +/- HEIGHT_CLIP, at its first
    `harmonics` shaft harmonics below fs / 2 (at least 2); the best candidate (the middle
    one of a tied run) wins when it scores SHAFT_LINE_MIN or more, else the nominal speed is
    returned with ``found`` False.

    Parameters
    ----------
    x : numpy.ndarray
        The signal, [W] or [C, W] (any unit).
    fs : float
        Sampling rate, Hz.
    nominal_rpm : float
        The stated speed, rev/min (> 0).
    search : float
        Half-width of the search, a fraction of `nominal_rpm` (0 < search < 0.5).
    harmonics : int
        Shaft harmonics in the comb.

    Returns
    -------
    SpeedEstimate

    Raises
    ------
    ValueError
        A speed, search or window that cannot hold two harmonics below fs / 2.
    """
    return _best_speed(*_comb(x, fs, nominal_rpm, search, harmonics), nominal_rpm)


def _best_speed(height, step: float, candidates, orders, nominal_rpm: float) -> SpeedEstimate:
    """`refine_speed`'s choice among the `candidates` (Hz) of a `_comb`."""
    bins = np.rint(np.outer(candidates, orders) / step).astype(np.int64)
    score = np.clip(height[bins], -HEIGHT_CLIP, HEIGHT_CLIP).mean(axis=1)
    tied = np.flatnonzero(score == score.max())  # clipped lines can tie over a plateau
    best = int(tied[tied.size // 2])
    found = bool(score[best] >= SHAFT_LINE_MIN)
    rpm = 60 * candidates[best] if found else float(nominal_rpm)
    return SpeedEstimate(float(rpm), float(score[best]), found)


def _comb(x, fs: float, nominal_rpm: float, search: float, harmonics: int):
    """`refine_speed`'s comb: the log10 height over the floor of the spectrum of `x` [..., W]
    (channels summed), its bin width (Hz), the candidate shaft frequencies (Hz) and the
    harmonics scored (1, 2, ...); the checks of `refine_speed`."""
    if not nominal_rpm > 0:
        raise ValueError(f"nominal speed must be > 0 rpm, got {nominal_rpm!r}")
    if not 0 < search < 0.5:
        raise ValueError(f"speed search must be a fraction in (0, 0.5), got {search!r}")
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    n = x.shape[-1]
    top_shaft = nominal_rpm * (1 + search) / 60
    usable = min(harmonics, int((fs / 2) / top_shaft))
    if usable < 2:
        raise ValueError(
            f"speed search: {nominal_rpm:g} rpm +{100 * search:g} % leaves fewer than 2 shaft "
            f"harmonics below fs / 2 = {fs / 2:g} Hz"
        )
    if n * top_shaft / fs < MIN_REVOLUTIONS:
        raise ValueError(
            f"speed search: a window of {n} points at {fs:g} Hz holds fewer than "
            f"{MIN_REVOLUTIONS} revolutions at {nominal_rpm:g} rpm"
        )
    taper = np.hanning(n)
    padded = SPEED_PADDING * n
    spectrum = np.abs(np.fft.rfft((x - x.mean(axis=-1, keepdims=True)) * taper, padded, axis=-1))
    log_spectrum = np.log10(spectrum.sum(axis=0) + 1e-30)
    step = fs / padded
    height = log_spectrum - block_median_floor(log_spectrum, max(3, int(FLOOR_WIDTH_HZ / step)))
    candidates = nominal_rpm / 60 * np.linspace(1 - search, 1 + search, SPEED_GRID)
    return height, step, candidates, np.arange(1, usable + 1)


COINCIDENT_MULTIPLES = range(2, 7)
"""The multiples m of a candidate shaft frequency f that `recording_speed` tests as a fault
line: o f' = m f for a fault order o of the bearing and a speed f' in the search range."""


def recording_speed(
    x: np.ndarray,
    fs: float,
    nominal_rpm: float,
    fault_orders: Sequence[float],
    search: float = SPEED_SEARCH,
    harmonics: int = SPEED_HARMONICS,
) -> tuple[SpeedEstimate, str | None]:
    """The shaft speed of a whole recording `x` [..., W] (channels summed; its samples joined
    end to end: 4-10 s give 0.1-0.25 Hz), `refine_speed`'s comb with a test for a fault
    family's coincidence.

    A fault family at order o of a speed f' puts lines at o f', 2 o f', ...: where o f' = m f
    for a candidate f and an integer m (a 6203's BPFO 3.05 x 25 Hz = 3 x 25.4 Hz, BPFI 4.95
    x 25 Hz = 5 x 24.8 Hz), every m-th harmonic of f is a fault line, and a rig whose shaft
    lines are weak (Paderborn) gives its comb to the false f. The winning f is therefore
    scored again without its harmonics that are multiples of m, for every o in
    `fault_orders` and m in COINCIDENT_MULTIPLES with f' = m f / o in the search range and
    at least one resolution cell from f; where that leaves less than SHAFT_LINE_MIN, the comb
    is the fault's, and the nominal speed is returned (``found`` False).

    Parameters
    ----------
    x : numpy.ndarray
        The recording, [W] or [C, W] (any unit).
    fs : float
        Sampling rate, Hz.
    nominal_rpm : float
        The stated speed, rev/min (> 0).
    fault_orders : sequence of float
        The bearing's fault line orders (BPFO, BPFI, 2 x BSF), multiples of the shaft speed.
    search, harmonics
        As `refine_speed`.

    Returns
    -------
    (SpeedEstimate, str or None)
        The estimate, and where a coincidence rejected the comb, which one (e.g. "3 x 1530.8
        rpm = order 3.05 at 1505.6 rpm"), else None.
    """
    height, step, candidates, harmonic = _comb(x, fs, nominal_rpm, search, harmonics)
    estimate = _best_speed(height, step, candidates, harmonic, nominal_rpm)
    if not estimate.found:
        return estimate, None
    shaft = estimate.rpm / 60
    resolution = SPEED_PADDING * step  # one cell of the unpadded spectrum
    lines = np.rint(harmonic * shaft / step).astype(np.int64)
    low, high = nominal_rpm / 60 * (1 - search), nominal_rpm / 60 * (1 + search)
    for order in fault_orders:
        for m in COINCIDENT_MULTIPLES:
            other = m * shaft / order
            if not low <= other <= high or abs(other - shaft) < resolution:
                continue
            kept = lines[harmonic % m != 0]
            if np.clip(height[kept], -HEIGHT_CLIP, HEIGHT_CLIP).mean() < SHAFT_LINE_MIN:
                reason = f"{m} x {estimate.rpm:.1f} rpm = order {order:.3f} at {60 * other:.1f} rpm"
                return SpeedEstimate(float(nominal_rpm), estimate.score, False), reason
    return estimate, None


def edge_tapered(x: np.ndarray) -> np.ndarray:
    """`x` [..., W] with its mean removed and EDGE_TAPER of it Tukey-tapered."""
    x = np.asarray(x, dtype=np.float64)
    return (x - x.mean(axis=-1, keepdims=True)) * tukey(x.shape[-1], EDGE_TAPER)


def block_median_floor(values: np.ndarray, block: int) -> np.ndarray:
    """A running floor of `values` [n]: the median of each run of `block` values, interpolated
    linearly between the runs' centres (a running median's shape at a fraction of its cost)."""
    n_blocks = max(1, values.size // block)
    medians = np.median(values[: n_blocks * block].reshape(n_blocks, -1), axis=1)
    centres = (np.arange(n_blocks) + 0.5) * (values.size / n_blocks)
    return np.interp(np.arange(values.size), centres, medians)


def prewhiten(x: np.ndarray) -> np.ndarray:
    """Cepstral pre-whitening of `x` [..., W]: ifft(X / |X|) of the edge-tapered window
    (`edge_tapered`); a zero bin stays zero. Same shape and length; unit: none (a flat
    spectrum of magnitude one per bin). Borghesani et al. 2013 [1] (module docstring)."""
    x = np.asarray(x, dtype=np.float64)
    spectrum = np.fft.rfft(edge_tapered(x), axis=-1)
    magnitude = np.abs(spectrum)
    unit = np.divide(spectrum, magnitude, out=np.zeros_like(spectrum), where=magnitude > 0)
    return np.fft.irfft(unit, n=x.shape[-1], axis=-1)


def kurtogram_bands(n_bins: int, min_width: int, levels: int = KURTOGRAM_LEVELS):
    """The bands of the 1/3-binary tree (Antoni 2007, fig. 5) over `n_bins` rfft bins, as
    (level, first bin, end bin) with end - first >= `min_width`: level k splits the band into
    2**k, level k + 0.6 (the 1/3 levels, log2(3) ~ 1.6) into 3 x 2**(k - 1) equal parts."""
    bands = []
    for level in range(levels + 1):
        for parts, name in ((2**level, float(level)), (3 * 2 ** (level - 1), level + 0.6)):
            if parts < 2 and name != 0.0:
                continue
            edges = np.linspace(0, n_bins, int(parts) + 1).astype(np.int64)
            if np.diff(edges).min() < min_width:
                continue
            bands += [
                (name, int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:], strict=True)
            ]
    return bands


def band_envelope(spectrum: np.ndarray, first: int, end: int) -> np.ndarray:
    """The complex envelope of the rfft bins first .. end - 1 of `spectrum` [..., n_bins],
    at the reduced rate (end - first) / T for a record of T s (baseband, no band-pass filter:
    the bins outside the band are dropped)."""
    return np.fft.ifft(spectrum[..., first:end], axis=-1)


def spectral_kurtosis(envelope: np.ndarray) -> np.ndarray:
    """Kurtosis of a complex envelope [..., M]: E|c|^4 / (E|c|^2)^2 - 2 (0 for a stationary
    complex Gaussian signal; Antoni 2007 eq. 3)."""
    power = np.abs(envelope) ** 2
    mean = power.mean(axis=-1)
    return (
        np.divide((power**2).mean(axis=-1), mean**2, out=np.full(mean.shape, 2.0), where=mean > 0)
        - 2
    )


def kurtogram_band(x: np.ndarray, fs: float, min_width_hz: float) -> tuple[float, float, float]:
    """The band of `x` [W] (one channel, edge-tapered first) with the largest spectral
    kurtosis among the kurtogram's bands at least `min_width_hz` wide: (low Hz, high Hz,
    kurtosis). Raises
    ValueError where the window is too short for any band of that width."""
    n = x.shape[-1]
    spectrum = np.fft.rfft(edge_tapered(x))
    resolution = fs / n
    min_width = int(np.ceil(min_width_hz / resolution))
    bands = kurtogram_bands(spectrum.size, min_width)
    if not bands:
        raise ValueError(
            f"kurtogram: a window of {n} points at {fs:g} Hz has no band {min_width_hz:g} Hz wide"
        )
    kurtosis = [spectral_kurtosis(band_envelope(spectrum, lo, hi)) for _, lo, hi in bands]
    best = int(np.argmax(kurtosis))
    _, lo, hi = bands[best]
    return lo * resolution, hi * resolution, float(kurtosis[best])


def squared_envelope_spectrum(
    x: np.ndarray,
    fs: float,
    shaft_hz: float,
    band: tuple[float, float] | None,
    max_order: float,
    n_bins: int,
    units: str = "median",
) -> np.ndarray:
    """The squared envelope spectrum of `x` [..., W] in orders, [..., n_bins] at orders
    linspace(0, max_order, n_bins) of `shaft_hz` (the DC bin of the mean-removed,
    Hann-tapered squared envelope reads about 0).

    band: (low, high) Hz, the demodulation band (complex envelope from its rfft bins); None:
    the whole spectrum (the analytic signal's squared magnitude). units: "median", in units of
    the spectrum's median over those orders (its noise floor); "mean", single-sided peak
    amplitudes in units of the squared envelope's mean (a modulation depth: a squared envelope
    1 + cos reads 1 at its rate), which keeps how strongly the band is modulated."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[-1]
    spectrum = np.fft.rfft(x - x.mean(axis=-1, keepdims=True), axis=-1)
    resolution = fs / n
    if band is None:
        first, end = 1, spectrum.shape[-1]
    else:
        first = max(1, int(np.floor(band[0] / resolution)))
        end = min(spectrum.shape[-1], int(np.ceil(band[1] / resolution)))
    squared = np.abs(band_envelope(spectrum, first, end)) ** 2
    rate = (end - first) / (n / fs)
    top = max_order * shaft_hz
    if not top < rate / 2:
        raise ValueError(
            f"squared envelope: order {max_order:g} at {shaft_hz:g} Hz is {top:g} Hz, above "
            f"half the band's envelope rate {rate / 2:g} Hz (band {first * resolution:g}-"
            f"{end * resolution:g} Hz)"
        )
    taper = np.hanning(squared.shape[-1])
    tapered = (squared - squared.mean(axis=-1, keepdims=True)) * taper
    lines = np.abs(zoom_fft(tapered, [0.0, top], m=n_bins, fs=rate, endpoint=True, axis=-1))
    if units == "mean":
        scale = taper.sum() / 2 * squared.mean(axis=-1, keepdims=True)
    elif units == "median":
        scale = np.median(lines[..., 1:], axis=-1, keepdims=True)
    else:
        raise ValueError(f"squared envelope: units must be 'median' or 'mean', got {units!r}")
    return lines / np.where(scale > 0, scale, 1.0)


def min_band_hz(max_order: float, shaft_hz: float) -> float:
    """The narrowest demodulation band whose envelope holds orders up to `max_order` at
    `shaft_hz` Hz: BAND_MARGIN x 2 x max_order x shaft_hz, Hz."""
    return BAND_MARGIN * 2 * max_order * shaft_hz


def ses_orders(
    x: np.ndarray,
    fs: float,
    nominal_rpm: float,
    *,
    max_order: float = 10.0,
    n_bins: int = 201,
    speed_search: float | None = SPEED_SEARCH,
    whiten: bool = True,
    band: str | tuple[float, float] | None = "kurtogram",
    units: str = "median",
) -> tuple[np.ndarray, SpeedEstimate, list[tuple[float, float] | None]]:
    """The front end on one window `x` [C, W] (module docstring): the refined speed
    (`speed_search` None: the nominal one), cepstral pre-whitening (`whiten`), the band
    ("kurtogram": per channel by `kurtogram_band`; (low, high) Hz; None: the whole band) and
    the squared envelope spectrum in orders [C, n_bins] (`units`: of its median or of the
    squared envelope's mean, `squared_envelope_spectrum`).

    Returns (spectrum, speed estimate, each channel's band)."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    if speed_search is None:
        speed = SpeedEstimate(float(nominal_rpm), float("nan"), False)
    else:
        speed = refine_speed(x, fs, nominal_rpm, speed_search)
    signal = prewhiten(x) if whiten else x
    shaft_hz = speed.rpm / 60
    if band == "kurtogram":
        width = min_band_hz(max_order, shaft_hz)
        bands = [kurtogram_band(channel, fs, width)[:2] for channel in signal]
    else:
        bands = [None if band is None else tuple(band)] * signal.shape[0]
    spectra = np.stack(
        [
            squared_envelope_spectrum(channel, fs, shaft_hz, chosen, max_order, n_bins, units)
            for channel, chosen in zip(signal, bands, strict=True)
        ]
    )
    return spectra, speed, bands
