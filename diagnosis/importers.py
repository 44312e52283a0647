"""Importers of real measured vibration data into dataset files (`datagen.io`).

A reader turns each source file into a `Recording` (one accelerometer signal in m/s^2, its rate,
label, shaft speed, recording id and further conditions); `write_recordings` cuts recordings
into fixed-length samples and writes them as one dataset file, keeping the recording id of every
sample in the condition ``recording`` so that ``--split by-condition --split-condition recording
--split-bins 0`` never puts parts of one recording on both sides.

Sources: the CWRU Bearing Data Center 12 kHz drive-end set (`read_cwru_file`, `import_cwru`)
and the MFPT Society fault data (`read_mfpt_file`, `import_mfpt`); see
/work/shared/realdata/README.md for their provenance. Any file that cannot be read (not a
MATLAB file, truncated, a Git LFS pointer, a missing variable, an unknown name) raises
`ImportFileError` naming it, and nothing is written.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.io

from datagen.geometry import BearingGeometry, bearing
from datagen.io import read_dataset, write_dataset

from .data import resample

STANDARD_GRAVITY = 9.80665
"""m/s^2 per g: the data sets store acceleration in g."""
LABEL_NAMES = ("healthy", "inner", "outer", "ball")
"""Label order of imported files (the generator's names, so models match classes by name)."""
INCH = 0.0254

CWRU_FS = 12000.0
"""Rate of the CWRU 12 kHz drive-end fault files, Hz."""
CWRU_NORMAL_FS = 48000.0
"""Rate of the CWRU normal (healthy) baseline files, Hz: they are 48 kHz recordings (README)."""
CWRU_NOMINAL_RPM = {0: 1797.0, 1: 1772.0, 2: 1750.0, 3: 1730.0}
"""Nominal shaft speed per motor load (hp), used where a file has no measured speed."""
CWRU_LABELS = {"B": "ball", "IR": "inner", "OR": "outer"}
CWRU_NAME = re.compile(
    r"^(?:12k_Drive_End_(?P<kind>B|IR|OR)(?P<mils>\d{3})(?:@(?P<clock>\d{1,2}))?|normal)"
    r"_(?P<hp>\d)_(?P<number>\d+)\.mat$"
)
CWRU_SOURCE = "CWRU Bearing Data Center, 12 kHz drive-end data"
CWRU_CITATION = (
    "Case Western Reserve University Bearing Data Center, "
    "https://engineering.case.edu/bearingdatacenter"
)

MFPT_BEARING = BearingGeometry("MFPT NICE", 8, 0.235 * INCH, 1.245 * INCH, 0.0)
"""The NICE bearing of the MFPT rig: 8 rollers of 0.235 in on a 1.245 in pitch circle."""
MFPT_LABELS = {"InnerRaceFault": "inner", "OuterRaceFault": "outer"}
MFPT_NAME = re.compile(r"^(?P<kind>InnerRaceFault|OuterRaceFault)_vload_(?P<k>\d+)\.mat$")
MFPT_SOURCE = "MFPT Society bearing fault data"
MFPT_CITATION = (
    "Society for Machinery Failure Prevention Technology, condition based maintenance fault "
    "database (data by Eric Bechhoefer), CC BY-NC-SA 4.0"
)

_LFS_POINTER = b"version https://git-lfs"


class ImportFileError(ValueError):
    """A source file that cannot be imported; the message names it."""


@dataclass(frozen=True)
class Recording:
    """One measured signal.

    signal: 1-D acceleration, m/s^2; fs: its rate, Hz; label: a class name; rpm: shaft speed;
    recording: an id unique within the import; conditions: further name -> (value, units),
    constant over the recording; source: where it came from (e.g. the file name)."""

    signal: np.ndarray
    fs: float
    label: str
    rpm: float
    recording: int
    conditions: dict[str, tuple[float, str]] = field(default_factory=dict)
    source: str = ""


def _toml_value(value) -> str:
    """A TOML value: JSON strings, numbers and arrays of them are valid TOML."""
    return json.dumps(value)


def write_recordings(
    path: str | Path,
    recordings: Sequence[Recording],
    *,
    bearing: BearingGeometry,
    source: str,
    length: int | None = None,
    label_names: Sequence[str] = LABEL_NAMES,
    channel: str = "y",
    extra_attrs: dict | None = None,
) -> Path:
    """Cut each recording into consecutive samples of `length` points (default: 1 s; the
    remainder is dropped) and write them atomically as a dataset file of shape [N, 1, length].
    The channel is named `channel`, by default "y", the simulator's vertical (load-direction)
    pedestal channel: CWRU's accelerometers sit at 12 o'clock on the housing, so a model
    trained on simulated "y" signals reads them by name.

    Conditions per sample: ``recording`` (id), ``rpm``, ``offset_s`` (start of the sample in its
    recording) and each recording's own conditions (NaN where a recording lacks one). Root
    attributes: ``source``, ``recordings`` (JSON: id, source, label, samples per recording)
    and `extra_attrs`. All recordings must share one rate."""
    if not recordings:
        raise ValueError(f"{path}: no recordings to write")
    rates = sorted({float(r.fs) for r in recordings})
    if len(rates) != 1:
        raise ValueError(f"{path}: recordings have different rates {rates} Hz; resample first")
    fs = rates[0]
    length = round(fs) if length is None else int(length)
    if length < 1:
        raise ValueError(f"sample length must be >= 1 point, got {length}")
    ids = [r.recording for r in recordings]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{path}: recording ids must be unique, got {ids}")
    label_names = list(label_names)
    units: dict[str, str] = {"recording": "1", "rpm": "rpm", "offset_s": "s"}
    for r in recordings:
        if r.label not in label_names:
            raise ValueError(f"{r.source or r.recording}: label {r.label!r} not in {label_names}")
        for name, (_, unit) in r.conditions.items():
            if units.setdefault(name, unit) != unit:
                raise ValueError(
                    f"{r.source or r.recording}: condition {name!r} in {unit!r}, "
                    f"elsewhere in {units[name]!r}"
                )

    pieces, labels, rows, summary = [], [], [], []
    for r in recordings:
        signal = np.asarray(r.signal, dtype=np.float64)
        count = signal.size // length
        if signal.ndim != 1 or count == 0:
            raise ValueError(
                f"{r.source or r.recording}: need a 1-D signal of at least {length} points, "
                f"got shape {signal.shape}"
            )
        pieces.append(signal[: count * length].reshape(count, 1, length))
        labels += [label_names.index(r.label)] * count
        values = {name: value for name, (value, _) in r.conditions.items()}
        values.update(recording=r.recording, rpm=r.rpm)
        for index in range(count):
            rows.append({**values, "offset_s": index * length / fs})
        summary.append(
            {"recording": r.recording, "source": r.source, "label": r.label, "samples": count}
        )
    conditions = {
        name: (np.array([row.get(name, np.nan) for row in rows], dtype=np.float64), unit)
        for name, unit in units.items()
    }
    config = "\n".join(
        [
            "[import]",
            f"source = {_toml_value(source)}",
            f"length = {length}",
            f"fs = {fs!r}",
            f"files = {_toml_value([r.source for r in recordings])}",
            "",
        ]
    )
    return write_dataset(
        path,
        np.concatenate(pieces),
        fs=fs,
        labels=np.array(labels, dtype=np.int32),
        label_names=label_names,
        channels=[channel],
        conditions=conditions,
        config_toml=config,
        bearing=bearing,
        extra_attrs={"source": source, "recordings": json.dumps(summary), **(extra_attrs or {})},
    )


def summary_line(path: str | Path) -> str:
    """'wrote PATH: N samples of L points at FS Hz from K recordings (counts of the classes
    present)'."""
    data = read_dataset(path, load_signals=False)
    n_samples, _, length = data.shape
    counts = np.bincount(data.labels, minlength=len(data.label_names))
    classes = ", ".join(
        f"{n} {name}" for name, n in zip(data.label_names, counts, strict=True) if n
    )
    n_recordings = np.unique(data.conditions["recording"][0]).size
    return (
        f"wrote {path}: {n_samples} samples of {length} points at {data.fs:g} Hz from "
        f"{n_recordings} recordings ({classes})"
    )


def _load_mat(path: Path) -> dict:
    """The variables of a MATLAB file (squeezed; structs as attribute objects)."""
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(_LFS_POINTER))
    except OSError as error:
        raise ImportFileError(f"{path}: cannot read: {error}") from None
    if head == _LFS_POINTER:
        raise ImportFileError(f"{path}: is a Git LFS pointer, not the data (run git lfs pull)")
    try:
        return scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except Exception as error:  # scipy's parser fails on damaged files with many error types
        raise ImportFileError(f"{path}: not a readable MATLAB file (truncated?): {error}") from None


