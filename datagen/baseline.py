"""Healthy-baseline mode: simulated bearing faults added to a target machine's own healthy
recordings (`datagen generate --match REAL.h5 --background REAL.h5`).

Most plants have healthy recordings of a machine and no fault recordings. In this mode the
healthy class is made of real healthy segments, and every faulty sample is a real healthy
segment plus the simulated bearing's response (the 4-DOF model's pedestal acceleration, with
its defect) passed through a transmission path and scaled to a drawn ratio to the segment's rms
(`background.ratio_db`). The nearest published work injects phenomenological fault patterns
into real healthy signals (Wang, Taal & Fink, IEEE Transactions on Instrumentation and
Measurement, 2021); here the fault comes from the dynamic model.

The path is estimated from the healthy recordings themselves, output-only: the spectral
envelope of an all-pole (AR, linear-prediction) fit, 1 / A(z), whose poles sit at the housing's
resonances as the machine's broadband excitation shows them (`ar_path`; the autocorrelation
method of linear prediction, Makhoul, "Linear prediction: a tutorial review", Proc. IEEE 63
(1975) 561, eq. 37-38, on a Welch-averaged spectrum so that the machine's tones do not capture
the poles). `path = "drawn"` uses the generator's drawn resonances instead.

Each sample takes its segment's stated speed (`speed = "segment"`, the default) or runs at a
speed drawn from the config's range (`speed = "drawn"`), as the plain generator's do, its real
segment moved to that speed (`at_speed`): the lines locked to the shaft (its harmonics) move
with it, what sits at fixed frequencies (the supply's and the drive's lines, the structure's
resonances, broadband noise) stays. A background recorded at one speed then teaches the
healthy class at every speed of the range; kept at its own speed, a network may learn
"healthy" as the fixed-frequency lines at the orders they take at that one speed. `drawn` is
not the default: on the development rigs, whose healthy recordings all run at one speed, it
scored lower (docs/experiments.md, healthy-baseline mode).

Which healthy segments are used is decided once (`choose_segments`), so that none of them can
reach a test set: with a single healthy recording (CWRU has one) it is split in time, its first
half used and its second held out; with several, the given recordings (default: the first half
of them by id) are used and the others held out. The used sample indices are recorded in the
output file (`BASELINE_ATTR`), and `diagnosis transfer` keeps them out of its test set.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import linalg
from scipy import signal as sps

from .background import uniform_draw
from .conditions import SENSOR_CONDITIONS, no_conditions
from .faults import HEALTHY
from .frontend import FLOOR_WIDTH_HZ, SPEED_HARMONICS, block_median_floor, refine_speed
from .io import DatasetError, file_sha256, open_hdf5, read_dataset, read_signals
from .signals import rms

AR_ORDER = 24
"""Poles of the path estimate: room for about a dozen resonances in the band."""
WELCH_SEGMENT = 512
"""Points per Welch segment of the spectrum the AR fit is made on (smooths the machine's tones
out of the envelope)."""
BASELINE_ATTR = "healthy_baseline"
"""Root attribute (JSON) of a healthy-baseline dataset: which real file and samples it used."""
PATHS = ("estimated", "drawn")
SPEEDS = ("segment", "drawn")
"""The samples' speed in the healthy-baseline mode; the first is the default."""
LINE_HEIGHT = 3.0
"""A shaft-locked line (`at_speed`): a bin at least this many times the local median of the
amplitude spectrum (Rayleigh-distributed noise passes it in about 0.2 % of its bins)."""
LINE_SPREAD = 0.002
"""Half-width of the bins searched around shaft harmonic k, as a fraction of k x the shaft
frequency (at least one bin): room for the speed's slow fluctuation (config: up to 0.5 %)."""


class BaselineError(ValueError):
    """A `--background` file or recording choice that cannot be used; the message names it."""


