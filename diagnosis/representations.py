"""Input representations of a window of vibration signal, chosen by name.

A representation maps one window, float [C, W] in m/s^2 sampled at `fs` Hz, to a fixed-size
float32 array [C, W'] that a model reads; W' depends only on the window length W and the
representation's parameters (never on fs or the shaft speed). Every representation is
described completely by a small JSON-serializable config dict, ``{"name": ..., **parameters}``
(`Representation.config`), so a checkpoint can store it and `make_representation` rebuild it.

Every window is first z-scored per channel (mean 0, standard deviation 1 over the window), so
the spectral amplitudes below are relative to the window's rms and a sensor gain drops out.

- ``raw``: [C, W], the z-scored window.
- ``fft``: [C, W // 2 + 1], its amplitude spectrum (Hann window, single-sided peak
  amplitudes) at the rfft frequencies k fs / W Hz, k = 0 .. W // 2.
- ``envelope``: [C, W // 2 + 1], the amplitude spectrum of its Hilbert envelope (mean
  removed), optionally band-passed first, at the same frequencies.
- ``order``: [C, n_bins], the envelope spectrum at the orders ``order_axis()`` =
  linspace(0, max_order, n_bins), an order being a frequency divided by the shaft frequency
  rpm / 60 Hz.
- ``ses``: [C, n_bins], the front end of `datagen.frontend` at the same orders: the speed
  refined from the window's shaft harmonics, cepstral pre-whitening, the kurtogram's band and
  the squared envelope spectrum in units of its median (log10 with ``scale = "log"``: the
  noise floor reads 0).

``scale`` of the spectral representations: ``"log"`` (default) gives log10(amplitude + 1e-6),
amplitudes in units of the window rms (a floor at -120 dB, so a zero bin reads -6), ``"linear"``
the amplitudes themselves.

``order`` evaluates the envelope's windowed Fourier transform directly at the frequencies
order x shaft frequency (a chirp-z "zoom" FFT) rather than interpolating the FFT grid: the FFT
bins are fs / W Hz apart, a spacing in orders that changes with the speed, and interpolating
between them would misplace a line by up to half a bin. A defect line at a fixed order (BPFO,
BPFI, 2 BSF per revolution, `datagen.geometry`) then lands in the same bin at every speed.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, fields
from typing import ClassVar

import numpy as np
from scipy.signal import zoom_fft

from datagen.frontend import prewhiten, ses_orders
from datagen.signals import amplitude_spectrum, envelope, envelope_spectrum

SCALES = ("log", "linear")
LOG_FLOOR = 1e-6
"""Added to the amplitudes (units of the window rms) before the log10 of ``scale = "log"``."""


def zscore(window: np.ndarray) -> np.ndarray:
    """`window` [..., W] with mean 0 and standard deviation 1 along the last axis (a constant
    channel becomes all zeros)."""
    window = np.asarray(window, dtype=np.float64)
    centred = window - window.mean(axis=-1, keepdims=True)
    std = centred.std(axis=-1, keepdims=True)
    return centred / np.where(std > 0, std, 1.0)


@dataclass(frozen=True)
class Representation(ABC):
    """Base of the representations: the config dict, the output size and the checks against
    the sampling rate. Subclasses set `name`, their parameters as dataclass fields and
    `__call__`."""

    name: ClassVar[str]
    needs_rpm: ClassVar[bool] = False
    """True where `__call__` needs the sample's shaft speed (rpm)."""

    @property
    def config(self) -> dict:
        """``{"name": ..., **parameters}``, JSON-serializable (tuples become lists)."""
        parameters = {
            key: list(value) if isinstance(value, tuple) else value
            for key, value in asdict(self).items()
        }
        return {"name": self.name, **parameters}

    def output_length(self, window: int) -> int:
        """W' of the output [C, W'] for a window of `window` samples."""
        return window

    def check(self, fs: float, rpm: np.ndarray | None = None) -> None:  # noqa: B027 (no-op)
        """Raise ValueError if the representation cannot be computed at `fs` Hz (and, where
        `needs_rpm`, at the shaft speeds `rpm`, rev/min)."""

    @abstractmethod
    def __call__(self, window: np.ndarray, fs: float, rpm: float | None = None) -> np.ndarray:
        """The representation of `window` [C, W] (m/s^2, sampled at `fs` Hz; `rpm` the
        shaft speed in rev/min where `needs_rpm`): float32 [C, output_length(W)]."""