def _signal(path: Path, value, name: str) -> np.ndarray:
    """`value` as a finite 1-D float64 signal, or ImportFileError."""
    signal = np.asarray(value)
    if signal.ndim != 1 or signal.size < 2 or signal.dtype.kind not in "iuf":
        raise ImportFileError(
            f"{path}: variable {name!r} is not a 1-D numeric signal "
            f"(shape {signal.shape}, dtype {signal.dtype})"
        )
    signal = signal.astype(np.float64)
    if not np.all(np.isfinite(signal)):
        raise ImportFileError(f"{path}: variable {name!r} holds NaN or infinite values")
    return signal


def _pick(path: Path, variables: dict, pattern: str, number: int, what: str) -> str | None:
    """The variable matching `pattern` (a regex with one {number} slot): the file's own
    number if several match; None if none does."""
    found = sorted(k for k in variables if re.fullmatch(pattern.format(number=r"\d+"), k))
    own = [k for k in found if re.fullmatch(pattern.format(number=f"0*{number}"), k)]
    if len(own) == 1 or len(found) == 1:
        return (own or found)[0]
    if found:
        raise ImportFileError(f"{path}: several {what} variables {found}, none of file {number}")
    return None


def read_cwru_file(path: str | Path, *, normal_fs: float = CWRU_NORMAL_FS) -> Recording:
    """One CWRU 12 kHz drive-end file (name ``12k_Drive_End_<B|IR|OR><mils>[@<clock>]_<hp>_<no>``
    or ``normal_<hp>_<no>``) as a 12 kHz recording of the drive-end accelerometer in m/s^2.

    Normal files are taken to be sampled at `normal_fs` (48 kHz in this set, README) and are
    resampled to 12 kHz with `resample_poly`'s anti-aliasing FIR. Conditions: ``load_hp``,
    ``fault_size_in`` (0 for healthy) and ``clock`` (outer-race position, NaN elsewhere)."""
    path = Path(path)
    match = CWRU_NAME.match(path.name)
    if match is None:
        raise ImportFileError(
            f"{path}: unknown CWRU file name (expected 12k_Drive_End_<B|IR|OR><mils>"
            "[@<clock>]_<hp>_<no>.mat or normal_<hp>_<no>.mat)"
        )
    load, number = int(match["hp"]), int(match["number"])
    if load not in CWRU_NOMINAL_RPM:
        raise ImportFileError(f"{path}: load {load} hp not in {sorted(CWRU_NOMINAL_RPM)}")
    variables = _load_mat(path)
    name = _pick(path, variables, r"X{number}_DE_time", number, "drive-end")
    if name is None:
        raise ImportFileError(f"{path}: no drive-end signal variable X<nnn>_DE_time")
    signal = _signal(path, variables[name], name) * STANDARD_GRAVITY
    rpm_name = _pick(path, variables, r"X{number}RPM", number, "speed")
    rpm = CWRU_NOMINAL_RPM[load] if rpm_name is None else float(variables[rpm_name])
    if match["kind"] is None:
        label, size, fs = "healthy", 0.0, float(normal_fs)
    else:
        label, size, fs = CWRU_LABELS[match["kind"]], int(match["mils"]) / 1000, CWRU_FS
    clock = float(match["clock"]) if match["clock"] else np.nan
    return Recording(
        signal=resample(signal, fs, CWRU_FS),
        fs=CWRU_FS,
        label=label,
        rpm=rpm,
        recording=number,
        conditions={
            "load_hp": (float(load), "hp"),
            "fault_size_in": (size, "in"),
            "clock": (clock, "h"),
            "fs_original": (fs, "Hz"),
        },
        source=path.name,
    )