@dataclass(frozen=True)
class HealthyBaseline:
    """The real healthy segments of one target machine and the path estimated from them.

    file, sha256: the real dataset file; recordings: the healthy recording ids used;
    samples: the file's sample indices used (the only ones read); held_out: the healthy
    samples left for testing; split: "time" (one recording, split in time) or "recording";
    runs: the used samples joined into runs of consecutive samples of one recording, each
    float32 [C, L_run] in the file's units (a simulated sample's segment is cut from a run at
    any offset, so that segments overlap samples and no two are alike); run_samples: the
    file's sample index at the start of each run's samples; run_rpm: each run's shaft speed
    (rpm); run_offset: its start in its recording (s); path: "estimated" or "drawn"; ar: the
    estimated path's denominator A(z) (a[0] = 1), None where drawn; speed: "segment" (the
    samples take their segment's speed) or "drawn" (each segment moved to its sample's drawn
    speed, `at_speed`)."""

    file: str
    sha256: str
    recordings: tuple
    samples: tuple[int, ...]
    held_out: tuple[int, ...]
    split: str
    runs: tuple[np.ndarray, ...]
    run_samples: tuple[tuple[int, ...], ...]
    run_rpm: tuple[float, ...]
    run_offset: tuple[float, ...]
    path: str
    ar: np.ndarray | None
    speed: str = SPEEDS[0]

    def segment(self, rng: np.random.Generator, length: int) -> tuple[np.ndarray, int, int]:
        """A segment of `length` points at a uniform position among all the runs' positions:
        (float64 [C, length], run index, start within the run)."""
        usable = np.array([run.shape[-1] - length + 1 for run in self.runs])
        position = int(rng.integers(usable.sum()))
        which = int(np.searchsorted(np.cumsum(usable), position, side="right"))
        start = position - int(usable[:which].sum())
        return self.runs[which][:, start : start + length].astype(float), which, start

    def record(self) -> dict:
        """The JSON record stored with the generated file (`BASELINE_ATTR`)."""
        return {
            "file": self.file,
            "sha256": self.sha256,
            "recordings": [recording_text(r) for r in self.recordings],
            "samples": list(self.samples),
            "held_out": list(self.held_out),
            "split": self.split,
            "path": self.path,
            "speed": self.speed,
            "ar_order": None if self.ar is None else len(self.ar) - 1,
        }


@dataclass(frozen=True)
class Placement:
    """Where a sample sits on the baseline (`place`): its real segment float64 [C, L], moved to
    the sample's speed, in the file's units; the sample's shaft speed `rpm` (rev/min); the
    ratio of the simulated bearing's rms to the segment's, `ratio_db` (dB); and what the
    sample records of it (`baseline_sample`, `baseline_offset_s`, `background_rms`)."""

    segment: np.ndarray
    rpm: float
    ratio_db: float
    conditions: dict[str, float]


def place(
    baseline: HealthyBaseline,
    seed: int,
    index: int,
    fs: float,
    length: int,
    ratio_db: tuple[float, float],
    rpm: float,
) -> Placement:
    """The real segment of sample `index` of a dataset of seed `seed`: `length` points at a
    random position of the baseline's runs, drawn from a stream of its own (spawn key
    (index, 2)) with the ratio in `ratio_db` (``background.ratio_db``); moved to the
    sample's drawn speed `rpm` (its own speed refined from its shaft comb within +/- 8 %,
    the stated one where none is found) or, with ``speed = "segment"``, giving the sample
    its speed."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, 2)))
    segment, which, start = baseline.segment(rng, length)
    ratio = uniform_draw(rng, ratio_db)
    if baseline.speed == "drawn":  # the segment moved to the drawn speed (at_speed)
        own_rpm = refine_speed(segment, fs, baseline.run_rpm[which]).rpm
        segment = at_speed(segment, fs, own_rpm, rpm)
    else:
        rpm = baseline.run_rpm[which]
    first, per_sample = baseline.run_samples[which], baseline.runs[which].shape[-1]
    conditions = {
        "baseline_sample": float(first[start * len(first) // per_sample]),
        "baseline_offset_s": baseline.run_offset[which] + start / fs,
        "background_rms": float(np.mean(rms(segment))),
    }
    return Placement(segment, rpm, ratio, conditions)


def on_segment(
    baseline: HealthyBaseline,
    placement: Placement,
    bearing: np.ndarray | None,
    conditions: dict[str, float] | None,
) -> tuple[np.ndarray, dict[str, float]]:
    """A sample's signal and conditions on its real segment: healthy (`bearing` None), the
    segment itself, no drawn quantity describing it; faulty, the segment plus the bearing's
    simulated response `bearing` [C, L] at the sensor (through the baseline's path:
    `apply_path` with `baseline.ar`, or the drawn resonances) scaled to
    `placement.ratio_db` over the segment's rms, with the sample's drawn `conditions`. No
    noise or sensor gain is added: the real segment carries its own (their conditions NaN),
    and with the estimated path neither are the drawn resonances (NaN)."""
    segment = placement.segment
    if bearing is None:
        conditions = no_conditions() | {"rpm": placement.rpm}
        signal = segment
    else:
        scale = rms(segment) / rms(bearing) * 10 ** (placement.ratio_db / 20)
        signal = segment + bearing * scale
        conditions["background_ratio_db"] = placement.ratio_db
        unused = list(SENSOR_CONDITIONS)
        if baseline.ar is not None:  # the drawn resonances are not the path
            unused += [name for name in conditions if name.endswith("resonances")]
            unused += [name for name in conditions if name.startswith("resonance_")]
        for name in unused:
            conditions[name] = np.nan
    conditions.update(placement.conditions)
    return signal, conditions


def recording_text(value) -> str:
    """A recording id as text: 97.0 and "97" read alike."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return f"{number:g}" if number.is_integer() else str(value)