@dataclass(frozen=True)
class Raw(Representation):
    """The z-scored window, [C, W]."""

    name: ClassVar[str] = "raw"

    def __call__(self, window, fs, rpm=None):
        return zscore(window).astype(np.float32)


@dataclass(frozen=True)
class _Spectral(Representation):
    """A spectrum with a log or linear amplitude scale."""

    scale: str = "log"

    def __post_init__(self):
        if self.scale not in SCALES:
            raise ValueError(f"{self.name}: scale must be one of {SCALES}, got {self.scale!r}")

    def _scaled(self, amplitudes: np.ndarray) -> np.ndarray:
        if self.scale == "log":
            amplitudes = np.log10(amplitudes + LOG_FLOOR)
        return amplitudes.astype(np.float32)


@dataclass(frozen=True)
class Spectrum(_Spectral):
    """Amplitude spectrum of the z-scored window, [C, W // 2 + 1], bins k fs / W Hz."""

    name: ClassVar[str] = "fft"

    def output_length(self, window):
        return window // 2 + 1

    def __call__(self, window, fs, rpm=None):
        return self._scaled(amplitude_spectrum(zscore(window), fs)[1])


@dataclass(frozen=True)
class _Enveloped(_Spectral):
    """A spectrum of the Hilbert envelope, optionally band-passed first between band =
    (low, high) Hz (`datagen.signals.bandpass`, zero-phase 4th-order Butterworth)."""

    band: tuple[float, float] | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.band is not None:
            object.__setattr__(self, "band", tuple(float(edge) for edge in self.band))
            if len(self.band) != 2 or not 0 < self.band[0] < self.band[1]:
                raise ValueError(
                    f"{self.name}: band must be (low, high) Hz with 0 < low < high, "
                    f"got {self.band!r}"
                )

    def check(self, fs, rpm=None):
        if self.band is not None and not self.band[1] < fs / 2:
            raise ValueError(
                f"{self.name}: band {list(self.band)} Hz must lie below the Nyquist frequency "
                f"{fs / 2:g} Hz of the model's rate fs = {fs:g} Hz"
            )


@dataclass(frozen=True)
class EnvelopeSpectrum(_Enveloped):
    """Envelope spectrum of the z-scored window, [C, W // 2 + 1], bins k fs / W Hz."""

    name: ClassVar[str] = "envelope"

    def output_length(self, window):
        return window // 2 + 1

    def __call__(self, window, fs, rpm=None):
        return self._scaled(envelope_spectrum(zscore(window), fs, self.band)[1])


class _OrderAxis:
    """The order axis of the ``order`` and ``ses`` inputs: fields max_order and n_bins (of the
    dataclass that mixes this in), the output [C, n_bins] at linspace(0, max_order, n_bins)."""

    def _check_axis(self) -> None:
        if not self.max_order > 0:
            raise ValueError(f"{self.name}: max_order must be > 0, got {self.max_order!r}")
        if int(self.n_bins) != self.n_bins or self.n_bins < 2:
            raise ValueError(f"{self.name}: n_bins must be an integer >= 2, got {self.n_bins!r}")

    def order_axis(self) -> np.ndarray:
        """The orders of the output bins, [n_bins] (multiples of the shaft frequency)."""
        return np.linspace(0.0, self.max_order, self.n_bins)

    def output_length(self, window):
        return self.n_bins


@dataclass(frozen=True)
class OrderSpectrum(_OrderAxis, _Enveloped):
    """Envelope spectrum on an order axis, [C, n_bins]: bin k at order k max_order /
    (n_bins - 1), i.e. at k max_order / (n_bins - 1) x rpm / 60 Hz. Same amplitude convention
    as `datagen.signals.amplitude_spectrum` (Hann window, single-sided peak amplitude)."""

    name: ClassVar[str] = "order"
    needs_rpm: ClassVar[bool] = True
    max_order: float = 10.0
    n_bins: int = 201
    whiten: bool = False
    """Cepstral pre-whitening of the window first (`datagen.frontend.prewhiten`)."""

    def __post_init__(self):
        super().__post_init__()
        self._check_axis()

    def check(self, fs, rpm=None):
        super().check(fs)
        top = self.max_order * np.max(rpm) / 60
        if not top < fs / 2:
            raise ValueError(
                f"order: max_order {self.max_order:g} at {np.max(rpm):g} rpm is {top:g} Hz, "
                f"above the Nyquist frequency {fs / 2:g} Hz of the model's rate"
            )

    def __call__(self, window, fs, rpm=None):
        env = envelope(zscore(prewhiten(window) if self.whiten else window), fs, self.band)
        taper = np.hanning(env.shape[-1])
        tapered = (env - env.mean(axis=-1, keepdims=True)) * taper
        top = self.max_order * rpm / 60
        transform = zoom_fft(tapered, [0.0, top], m=self.n_bins, fs=fs, endpoint=True, axis=-1)
        return self._scaled(np.abs(transform) * 2 / taper.sum())