def read_mfpt_file(path: str | Path, recording: int, source: str | None = None) -> Recording:
    """One MFPT file ``<InnerRaceFault|OuterRaceFault>_vload_<k>.mat`` (struct ``bearing``:
    ``gs`` signal in g, ``sr`` rate, ``rate`` shaft Hz, ``load`` lbs) as a recording with the
    id `recording`, its source `source` (default: the file name). Conditions: ``load_lbs``."""
    path = Path(path)
    match = MFPT_NAME.match(path.name)
    if match is None:
        raise ImportFileError(
            f"{path}: unknown MFPT file name (expected "
            "<InnerRaceFault|OuterRaceFault>_vload_<k>.mat)"
        )
    struct = _load_mat(path).get("bearing")
    missing = [f for f in ("gs", "sr", "rate", "load") if not hasattr(struct, f)]
    if missing:
        raise ImportFileError(f"{path}: no struct 'bearing' with fields {', '.join(missing)}")
    try:
        fs, shaft_hz, load = (float(getattr(struct, f)) for f in ("sr", "rate", "load"))
    except (TypeError, ValueError):
        raise ImportFileError(f"{path}: bearing.sr, .rate and .load must be numbers") from None
    if not (fs > 0 and shaft_hz > 0):
        raise ImportFileError(f"{path}: bearing.sr and bearing.rate must be > 0")
    return Recording(
        signal=_signal(path, struct.gs, "bearing.gs") * STANDARD_GRAVITY,
        fs=fs,
        label=MFPT_LABELS[match["kind"]],
        rpm=60 * shaft_hz,
        recording=recording,
        conditions={"load_lbs": (load, "lbf")},
        source=path.name if source is None else source,
    )