def recording_names(attrs) -> dict[str, object]:
    """Name -> recording id of the recordings an imported dataset file lists in its root
    attribute ``recordings`` (JSON, `diagnosis.importers.write_recordings`): each one's
    ``source`` (its file, e.g. ``normal_0_97.mat``) and, where a manifest gave it a text id
    such as ``B_1000``, that text (``name``)."""
    names = {}
    for entry in json.loads(attrs.get("recordings", "[]")):
        if entry.get("recording") is None:
            continue
        for key in ("source", "name"):
            if entry.get(key):
                names[str(entry[key])] = entry["recording"]
    return names


def ar_path(x: np.ndarray, fs: float, order: int = AR_ORDER) -> np.ndarray:
    """Denominator A(z) of the all-pole fit 1 / A(z) to the power spectrum of `x` ([..., L]
    segments, averaged; `fs` Hz): Yule-Walker equations on the autocorrelation of the
    Welch-averaged spectrum (Makhoul 1975, eq. 37-38). Returns a [order + 1], a[0] = 1."""
    x = np.asarray(x, dtype=float).reshape(-1, np.shape(x)[-1])
    _, power = sps.welch(x, fs, nperseg=min(WELCH_SEGMENT, x.shape[-1]), axis=-1)
    autocorrelation = np.fft.irfft(power.mean(axis=0))[: order + 1]
    coefficients = linalg.solve_toeplitz(autocorrelation[:order], -autocorrelation[1:])
    return np.concatenate([[1.0], coefficients])


def path_peak(a: np.ndarray, fs: float, band: tuple[float, float] | None = None) -> float:
    """Frequency, Hz, of the largest gain of the path 1 / A(z) (within `band`, Hz)."""
    freqs, response = sps.freqz([1.0], a, worN=8192, fs=fs)
    mask = np.ones(freqs.size, bool) if band is None else (freqs >= band[0]) & (freqs <= band[1])
    return float(freqs[mask][np.argmax(np.abs(response[mask]))])