SES_UNITS = ("median", "mean")
"""``ses`` amplitudes: in units of the spectrum's median (its floor) or of the squared
envelope's mean (a modulation depth, `datagen.frontend.squared_envelope_spectrum`)."""
DEMODULATIONS = ("kurtogram", "full")
"""``ses`` demodulation bands: the kurtogram's per window and channel, or the whole band."""


@dataclass(frozen=True)
class SquaredEnvelopeOrders(_OrderAxis, _Spectral):
    """The front end's squared envelope spectrum in orders, [C, n_bins] at
    linspace(0, max_order, n_bins) (`datagen.frontend.ses_orders`): speed refined within
    +/- speed_search of the stated rpm (None, the default: the stated rpm; the per-window
    estimate is not reliable enough to be on by default, docs/experiments.md), cepstral
    pre-whitening (`whiten`), the demodulation band "kurtogram" or "full"; amplitudes in
    units of the spectrum's median or of the squared envelope's mean (`units`)."""

    name: ClassVar[str] = "ses"
    needs_rpm: ClassVar[bool] = True
    max_order: float = 10.0
    n_bins: int = 201
    speed_search: float | None = None
    whiten: bool = True
    demodulation: str = "kurtogram"
    units: str = "median"

    def __post_init__(self):
        super().__post_init__()
        self._check_axis()
        if self.speed_search is not None and not 0 < self.speed_search < 0.5:
            raise ValueError(
                f"ses: speed_search must be in (0, 0.5) or None, got {self.speed_search!r}"
            )
        if self.units not in SES_UNITS:
            raise ValueError(f"ses: units must be one of {SES_UNITS}, got {self.units!r}")
        if self.demodulation not in DEMODULATIONS:
            raise ValueError(
                f"ses: demodulation must be one of {DEMODULATIONS}, got {self.demodulation!r}"
            )

    def check(self, fs, rpm=None):
        top = self.max_order * np.max(rpm) * (1 + (self.speed_search or 0)) / 60
        if not 2 * top < fs / 2:
            raise ValueError(
                f"ses: the band for max_order {self.max_order:g} at {np.max(rpm):g} rpm "
                f"({2 * top:g} Hz wide) does not fit below the Nyquist frequency {fs / 2:g} Hz"
            )

    def __call__(self, window, fs, rpm=None):
        band = "kurtogram" if self.demodulation == "kurtogram" else None
        spectra, _, _ = ses_orders(
            window,
            fs,
            rpm,
            max_order=self.max_order,
            n_bins=self.n_bins,
            speed_search=self.speed_search,
            whiten=self.whiten,
            band=band,
            units=self.units,
        )
        if self.scale == "log":
            return np.log10(spectra + LOG_FLOOR).astype(np.float32)
        return spectra.astype(np.float32)


REPRESENTATIONS: dict[str, type[Representation]] = {
    kind.name: kind
    for kind in (Raw, Spectrum, EnvelopeSpectrum, OrderSpectrum, SquaredEnvelopeOrders)
}


def make_representation(config: str | dict | Representation) -> Representation:
    """The representation named by `config`: a name (default parameters), a config dict
    ``{"name": ..., **parameters}`` as `Representation.config` gives, or a representation
    (returned as is). Raises ValueError naming an unknown name or parameter."""
    if isinstance(config, Representation):
        return config
    if isinstance(config, str):
        config = {"name": config}
    parameters = dict(config)
    name = parameters.pop("name", None)
    if name not in REPRESENTATIONS:
        raise ValueError(f"unknown representation {name!r}; known: {', '.join(REPRESENTATIONS)}")
    kind = REPRESENTATIONS[name]
    known = {field.name for field in fields(kind)}
    unknown = sorted(set(parameters) - known)
    if unknown:
        raise ValueError(
            f"representation {name!r} has no parameter(s) {unknown}; known: {sorted(known)}"
        )
    return kind(**parameters)
