"""The signature of a vibration window: dimensionless features that say what a bearing's
signal looks like to a diagnosis front end, so that a simulated and a measured window can be
set side by side (`datagen compare`, datagen/compare.py).

Every feature is dimensionless, so a sensor's gain cancels:

- ``SES <line>``: log10 of the squared envelope spectrum in orders (`frontend.ses_orders`, in
  units of its median, the noise floor) at each characteristic order of `line_orders` (shaft
  harmonics, FTF, BPFO and BPFI with their harmonics, BPFI's shaft sidebands, BSF, 2 x BSF with
  its harmonic and cage sidebands), its largest value within `line_tolerance` of the order;
- ``kurtosis`` (Pearson's, 3 for Gaussian noise) and ``crest factor`` (peak / rms) of the
  window;
- ``power <band>``: the share of the window's power (Hann-windowed power spectrum, DC dropped)
  in each octave band below fs / 2 and the rest below them, dB re the total (the rms per band,
  squared, over the total rms squared);
- ``spectral centroid`` (a fraction of fs / 2) and ``spectral flatness`` (geometric over
  arithmetic mean of the power spectrum, dB): the power spectrum's shape.

Orders are multiples of the shaft frequency, frequencies in Hz, speeds in rev/min.

References
----------
.. [1] R. B. Randall, J. Antoni, "Rolling element bearing diagnostics - a tutorial", Mech.
   Syst. Signal Process. 25 (2011) 485-520: the squared envelope spectrum, the
   characteristic frequencies and their sidebands, kurtosis and crest factor.
"""

from __future__ import annotations

import numpy as np

from .frontend import ses_orders
from .geometry import BearingGeometry, characteristic_frequencies
from .signals import kurtosis, rms

WINDOW_REVOLUTIONS = 10
"""Shaft revolutions of a signature's window (the diagnosis default,
docs/diagnosis/training.md): the windows of `datagen compare` and of the rig's kurtosis that
`--match` reads."""
ORDER_STEP = 0.025
"""Bin spacing of the squared envelope spectrum, orders (a quarter of the 0.1-order resolution
of a 10-revolution window)."""
LINE_HALF_WIDTH = 0.15
"""Least half-width of the search around a characteristic order, orders (the Hann main lobe of
a 10-revolution window spans +/- 0.2)."""
LINE_SLIP = 0.02
"""Further half-width, a fraction of the order: real rolling elements slip 1-2 % off the
kinematic rates (Randall & Antoni 2011 [1], sec. 2.1)."""
OCTAVES = 5
"""Octave bands below fs / 2 with a share of their own; the rest of the spectrum is a sixth."""
POWER_FLOOR = 1e-12
"""Least power share or spectral value taken in log, relative: keeps an empty band finite."""


def line_orders(geometry: BearingGeometry) -> dict[str, float]:
    """The characteristic orders of `geometry` (pure rolling): name -> order (multiples of the
    shaft frequency), from `geometry.characteristic_frequencies` at 1 Hz."""
    rates = characteristic_frequencies(geometry, 1.0)
    ftf, bpfo, bpfi, bsf = rates["ftf"], rates["bpfo"], rates["bpfi"], rates["bsf"]
    return {
        "1x shaft": 1.0,
        "2x shaft": 2.0,
        "3x shaft": 3.0,
        "FTF": ftf,
        "2xFTF": 2 * ftf,
        "BPFO": bpfo,
        "2xBPFO": 2 * bpfo,
        "3xBPFO": 3 * bpfo,
        "BPFI": bpfi,
        "2xBPFI": 2 * bpfi,
        "3xBPFI": 3 * bpfi,
        "BPFI-1x": bpfi - 1,
        "BPFI+1x": bpfi + 1,
        "BSF": bsf,
        "2xBSF": 2 * bsf,
        "4xBSF": 4 * bsf,
        "2xBSF-FTF": 2 * bsf - ftf,
        "2xBSF+FTF": 2 * bsf + ftf,
    }


def line_tolerance(order: float) -> float:
    """Half-width of the search around `order`: LINE_HALF_WIDTH or LINE_SLIP x order, the
    larger (orders)."""
    return max(LINE_HALF_WIDTH, LINE_SLIP * order)


def max_order(geometry: BearingGeometry) -> float:
    """The highest order analysed: the highest line of `line_orders` plus its tolerance and one
    order of floor beyond, rounded up to a whole order."""
    top = max(line_orders(geometry).values())
    return float(np.ceil(top + line_tolerance(top) + 1))