def at_speed(segment: np.ndarray, fs: float, rpm: float, target_rpm: float) -> np.ndarray:
    """`segment` [C, L] of a machine running at `rpm` as it would read at `target_rpm`: its
    shaft-locked lines moved, the rest kept.

    A shaft-locked line is a bin of the segment's spectrum within LINE_SPREAD of a shaft
    harmonic k x rpm / 60 (k = 1 .. SPEED_HARMONICS, the speed comb's: higher up, the bins
    searched would cover most of the spectrum and take resonance peaks for lines) whose
    amplitude (channels summed) is at least LINE_HEIGHT times the local median; each such
    bin's complex amplitude moves to k x target_rpm / 60 (the bin at its frequency x
    target_rpm / rpm; above fs / 2 it is dropped), every other bin stays. A harmonic's
    amplitude is kept as it is: how it grows with speed (an unbalance's as the square) is
    the machine's, not known from one speed.
    Returns float64 [C, L]; the segment itself where the speeds are equal."""
    x = np.asarray(segment, dtype=np.float64)
    if target_rpm == rpm:
        return x
    n = x.shape[-1]
    spectrum = np.fft.rfft(x, axis=-1)
    step = fs / n
    amplitude = np.abs(spectrum).sum(axis=0)
    floor = block_median_floor(amplitude, max(3, int(FLOOR_WIDTH_HZ / step)))
    shaft = rpm / 60
    bins = np.arange(amplitude.size)
    nearest = np.rint(bins * step / shaft)  # the harmonic each bin is nearest to
    spread = np.maximum(1.0, LINE_SPREAD * nearest * shaft / step)
    locked = (
        (nearest >= 1)
        & (nearest <= SPEED_HARMONICS)
        & (np.abs(bins - nearest * shaft / step) <= spread)
        & (amplitude >= LINE_HEIGHT * floor)
    )
    moved = np.rint(bins[locked] * target_rpm / rpm).astype(np.int64)
    kept = moved < amplitude.size
    out = np.where(locked, 0, spectrum)
    np.add.at(out, (slice(None), moved[kept]), spectrum[:, locked][:, kept])
    return np.fft.irfft(out, n, axis=-1)


def apply_path(x: np.ndarray, a: np.ndarray) -> np.ndarray:
    """`x` [..., L] through 1 / A(z), started in the steady state of its first value."""
    initial = sps.lfilter_zi([1.0], a) * x[..., :1]
    return sps.lfilter([1.0], a, x, axis=-1, zi=initial)[0]


