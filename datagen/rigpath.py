"""A rig's transfer path from its own unlabelled recordings, and the simulated signal through it.

What an accelerometer on a real housing records is the bearing's (and the machine's) forces
through the structure between them and the sensor: its resonances, its mass and stiffness
lines, the sensor's own response. That path shapes the spectrum of every recording of the rig,
healthy or faulty, while the forces differ by class. It is estimated here from the recordings
alone, without labels, as the rig's *spectral envelope*: the smooth shape under the long-term
power spectrum.

1. the long-term spectrum: the Welch power spectrum of every sample (SEGMENT_SECONDS segments,
   Hann window, half overlap), each scaled to unit power, its natural log averaged over the
   samples of a recording and then over the recordings, each recording weighing the same;
2. the discrete lines removed (shaft harmonics, the supply's and the drive's tones, fault
   lines): a running median over LINE_WIDTH_HZ, which notches every line narrower than half
   of it and follows the broad resonances (`datagen.frontend.block_median_floor`);
3. smoothed by low-quefrency liftering (Oppenheim & Schafer, *Discrete-Time Signal
   Processing*, 3rd ed., 2010, sec. 13.8 [1]; Randall, *Vibration-based Condition
   Monitoring*, Wiley 2011, sec. 3.7 [2]): the real cepstrum of the log spectrum kept up to
   the quefrency LIFTER_SECONDS (its envelope then resolves about 1 / LIFTER_SECONDS = 100 Hz:
   a 3 kHz housing mode of damping 0.02 is 120 Hz wide), tapered over its last quarter;
4. made minimum-phase through the folded real cepstrum ([1], sec. 13.5.1: c_min[0] = c[0],
   c_min[n] = 2 c[n] for n >= 1): a causal path whose impulse response rings after an impact,
   as a struck structure does, with the estimated magnitude.

The path's description is its cepstrum (``rig.path_cepstrum``: c[0 .. N] of the natural log
of the power spectrum, quefrency n / fs), a config value: a file written with it regenerates
every sample. Each simulated sample (datagen/generator.py) is whitened by its own spectral
envelope (the same estimate on that sample alone), so that its long-term shape is the rig's,
not the 4-DOF model's or a drawn resonance's, while its impacts, modulation and lines stay;
then passed through the rig's path, randomized per sample around the estimate
(`drawn_path`):

- warp: the frequency axis scaled by 1 + u (u within randomize.path_warp): the housing's modes
  move with mounting, temperature and load by a few per cent, and the estimate itself is
  uncertain to about one resolution cell (100 Hz, 3 % of a 3 kHz mode);
- depth: the log envelope's deviations from its mean scaled by d (randomize.path_depth): a
  mode's peak height over its surroundings, which its damping sets;
- tilt: a slope of t dB from 0 to fs / 2 (randomize.path_tilt_db): the sensor's mounting and
  cable;
- order: the lifter cut at a share r of the estimate's quefrencies (randomize.path_order): a
  smoother envelope, as a coarser estimate would give.

The measurement noise reaches the sensor through the same path (its floor has the rig's
shape, not a flat one), and its level is set per sample so that the sample's kurtosis is one
drawn from the rig's own windows (``rig.kurtosis``: RIG_QUANTILES of the kurtosis of every
window of every recording, no labels; `snr_for_kurtosis`). A simulated impact train is far
more impulsive than what a real housing records (compare: simulated ball kurtosis 27-33 where
the CWRU ball records show 2.8-14.5): the rest of a real machine, its other paths and noises
and the spread of the impacts, dilute it. For independent zero-mean noise of power N added to
a signal of power S and kurtosis k_s, the sum's excess kurtosis is (k_s - 3) (S / (S + N))^2,
so the kurtosis k drawn needs S / N = q / (1 - q) with q = sqrt((k - 3) / (k_s - 3)); the
crest factor and the envelope lines fall with it. A sample less impulsive than the drawn
kurtosis (a healthy one) gets the highest SNR of randomize.kurtosis_snr_db, and every SNR stays
within that range (a range of its own: the kurtosis of a real rig needs SNRs far below the
sensor-noise range randomize.snr_db that a set without a rig draws from).

The machine's discrete lines (its shaft harmonics, the supply's and the drive's tones, a gear
mesh) keep their height over the local floor through the whitening, which removes only the
smooth shape: a simulated background's tones stand as high over the floor as the background
drew them, whatever the rig shows (Paderborn: -4 to -7 dB of the simulated power below 1 kHz,
most of it in a few line bins, against -16 to -18 dB in its recordings; CWRU the other way:
a median 26-84 % of a real sample's power in lines against 0.5-32 % simulated). The rig's
*line share* is read from its recordings as well (``rig.line_share``: RIG_QUANTILES of the
share of each sample's power that its discrete lines carry, `line_share`: the Welch bins
LINE_THRESHOLD over the running median floor of step 2, their power over that floor; the
mixture of every recording, no labels), and each sample's tonal background (the shaft,
electrical and mesh components of datagen/background.py) is scaled by one gain g so that its
line share is at most one drawn from the rig's (`tone_gain`): with T the tones' power at the sensor,
R the power of the rest (the bearing, the broadband background and its impacts, the noise)
and R_l the rest's own line power, the share is (g^2 T + R_l) / (g^2 T + R), which reaches
q at g^2 = (q R - R_l) / ((1 - q) T) where the lines stay clear of each other (strong tones'
leakage lifts the floor they stand on: g is found on the measured share), within
TONE_GAIN_DB: the tones are lowered to the rig's share, never raised (the real lines are the
bearing's too). The drawn line share plays for the
spectrum's lines the part the drawn kurtosis plays for the impacts: a statistic of the rig's
unlabelled windows that the simulated samples bracket (issue 26, item 2).

References
----------
.. [1] A. V. Oppenheim, R. W. Schafer, *Discrete-Time Signal Processing*, 3rd ed., Pearson
   2010, ch. 13 (cepstrum analysis and minimum-phase reconstruction).
.. [2] R. B. Randall, *Vibration-based Condition Monitoring*, Wiley 2011, sec. 3.7 (cepstrum,
   liftering, the spectral envelope of a transfer path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal as sps

from .frontend import block_median_floor
from .signals import kurtosis, rms


@dataclass(frozen=True)
class Rig:
    """What `--match` read from a rig's recordings (the ``[rig]`` config section): `path`, the
    cepstrum of its spectral envelope (`envelope_cepstrum`, float64 [N]), and `kurtosis`, its
    windows' kurtosis at RIG_QUANTILES ([21]), and `line_share`, the share of its samples'
    power in discrete lines at RIG_QUANTILES ([21], `line_share`); each None where not
    known."""

    path: np.ndarray | None
    kurtosis: np.ndarray | None
    line_share: np.ndarray | None = None


SEGMENT_SECONDS = 0.5
"""Welch segment of the long-term spectrum, s: 2 Hz bins, so that the harmonics of a shaft
turning at 10 Hz or more stand as lines over a floor that most bins between them show (with
4 Hz bins, the leakage of a strong 29.5 Hz comb lifted the running median by up to 9 dB)."""
LINE_WIDTH_HZ = 100.0
"""Width of the running median that removes the discrete lines, Hz."""
LIFTER_SECONDS = 0.01
"""Highest quefrency kept of the log spectrum's cepstrum, s (module docstring, step 3)."""
RIG_QUANTILES = np.linspace(0.0, 1.0, 21)
"""The quantiles (every 5 %) at which ``rig.kurtosis`` and ``rig.line_share`` describe the rig's
windows."""
LINE_THRESHOLD = 10.0
"""A bin of a sample's Welch spectrum is a discrete line's where it stands this factor (10 dB)
over the running median floor (LINE_WIDTH_HZ); the line's power is its excess over the floor.
A bin of a Gaussian floor's Welch estimate exceeds ten times the floor's median by chance with
a probability of 1e-3 from one segment (2 degrees of freedom), below 1e-6 from two or more."""
TONE_GAIN_DB = (-40.0, 0.0)
"""The range of the gain on a sample's tonal background (`tone_gain`), dB: from the tones all
but gone (a rig whose recordings show almost no lines) to the tones as the background drew
them. Never above: a real sample's lines are the machine's tones and the bearing's own (a
fault's impacts recur at its rate: a line comb over the resonance band), so the rig's line
share bounds the simulated tones from above only; lifting the tones to it (up to +40 dB, CWRU's
recordings carrying a median 26-84 % of their power in lines) buried the simulated faults
(docs/experiments.md, S4: CWRU inner's distance 2.48 -> 4.21 bounds, its kurtosis below the
real range)."""
GAIN_TOLERANCE_DB = 0.05
"""The bisection of `tone_gain` stops within this many dB of the gain."""
ENVELOPE_GRID = 32
"""Grid points of `log_envelope` per cepstral coefficient."""
TAPER_SHARE = 0.25
"""The last quarter of the kept quefrencies is tapered (half a Hann window), so that the cut
does not ripple the envelope."""