def order_axis(geometry: BearingGeometry) -> np.ndarray:
    """The orders of the squared envelope spectrum: 0 .. `max_order` every ORDER_STEP."""
    top = max_order(geometry)
    return np.linspace(0.0, top, int(round(top / ORDER_STEP)) + 1)


def line_heights(ses: np.ndarray, orders: np.ndarray, lines: dict[str, float]) -> np.ndarray:
    """log10 of the largest value of `ses` [..., B] (in floor units, at `orders` [B]) within
    `line_tolerance` of each of `lines`, stacked on the last axis [..., len(lines)]."""
    masks = np.stack([np.abs(orders - order) <= line_tolerance(order) for order in lines.values()])
    heights = np.where(masks, ses[..., np.newaxis, :], 0.0).max(axis=-1)
    return np.log10(np.maximum(heights, POWER_FLOOR))


def band_edges(fs: float) -> np.ndarray:
    """The edges of the power bands, Hz: 0, then fs / 2 / 2**k for k = OCTAVES .. 0."""
    return np.concatenate([[0.0], fs / 2 / 2.0 ** np.arange(OCTAVES, -1, -1)])


def band_names(fs: float) -> list[str]:
    """The power features' names, low band first (``power 1500-3000 Hz``)."""
    edges = band_edges(fs)
    return [
        f"power {low:.0f}-{high:.0f} Hz" for low, high in zip(edges[:-1], edges[1:], strict=True)
    ]


def waveform_features(x: np.ndarray, fs: float) -> np.ndarray:
    """Kurtosis, crest factor, the octave power shares (dB re the total, `band_edges`), the
    spectral centroid (fraction of fs / 2) and flatness (dB) of `x` [..., W], stacked on the
    last axis [..., 4 + OCTAVES + 1] in the order of `feature_names`."""
    x = np.asarray(x, dtype=np.float64)
    x = x - x.mean(axis=-1, keepdims=True)
    crest = np.max(np.abs(x), axis=-1) / rms(x)[..., 0]
    power = np.abs(np.fft.rfft(x * np.hanning(x.shape[-1]), axis=-1))[..., 1:] ** 2
    freqs = np.fft.rfftfreq(x.shape[-1], 1 / fs)[1:]
    total = power.sum(axis=-1, keepdims=True)
    band = np.clip(np.searchsorted(band_edges(fs), freqs, side="right") - 1, 0, OCTAVES)
    shares = np.stack([power[..., band == k].sum(axis=-1) for k in range(OCTAVES + 1)], axis=-1)
    shares_db = 10 * np.log10(np.maximum(shares / total, POWER_FLOOR))
    centroid = (power * freqs).sum(axis=-1) / total[..., 0] / (fs / 2)
    relative = np.maximum(power / total, POWER_FLOOR)
    flatness = 10 * np.log10(np.exp(np.log(relative).mean(axis=-1)) / relative.mean(axis=-1))
    return np.concatenate(
        [
            np.stack([kurtosis(x), crest], axis=-1),
            shares_db,
            np.stack([centroid, flatness], axis=-1),
        ],
        axis=-1,
    )


def feature_names(geometry: BearingGeometry, fs: float) -> list[str]:
    """The names of one channel's features, in the order of `window_signature`'s columns."""
    return [
        *(f"SES {name}" for name in line_orders(geometry)),
        "kurtosis",
        "crest factor",
        *band_names(fs),
        "spectral centroid",
        "spectral flatness dB",
    ]


def window_signature(
    x: np.ndarray, fs: float, rpm: float, geometry: BearingGeometry
) -> tuple[np.ndarray, np.ndarray]:
    """The signature of one window `x` [C, W] (m/s^2 or any unit) at the nominal speed `rpm`.

    Returns (features [C, F] in the order of `feature_names`, the squared envelope spectrum
    [C, B] at `order_axis`, floor units). The front end refines the speed and picks each
    channel's band by the kurtogram (`frontend.ses_orders`)."""
    orders = order_axis(geometry)
    ses, _, _ = ses_orders(x, fs, rpm, max_order=float(orders[-1]), n_bins=orders.size)
    features = np.concatenate(
        [line_heights(ses, orders, line_orders(geometry)), waveform_features(x, fs)], axis=-1
    )
    return features, ses