def choose_segments(
    labels: np.ndarray,
    label_names: list[str],
    recording: np.ndarray,
    offset: np.ndarray,
    wanted=None,
    where: str = "--background",
) -> tuple[list[int], list[int], tuple, str]:
    """(used sample indices, held-out healthy sample indices, used recording ids, split).

    `recording`, `offset`: each sample's recording id and start in its recording (s);
    `wanted`: recording ids to use (None: the rule of the module docstring). Raises
    BaselineError naming `where` when the file has no healthy class, a wanted id is not a
    healthy recording, or nothing healthy would be left to test."""
    if HEALTHY not in label_names or not np.any(labels == label_names.index(HEALTHY)):
        raise BaselineError(
            f"{where}: no '{HEALTHY}' samples (labels {', '.join(label_names)}); the "
            "healthy-baseline mode needs healthy recordings of the target machine"
        )
    healthy = np.flatnonzero(labels == label_names.index(HEALTHY))
    ids = list(dict.fromkeys(recording[healthy].tolist()))
    if wanted is not None:
        known = {recording_text(i): i for i in ids}
        unknown = [w for w in wanted if recording_text(w) not in known]
        if unknown:
            raise BaselineError(
                f"{where}: --background-recordings {', '.join(map(str, unknown))}: not "
                "healthy recordings of the file (healthy: "
                f"{', '.join(map(recording_text, ids))})"
            )
        chosen = [known[recording_text(w)] for w in dict.fromkeys(wanted)]
    else:
        chosen = sorted(ids)[: max(1, len(ids) // 2)]
    if len(ids) == 1:  # one healthy recording: its first half in time, the rest held out
        order = healthy[np.argsort(offset[healthy], kind="stable")]
        if order.size < 2:
            raise BaselineError(
                f"{where}: its one healthy recording ({recording_text(ids[0])}) has a single "
                "sample, which "
                "cannot be split into background and test segments; import shorter samples"
            )
        half = order.size // 2
        return sorted(order[:half].tolist()), sorted(order[half:].tolist()), tuple(ids), "time"
    if set(chosen) == set(ids):
        raise BaselineError(
            f"{where}: --background-recordings would use every healthy recording "
            f"({', '.join(map(recording_text, ids))}) as background, and they would also be "
            "tested; "
            "leave at least one out"
        )
    used = [int(i) for i in healthy if recording[i] in set(chosen)]
    held_out = [int(i) for i in healthy if recording[i] not in set(chosen)]
    return used, held_out, tuple(chosen), "recording"


def load_healthy_baseline(
    path: str | Path,
    fs: float,
    geometry,
    channels,
    length: int,
    recordings=None,
    path_kind: str = "estimated",
    speed: str = SPEEDS[0],
) -> HealthyBaseline:
    """The healthy baseline of the real dataset file `path` for a simulation at `fs` Hz of the
    bearing `geometry` on `channels`, samples of `length` points, the path `path_kind` and
    the samples' `speed` (`SPEEDS`). Reads the signals of the used samples only. Raises
    BaselineError naming the file for another rate, bearing or channels, samples shorter
    than `length`, or a choice `choose_segments` refuses."""
    where = f"--background {path}"
    if path_kind not in PATHS:
        raise BaselineError(f"{where}: path {path_kind!r} is not one of {', '.join(PATHS)}")
    if speed not in SPEEDS:
        raise BaselineError(f"{where}: speed {speed!r} is not one of {', '.join(SPEEDS)}")
    try:
        data = read_dataset(path, load_signals=False)
    except DatasetError as error:
        raise BaselineError(f"--background: {error}") from None
    if data.fs != fs:
        raise BaselineError(f"{where}: sampled at {data.fs:g} Hz, the simulation at {fs:g} Hz")
    if data.bearing != geometry:
        raise BaselineError(
            f"{where}: bearing {data.bearing.name!r} is not the simulated {geometry.name!r}"
        )
    missing = [name for name in channels if name not in data.channels]
    if missing:
        raise BaselineError(
            f"{where}: no channel {', '.join(missing)} (file: {', '.join(data.channels)})"
        )
    if data.shape[2] < length:
        raise BaselineError(
            f"{where}: samples of {data.shape[2]} points, shorter than the simulated {length}"
        )
    for name in ("recording", "offset_s", "rpm"):
        if name not in data.conditions:
            raise BaselineError(
                f"{where}: no condition {name!r}; expected a file of `diagnosis import`"
            )
    if recordings is not None:  # a recording's file or text id stands for its id
        names = recording_names(data.attrs)
        recordings = [names.get(str(wanted), wanted) for wanted in recordings]
    used, held_out, ids, split = choose_segments(
        data.labels,
        data.label_names,
        data.conditions["recording"][0],
        data.conditions["offset_s"][0],
        recordings,
        where,
    )
    rows = [data.channels.index(name) for name in channels]
    recording = data.conditions["recording"][0]
    offset = data.conditions["offset_s"][0]
    sample_seconds = data.shape[2] / fs
    runs, run_samples = [], []
    with open_hdf5(path) as file:
        for index in sorted(used, key=lambda i: (recording_text(recording[i]), offset[i])):
            signal = read_signals(file["signals"], index, index + 1, str(path))[0][rows]
            last = run_samples[-1][-1] if run_samples else None
            if (
                last is not None
                and recording[last] == recording[index]
                and np.isclose(offset[index], offset[last] + sample_seconds)
            ):
                runs[-1].append(signal)
                run_samples[-1].append(index)
            else:
                runs.append([signal])
                run_samples.append([index])
    joined = tuple(np.concatenate(parts, axis=-1).astype(np.float32) for parts in runs)
    ar = None
    if path_kind == "estimated":
        ar = ar_path(np.concatenate([run.reshape(-1, run.shape[-1]) for run in joined], 1), fs)
    return HealthyBaseline(
        file=Path(path).name,
        sha256=file_sha256(path),
        recordings=ids,
        samples=tuple(sorted(used)),
        held_out=tuple(held_out),
        split=split,
        runs=joined,
        run_samples=tuple(tuple(indices) for indices in run_samples),
        run_rpm=tuple(float(data.conditions["rpm"][0][indices[0]]) for indices in run_samples),
        run_offset=tuple(float(offset[indices[0]]) for indices in run_samples),
        path=path_kind,
        ar=ar,
        speed=speed,
    )


def baseline_samples(attrs: dict) -> dict | None:
    """The healthy-baseline record of a generated file's root attributes, or None."""
    text = attrs.get(BASELINE_ATTR)
    return None if text is None else json.loads(text)