def segment_points(fs: float, length: int) -> int:
    """Points per Welch segment at `fs` Hz for samples of `length` points: SEGMENT_SECONDS, at
    most half the sample (so that a sample holds three segments)."""
    return int(min(round(SEGMENT_SECONDS * fs), length // 2))


def log_spectrum(x: np.ndarray, fs: float) -> np.ndarray:
    """Natural log of the Welch power spectrum of `x` [..., L] scaled to unit total power
    (channels averaged), at the rfft bins of `segment_points` (float64 [B])."""
    x = np.asarray(x, dtype=np.float64)
    x = x.reshape(-1, x.shape[-1])
    _, power = sps.welch(x, fs, nperseg=segment_points(fs, x.shape[-1]), axis=-1)
    power = power.mean(axis=0)
    power = power / power.sum()
    return np.log(np.maximum(power, np.finfo(float).tiny))


def envelope_cepstrum(log_power: np.ndarray, fs: float) -> np.ndarray:
    """The real cepstrum c[0 .. N] (N = LIFTER_SECONDS x fs) of a log power spectrum
    `log_power` [B] (rfft bins from 0 to fs / 2) with its discrete lines removed (module
    docstring, step 2), before the taper (`lifted`); c[n] belongs to quefrency n / fs."""
    n_bins = log_power.size
    step = fs / 2 / (n_bins - 1)
    floor = block_median_floor(log_power, max(3, int(LINE_WIDTH_HZ / step)))
    kept = min(int(round(LIFTER_SECONDS * fs)), n_bins - 1)
    return np.fft.irfft(floor)[: kept + 1]


def lifted(cepstrum: np.ndarray, order: float = 1.0) -> np.ndarray:
    """The envelope's cepstrum: `cepstrum` cut at the share `order` of its quefrencies (at
    least 2) and tapered by half a Hann window over the last TAPER_SHARE of them (module
    docstring, step 3)."""
    n = max(2, int(round(order * cepstrum.size)))
    taper = max(1, int(round(TAPER_SHARE * n)))
    window = np.ones(n)
    window[n - taper :] = 0.5 * (1 + np.cos(np.pi * np.arange(1, taper + 1) / taper))
    return cepstrum[:n] * window


def rig_cepstrum(signals, fs: float, recordings: np.ndarray | None = None) -> np.ndarray:
    """The rig's spectral envelope from its samples `signals` [S, C, L] (any unit), as the
    cepstrum of `envelope_cepstrum`; `recordings` [S]: each sample's recording (None: each
    sample its own), every recording weighing the same (module docstring, step 1)."""
    logs = np.array([log_spectrum(sample, fs) for sample in signals])
    groups = np.arange(len(logs)) if recordings is None else np.asarray(recordings)
    means = [logs[groups == group].mean(axis=0) for group in np.unique(groups)]
    return envelope_cepstrum(np.mean(means, axis=0), fs)


def log_envelope(cepstrum: np.ndarray, fs: float, frequencies: np.ndarray) -> np.ndarray:
    """The natural log of the power envelope at `frequencies` (Hz) of an envelope's cepstrum
    c[0 .. N] (`lifted`): c[0] + 2 sum_n c[n] cos(2 pi f n / fs), evaluated by one FFT on a
    grid of at least ENVELOPE_GRID points per N over [0, fs) and linear between its points
    (the envelope varies over about fs / N; the direct sum costs N cosines per frequency)."""
    n = cepstrum.size
    points = 1 << max(12, int(math.ceil(math.log2(ENVELOPE_GRID * n))))
    padded = np.zeros(points)
    padded[:n] = cepstrum
    padded[points - n + 1 :] = cepstrum[1:][::-1]
    grid = np.fft.fft(padded).real  # at k fs / points, k = 0 .. points - 1
    position = np.mod(np.asarray(frequencies, dtype=float) / fs, 1.0) * points
    return np.interp(position, np.arange(points + 1), np.append(grid, grid[0]))


def drawn_path(
    cepstrum: np.ndarray, warp: float, depth: float, tilt_db: float, order: float
) -> tuple[np.ndarray, float, float]:
    """The randomized path (module docstring) of the rig's `cepstrum` (`envelope_cepstrum`): its
    envelope's cepstrum `lifted` at the share `order`, the deviations from the mean scaled by
    `depth`; the frequency factor 1 + `warp`; the tilt `tilt_db` (dB over 0 .. fs / 2): the
    arguments of `path_log_magnitude`."""
    envelope = lifted(cepstrum, order)
    envelope[1:] *= depth
    return envelope, 1.0 + warp, tilt_db


def path_log_magnitude(
    cepstrum: np.ndarray, factor: float, tilt_db: float, fs: float, frequencies: np.ndarray
) -> np.ndarray:
    """Natural log of the path's magnitude at `frequencies` (Hz): half the log power envelope
    of `cepstrum` at f / `factor`, plus the tilt, `tilt_db` dB at fs / 2 over 0 Hz."""
    frequencies = np.asarray(frequencies, dtype=float)
    tilt = tilt_db / 20 * math.log(10) * frequencies / (fs / 2)
    return 0.5 * log_envelope(cepstrum, fs, frequencies / factor) + tilt


def minimum_phase(log_magnitude: np.ndarray, n: int) -> np.ndarray:
    """The minimum-phase frequency response [n // 2 + 1] of the log magnitude `log_magnitude`
    at the rfft bins of an n-point record, by the folded real cepstrum ([1], sec. 13.5.1)."""
    cepstrum = np.fft.irfft(log_magnitude, n)
    folded = np.zeros(n)
    folded[0] = cepstrum[0]
    half = (n + 1) // 2
    folded[1:half] = 2 * cepstrum[1:half]
    if n % 2 == 0:
        folded[n // 2] = cepstrum[n // 2]
    return np.exp(np.fft.rfft(folded))


def path_response(
    x: np.ndarray, fs: float, path: tuple[np.ndarray, float, float], whiten: bool = True
) -> np.ndarray:
    """The frequency response [L // 2 + 1] that takes `x` [C, L] through the drawn `path`
    (`drawn_path`), minimum-phase; with `whiten`, divided by `x`'s own spectral envelope
    first (module docstring), so that the output's long-term shape is the path's."""
    n = x.shape[-1]
    frequencies = np.fft.rfftfreq(n, 1 / fs)
    log_magnitude = path_log_magnitude(*path, fs, frequencies)
    if whiten:
        own = lifted(envelope_cepstrum(log_spectrum(x, fs), fs))
        log_magnitude = log_magnitude - 0.5 * log_envelope(own, fs, frequencies)
    return minimum_phase(log_magnitude, n)


def _circular(x: np.ndarray, response: np.ndarray) -> np.ndarray:
    return np.fft.irfft(np.fft.rfft(x, axis=-1) * response, x.shape[-1], axis=-1)


def filtered(x: np.ndarray, response: np.ndarray) -> np.ndarray:
    """`x` [C, L] through `response` [L // 2 + 1], circularly over the record (the record is a
    window of a running machine: no start-up transient), scaled back to `x`'s rms per channel."""
    x = np.asarray(x, dtype=np.float64)
    out = _circular(x, response)
    return out * (rms(x) / rms(out))


def filtered_with_part(
    x: np.ndarray, part: np.ndarray, response: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(`filtered` `x` [C, L], and `part` [C, L], a component of `x`, through `response` at the
    same scale): the filtered parts of a signal add up to the filtered signal."""
    x = np.asarray(x, dtype=np.float64)
    out = _circular(x, response)
    scale = rms(x) / rms(out)
    return out * scale, _circular(np.asarray(part, dtype=np.float64), response) * scale


def through_rig(x: np.ndarray, fs: float, path: tuple[np.ndarray, float, float]) -> np.ndarray:
    """`x` [C, L] whitened by its own spectral envelope and passed through the drawn `path`
    (`path_response`, `filtered`); the output has the input's rms per channel."""
    x = np.asarray(x, dtype=np.float64)
    return filtered(x, path_response(x, fs, path))


def kurtosis_quantiles(signals, points: int) -> np.ndarray:
    """RIG_QUANTILES of the kurtosis of every window of `points` points of every sample of
    `signals` [S, C, L] (each channel its own window; the windows one after the other)."""
    signals = np.asarray(signals, dtype=np.float64)
    per_sample = signals.shape[-1] // points
    windows = signals[..., : per_sample * points].reshape(-1, per_sample, points)
    return np.quantile(kurtosis(windows).reshape(-1), RIG_QUANTILES)


def _welch(x: np.ndarray, fs: float, y: np.ndarray | None = None) -> np.ndarray:
    """The Welch power spectrum of `x` [..., L] at `segment_points` (channels averaged), or the
    real part of its cross spectrum with `y` (same shape): the cross term of the spectrum of a
    sum, P(x + g y) = P(x) + 2 g Re P(x, y) + g^2 P(y), segment by segment."""
    x = np.asarray(x, dtype=np.float64)
    x = x.reshape(-1, x.shape[-1])
    nperseg = segment_points(fs, x.shape[-1])
    if y is None:
        return sps.welch(x, fs, nperseg=nperseg, axis=-1)[1].mean(axis=0)
    y = np.asarray(y, dtype=np.float64).reshape(x.shape)
    return sps.csd(x, y, fs, nperseg=nperseg, axis=-1)[1].real.mean(axis=0)


def _share(power: np.ndarray, fs: float) -> float:
    """The share of a Welch spectrum `power` [B] (bins from 0 to fs / 2) in its discrete lines:
    the bins LINE_THRESHOLD over the running median of LINE_WIDTH_HZ (`block_median_floor`,
    step 2 of the module docstring), counted by their excess over it; 0 for a silent one."""
    total = power.sum()
    if not total > 0:
        return 0.0
    step = fs / 2 / (power.size - 1)
    floor = block_median_floor(power, max(3, int(LINE_WIDTH_HZ / step)))
    return float(np.where(power > LINE_THRESHOLD * floor, power - floor, 0.0).sum() / total)


def line_share(x: np.ndarray, fs: float) -> float:
    """The share of `x`'s power ([..., L] at `fs` Hz, channels averaged) that its discrete lines
    carry (module docstring), in [0, 1)."""
    return _share(_welch(x, fs), fs)


def line_share_quantiles(signals, fs: float) -> np.ndarray:
    """RIG_QUANTILES of the `line_share` of every sample of `signals` [S, C, L] at `fs` Hz."""
    return np.quantile([line_share(sample, fs) for sample in signals], RIG_QUANTILES)


def tone_gain(tones: np.ndarray, rest: np.ndarray, fs: float, target: float) -> float:
    """The amplitude gain g on `tones` [C, L] (a sample's tonal background at the sensor) that
    gives ``rest + g tones`` the line share `target`, within TONE_GAIN_DB; 1 where the sample
    has no tones. The share rises with g as (g^2 T + R_l) / (g^2 T + R) (module docstring),
    but strong tones' leakage also lifts the running floor they are counted over, so g is
    found by bisection on the measured share (the spectrum of each g from the three Welch
    spectra of `_welch`, to GAIN_TOLERANCE_DB)."""
    if not np.any(tones):
        return 1.0
    spectra = _welch(rest, fs), _welch(rest, fs, tones), _welch(tones, fs)

    def share(gain_db: float) -> float:
        g = 10 ** (gain_db / 20)
        return _share(spectra[0] + 2 * g * spectra[1] + g * g * spectra[2], fs)

    low, high = TONE_GAIN_DB
    if share(high) <= target:
        return 10 ** (high / 20)
    if share(low) >= target:
        return 10 ** (low / 20)
    while high - low > GAIN_TOLERANCE_DB:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if share(middle) < target else (low, middle)
    return 10 ** (0.5 * (low + high) / 20)


def drawn_quantile(quantiles: np.ndarray, share: float) -> float:
    """The value at the quantile `share` (in [0, 1]) of the distribution that the rig's
    `quantiles` (at RIG_QUANTILES: its kurtosis or its line share) describe, linear between
    them."""
    return float(np.interp(share, RIG_QUANTILES, quantiles))


def snr_for_kurtosis(clean_kurtosis: float, target: float, bounds) -> float:
    """The signal-to-noise ratio (dB) at which Gaussian noise brings a signal of kurtosis
    `clean_kurtosis` to the kurtosis `target` (module docstring), within `bounds` (dB): the
    highest where the signal is no more impulsive than the target."""
    low, high = bounds
    if not clean_kurtosis - 3 > target - 3 > 0:
        return float(high if clean_kurtosis <= target else low)
    share = math.sqrt((target - 3) / (clean_kurtosis - 3))  # S / (S + N)
    return float(np.clip(10 * math.log10(share / (1 - share)), low, high))


def envelope_error_db(
    sim_cepstrum: np.ndarray, real_cepstrum: np.ndarray, fs: float, band=(0.02, 0.45)
) -> float:
    """The rms difference (dB) between two spectral envelopes (`envelope_cepstrum`, lifted
    here) over the band `band` (fractions of fs), their mean offset removed: how far the
    simulated long-term spectrum's shape is from the real one's."""
    frequencies = np.linspace(band[0] * fs, band[1] * fs, 512)
    difference = (
        10
        / math.log(10)
        * (
            log_envelope(lifted(sim_cepstrum), fs, frequencies)
            - log_envelope(lifted(real_cepstrum), fs, frequencies)
        )
    )
    return float(np.sqrt(np.mean((difference - difference.mean()) ** 2)))