def _mat_files(directory: Path, recursive: bool) -> list[Path]:
    if not directory.is_dir():
        raise ImportFileError(f"{directory}: not a directory")
    files = sorted(directory.rglob("*.mat") if recursive else directory.glob("*.mat"))
    if not files:
        raise ImportFileError(f"{directory}: no .mat files")
    return files


def import_cwru(
    directory: str | Path,
    out: str | Path,
    *,
    length: int | None = None,
    normal_fs: float = CWRU_NORMAL_FS,
) -> Path:
    """Every ``*.mat`` file of a CWRU 12 kHz drive-end directory as one dataset file at
    12 kHz; recording id = the file number."""
    recordings = [
        read_cwru_file(file, normal_fs=normal_fs) for file in _mat_files(Path(directory), False)
    ]
    return write_recordings(
        out,
        recordings,
        bearing=bearing("6205"),
        source=CWRU_SOURCE,
        length=length,
        extra_attrs={"citation": CWRU_CITATION},
    )


def import_mfpt(directory: str | Path, out: str | Path, *, length: int | None = None) -> Path:
    """Every ``*.mat`` file under an MFPT directory (subfolders included, e.g. train_data/ and
    test_data/) as one dataset file; recording ids 1, 2, ... in sorted path order (the
    ``recordings`` attribute maps them to files)."""
    directory = Path(directory)
    recordings = [
        read_mfpt_file(file, index, source=str(file.relative_to(directory)))
        for index, file in enumerate(_mat_files(directory, True), start=1)
    ]
    return write_recordings(
        out,
        recordings,
        bearing=MFPT_BEARING,
        source=MFPT_SOURCE,
        length=length,
        extra_attrs={"citation": MFPT_CITATION},
    )
