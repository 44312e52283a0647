"""Importers of real measured vibration data into dataset files (`datagen.io`).

A reader turns each source file into a `Recording` (one accelerometer signal in m/s^2, its rate,
label, shaft speed, recording id and further conditions); `write_recordings` cuts recordings
into fixed-length samples and writes them as one dataset file, keeping the recording id of every
sample in the condition ``recording`` so that ``--split by-condition --split-condition recording
--split-bins 0`` never puts parts of one recording on both sides.

Sources: the CWRU Bearing Data Center 12 kHz drive-end set (`read_cwru_file`, `import_cwru`)
and the MFPT Society fault data (`read_mfpt_file`, `import_mfpt`; data by Eric Bechhoefer /
MFPT Society, CC BY-NC-SA 4.0); the CWRU excerpt's provenance is in data/README.md. Any file
that cannot be read (not a MATLAB file, truncated, a Git LFS pointer, a missing variable, an
unknown name) raises
`ImportFileError` naming it, and nothing is written.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import math
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import scipy.io

from datagen.faults import LABEL_ALIASES, UNKNOWN, alias_class
from datagen.geometry import BearingGeometry, bearing
from datagen.io import (
    DEFAULT_COMPRESSION,
    DatasetError,
    check_regular_file,
    open_hdf5,
    read_dataset,
    write_dataset,
)

from .resampling import resample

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
    constant over the recording; source: where it came from (e.g. the file name, or the
    files joined by " + "); name: the id as a manifest wrote it where that is not an integer
    (e.g. ``B_1000``; `recording` then numbers the recordings), else empty; channel: the name
    of the channel read where the file names its channels (TDMS, UFF), else empty."""

    signal: np.ndarray
    fs: float
    label: str
    rpm: float
    recording: int
    conditions: dict[str, tuple[float, str]] = field(default_factory=dict)
    source: str = ""
    name: str = ""
    channel: str = ""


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
    compression: str = DEFAULT_COMPRESSION,
) -> Path:
    """Cut each recording into consecutive samples of `length` points (default: 1 s; the
    remainder is dropped) and write them atomically as a dataset file of shape [N, 1, length].
    The channel is named `channel`, by default "y", the simulator's vertical (load-direction)
    pedestal channel: CWRU's accelerometers sit at 12 o'clock on the housing, so a model
    trained on simulated "y" signals reads them by name.

    Conditions per sample: ``recording`` (id), ``rpm``, ``offset_s`` (start of the sample in its
    recording) and each recording's own conditions (NaN where a recording lacks one). Root
    attributes: ``source``, ``recordings`` (JSON: id, source, label, samples per recording,
    the text id ``name`` and the file's ``channel`` name of a recording that has one) and
    `extra_attrs`. All recordings must share one rate. `compression`: as in
    `datagen.io.write_dataset`."""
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
        entry = {"recording": r.recording, "source": r.source, "label": r.label, "samples": count}
        named = {key: value for key, value in (("name", r.name), ("channel", r.channel)) if value}
        summary.append({**entry, **named})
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
        compression=compression,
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


def _check_readable(path: Path) -> None:
    """ImportFileError if `path` cannot be opened, is no regular file (a FIFO would block the
    read) or is a Git LFS pointer file."""
    try:
        check_regular_file(path)
    except DatasetError as error:
        raise ImportFileError(str(error)) from None
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(_LFS_POINTER))
    except OSError as error:
        raise ImportFileError(f"{path}: cannot read: {error}") from None
    if head == _LFS_POINTER:
        raise ImportFileError(f"{path}: is a Git LFS pointer, not the data (run git lfs pull)")


def _load_mat(path: Path) -> dict:
    """The variables of a MATLAB file (squeezed; structs as attribute objects)."""
    _check_readable(path)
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
    compression: str = DEFAULT_COMPRESSION,
) -> Path:
    """Convert a directory of CWRU 12 kHz drive-end files into one dataset file at 12 kHz.

    Every ``*.mat`` file of `directory` (``12k_Drive_End_<B|IR|OR><mils>[@<clock>]_<hp>_<no>``,
    ``normal_<hp>_<no>``, `read_cwru_file`): the drive-end accelerometer converted from g to
    m/s^2, labels healthy / inner / outer / ball, bearing SKF 6205-2RS, recording id = the
    file number; conditions also ``load_hp``, ``fault_size_in``, ``clock``, ``fs_original``.

    Parameters
    ----------
    directory : str or pathlib.Path
        The folder of .mat files (`diagnosis.fetch.fetch_dataset` ``"cwru"`` fills one).
    out : str or pathlib.Path
        The dataset file to write.
    normal_fs : float
        The rate of the ``normal_*`` files, Hz (48 kHz in the public set); they are resampled
        to 12 kHz.
    length : int or None
        Points per sample (None: 1 s at the recordings' rate); each recording is cut into
        consecutive samples, the remainder dropped.
    compression : str
        ``"gzip"`` or ``"lzf"`` (`datagen.io.COMPRESSIONS`).

    Returns
    -------
    pathlib.Path
        `out`: a dataset file (docs/schema.md) of one channel ``y`` in m/s^2, written
        atomically, with the conditions ``rpm`` and ``recording`` (keep recordings whole with
        a by-condition split on ``recording``, ``split_bins`` 0).

    Raises
    ------
    ImportFileError
        (a ValueError) naming the bad file and what is wrong; nothing is written.

    References
    ----------
    .. [1] Case Western Reserve University Bearing Data Center,
       https://engineering.case.edu/bearingdatacenter (the data).
    .. [2] W. A. Smith, R. B. Randall, "Rolling element bearing diagnostics using the Case
       Western Reserve University data: A benchmark study", Mech. Syst. Signal Process.
       64-65 (2015) 100-131: which records show their labelled fault
       (`diagnosis.groups.read_groups`).
    """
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
        compression=compression,
    )


def import_mfpt(
    directory: str | Path,
    out: str | Path,
    *,
    length: int | None = None,
    compression: str = DEFAULT_COMPRESSION,
) -> Path:
    """Convert a directory of MFPT Society bearing-fault files into one dataset file.

    Every ``*.mat`` file under `directory`, subfolders included (e.g. train_data/ and
    test_data/; ``<InnerRaceFault|OuterRaceFault>_vload_<k>.mat``, `read_mfpt_file`):
    ``bearing.gs`` at ``bearing.sr``, labels inner / outer, the MFPT NICE bearing; recording
    ids 1, 2, ... in sorted path order (the ``recordings`` attribute maps them to files);
    conditions also ``load_lbs``.

    Parameters
    ----------
    directory : str or pathlib.Path
        The folder (`diagnosis.fetch.fetch_dataset` ``"mfpt"`` fills one).
    out : str or pathlib.Path
        The dataset file to write.
    length : int or None
        Points per sample (None: 1 s at the recordings' rate); each recording is cut into
        consecutive samples, the remainder dropped.
    compression : str
        ``"gzip"`` or ``"lzf"`` (`datagen.io.COMPRESSIONS`).

    Returns
    -------
    pathlib.Path
        `out`: a dataset file (docs/schema.md) of one channel ``y`` in m/s^2, written
        atomically, with the conditions ``rpm`` and ``recording`` (keep recordings whole with
        a by-condition split on ``recording``, ``split_bins`` 0).

    Raises
    ------
    ImportFileError
        (a ValueError) naming the bad file and what is wrong; nothing is written.

    References
    ----------
    .. [1] Society for Machinery Failure Prevention Technology, condition based maintenance
       fault database (data by Eric Bechhoefer), CC BY-NC-SA 4.0.
    """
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
        compression=compression,
    )


# --- manifest: the user's own recordings, listed in a CSV file ------------------------------

MANIFEST_REQUIRED = ("path", "label", "fs", "rpm")
"""Columns every manifest must have."""
MANIFEST_OPTIONAL = (
    "variable",
    "column",
    "channel",
    "recording",
    "bearing",
    "units",
    "sensitivity",
)
"""Further columns a manifest may have (an empty cell means "not given")."""
DAQ_FORMATS = {".tdms": "nptdms", ".uff": "pyuff", ".unv": "pyuff"}
"""Formats of data acquisition systems (LabVIEW TDMS, Universal File Format type 58) -> the
module of pyproject.toml's daq extra that reads them; they name their channels and state their
rate and units."""
MANIFEST_FORMATS = (".mat", ".npy", ".csv", ".wav", *DAQ_FORMATS)
RATED_FORMATS = (".wav", *DAQ_FORMATS)
"""Formats whose files state their rate: a row's fs may stay empty (else it must agree)."""
INSTALL_DAQ = 'pip install "bearingsim[daq]"'
MANIFEST_SOURCE = "user recordings listed in a manifest"
UNIT_SCALES = {"": 1.0, "m/s^2": 1.0, "m/s2": 1.0, "m/s**2": 1.0, "g": STANDARD_GRAVITY}
"""`units` cell (lower case) -> factor to m/s^2; an absent or empty cell means m/s^2."""


def manifest_label(text: str) -> str:
    """The class name of a manifest label (`datagen.faults.LABEL_ALIASES`); `UNKNOWN` for an
    empty cell or 'unknown' (a recording nobody has labelled); else ValueError naming the
    allowed names."""
    if text.strip().lower() in ("", UNKNOWN):
        return UNKNOWN
    name = alias_class(text)
    if name is None:
        raise ValueError(
            f"unknown label {text!r}; allowed: {', '.join(LABEL_NAMES)} "
            f"(or {', '.join(repr(a) for a in LABEL_ALIASES if a not in LABEL_NAMES)}), "
            f"or empty / {UNKNOWN!r} where nobody knows"
        )
    return name


def _file_units(path: Path, unit: str | None, what: str, units: str) -> str:
    """The `UNIT_SCALES` key of the unit a file states (`unit`; None or empty: the row's
    `units`). Raises ImportFileError naming a unit that is no acceleration, or one the row's
    units cell contradicts."""
    if not (unit and unit.strip()):
        return units
    key = unit.strip().lower().replace("\u00b2", "^2").replace(" ", "")
    if key not in UNIT_SCALES:
        raise ImportFileError(
            f"{path}: {what} is in {unit!r}; allowed: an acceleration in m/s^2 or g"
        )
    if units and UNIT_SCALES[units] != UNIT_SCALES[key]:
        raise ImportFileError(f"{path}: {what} is in {unit!r}, the row's units say {units!r}")
    return key


def _pick_channel(path: Path, array: np.ndarray, channel: int | None, what: str) -> np.ndarray:
    """Column `channel` of a [points, channels] array (a 1-D array, or one with a single
    channel, needs none)."""
    array = np.asarray(array)
    if array.ndim == 2 and 1 in array.shape and channel in (None, 0):
        return array.reshape(-1)
    if array.ndim == 1:
        if channel not in (None, 0):
            raise ImportFileError(f"{path}: {what} has one channel, not channel {channel}")
        return array
    if array.ndim != 2:
        raise ImportFileError(f"{path}: {what} has shape {array.shape}; need [points, channels]")
    if channel is None:
        raise ImportFileError(
            f"{path}: {what} has {array.shape[1]} channels (shape {array.shape}); "
            "say which in the 'channel' column (0-based)"
        )
    if not 0 <= channel < array.shape[1]:
        raise ImportFileError(
            f"{path}: channel {channel} out of range, {what} has {array.shape[1]} channels"
        )
    return array[:, channel]


def _mat_variable(path: Path, names: list[str], variable: str | None) -> str:
    if variable is not None:
        if variable not in names:
            raise ImportFileError(
                f"{path}: no variable {variable!r}; the file has {', '.join(names) or 'none'}"
            )
        return variable
    if len(names) != 1:
        raise ImportFileError(
            f"{path}: {len(names)} variables ({', '.join(names) or 'none'}); "
            "say which in the 'variable' column"
        )
    return names[0]


def _read_mat73(path: Path, variable: str | None) -> tuple[np.ndarray, str]:
    """A variable of a MATLAB v7.3 (HDF5) file, transposed back to MATLAB's orientation (HDF5
    stores MATLAB's column-major arrays with the dimensions reversed)."""
    import h5py

    try:
        with open_hdf5(path) as file:  # refuses data kept outside the file
            names = sorted(
                k for k, v in file.items() if isinstance(v, h5py.Dataset) and not k.startswith("#")
            )
            name = _mat_variable(path, names, variable)
            return np.asarray(file[name][()]).T, name
    except ImportFileError:
        raise
    except DatasetError as error:
        raise ImportFileError(str(error)) from None
    except Exception as error:  # h5py raises OSError, KeyError, ... on damaged files
        raise ImportFileError(f"{path}: not a readable MATLAB v7.3 file: {error}") from None


def read_mat_variable(path: Path, variable: str | None) -> tuple[np.ndarray, str]:
    """A numeric variable of a MATLAB v5 or v7.3 file.

    Parameters
    ----------
    path : pathlib.Path
        The .mat file.
    variable : str or None
        The variable's name (None: the file's one numeric variable).

    Returns
    -------
    tuple
        (values, what): the array as stored and the variable's name as found.

    Raises
    ------
    ImportFileError
        Naming the file: unreadable, no such variable, or not one numeric variable.
    """
    import h5py

    _check_readable(path)
    if h5py.is_hdf5(path):
        return _read_mat73(path, variable)
    try:
        variables = scipy.io.loadmat(path)
    except NotImplementedError:  # a v7.3 file with a damaged HDF5 part
        return _read_mat73(path, variable)
    except Exception as error:  # scipy's parser fails on damaged files with many error types
        raise ImportFileError(f"{path}: not a readable MATLAB file (truncated?): {error}") from None
    names = sorted(
        k
        for k, v in variables.items()
        if not k.startswith("__") and isinstance(v, np.ndarray) and v.dtype.kind in "iuf"
    )
    name = _mat_variable(path, names, variable)
    return variables[name], name


def _read_text_csv(path: Path, column: str | None) -> tuple[np.ndarray, str]:
    """A numeric column (name, or 0-based index) of a CSV file; a first row that is not all
    numbers is the header."""
    _check_readable(path)
    try:
        with open(path, newline="") as stream:
            rows = [row for row in csv.reader(stream) if row]
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise ImportFileError(f"{path}: not a readable CSV file: {error}") from None
    if not rows:
        raise ImportFileError(f"{path}: empty CSV file")

    def numeric(row) -> bool:
        try:
            [float(cell) for cell in row]
        except ValueError:
            return False
        return True

    header = None if numeric(rows[0]) else [cell.strip() for cell in rows[0]]
    body = rows if header is None else rows[1:]
    width = len(rows[0])
    if column is None:
        if width != 1:
            raise ImportFileError(
                f"{path}: {width} columns; say which in the 'column' column (name or 0-based)"
            )
        index = 0
    elif header is not None and column in header:
        index = header.index(column)
    elif column.lstrip("-").isdigit():
        index = int(column)
        if not 0 <= index < width:
            raise ImportFileError(f"{path}: column {index} out of range, the file has {width}")
    else:
        raise ImportFileError(
            f"{path}: no column {column!r}; "
            + (f"the header has {', '.join(header)}" if header else "the file has no header")
        )
    values = np.empty(len(body))
    first_line = 1 if header is None else 2
    for number, row in enumerate(body):
        try:
            values[number] = float(row[index])
        except (ValueError, IndexError):
            raise ImportFileError(
                f"{path}: line {first_line + number}: no number in column {index}"
            ) from None
    return values, f"column {column if column is not None else 0}"


def _read_wav(path: Path, channel: int | None) -> tuple[np.ndarray, float]:
    """A WAV file's samples as float in [-1, 1] (integer PCM scaled by its full range; float
    files as stored) and its rate."""
    import scipy.io.wavfile

    _check_readable(path)
    try:
        rate, data = scipy.io.wavfile.read(path)
    except Exception as error:  # ValueError, EOFError, struct errors on damaged files
        raise ImportFileError(f"{path}: not a readable WAV file (truncated?): {error}") from None
    if data.dtype == np.uint8:
        data = (data.astype(np.float64) - 128) / 128
    elif data.dtype.kind == "i":
        data = data.astype(np.float64) / 2.0 ** (8 * data.dtype.itemsize - 1)
    return _pick_channel(path, data, channel, "the WAV file"), float(rate)


def _read_npy(path: Path, channel: int | None) -> np.ndarray:
    _check_readable(path)
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as error:  # ValueError, EOFError, UnpicklingError on damaged files
        raise ImportFileError(f"{path}: not a readable .npy file (truncated?): {error}") from None
    if not isinstance(data, np.ndarray):
        raise ImportFileError(f"{path}: holds several arrays (.npz), not one .npy array")
    return _pick_channel(path, data, channel, "the array")


@dataclass(frozen=True)
class _DaqChannel:
    """A channel read from a data acquisition file: its values as stored, its name, its rate
    (Hz) and its unit as the file states it (empty: none stated)."""

    values: np.ndarray
    name: str
    fs: float
    unit: str


def _daq_module(path: Path):
    """The module of the daq extra that reads `path` (`DAQ_FORMATS`), or ImportFileError saying
    how to install it."""
    name = DAQ_FORMATS[path.suffix.lower()]
    try:
        return __import__(name)
    except ModuleNotFoundError:
        raise ImportFileError(
            f"{path}: reading {path.suffix} files needs the {name} library of the daq extra: "
            f"{INSTALL_DAQ}"
        ) from None


def _named_channel(path: Path, names: Sequence[str], channel: str | None) -> int:
    """The index among the file's channel `names` that the row's channel cell picks: a name,
    for TDMS also without its group (``Accel`` for ``Group/Accel``), or a 0-based index;
    nothing where the file has one channel."""
    listed = ", ".join(repr(name) for name in names)
    if channel is None:
        if len(names) != 1:
            raise ImportFileError(
                f"{path}: {len(names)} channels ({listed}); say which in the 'channel' column "
                "(its name or 0-based index)"
            )
        return 0
    found = [i for i, name in enumerate(names) if channel in (name, name.rpartition("/")[2])]
    if len(found) == 1:
        return found[0]
    if found:
        raise ImportFileError(
            f"{path}: several channels named {channel!r}; give the group too or the 0-based index"
        )
    if _INTEGER.fullmatch(channel) and 0 <= int(channel) < len(names):
        return int(channel)
    raise ImportFileError(f"{path}: no channel {channel!r}; the file has {listed}")


@contextmanager
def _logged_warnings(name: str) -> Iterator[list[str]]:
    """The messages logger `name` emits inside the block, kept off stderr (nptdms logs a
    truncated file as warnings and reads what is there)."""
    messages: list[str] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = lambda record: messages.append(record.getMessage())
    logger = logging.getLogger(name)
    logger.addHandler(handler)
    propagate, logger.propagate = logger.propagate, False
    try:
        yield messages
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def _read_tdms(path: Path, channel: str | None) -> _DaqChannel:
    """A channel of a LabVIEW TDMS file (named ``group/channel``, the groups' channels in file
    order): its data (scaled as the file says), rate 1 / ``wf_increment`` and
    ``unit_string``."""
    nptdms = _daq_module(path)
    try:
        with _logged_warnings("nptdms") as warnings:
            file = nptdms.TdmsFile.read(path)
        if warnings:
            raise ValueError(warnings[0])
        channels = [c for group in file.groups() for c in group.channels() if len(c)]
        names = [f"{c.group_name}/{c.name}" for c in channels]
    except Exception as error:  # nptdms raises ValueError, KeyError, struct errors
        raise ImportFileError(f"{path}: not a readable TDMS file (truncated?): {error}") from None
    if not channels:
        raise ImportFileError(f"{path}: no channel with data")
    index = _named_channel(path, names, channel)
    properties = channels[index].properties
    increment = properties.get("wf_increment")
    if not (isinstance(increment, int | float) and increment > 0):
        raise ImportFileError(
            f"{path}: channel {names[index]!r} has no wf_increment > 0 (seconds per sample), "
            f"got {increment!r}"
        )
    return _DaqChannel(
        channels[index][:],
        names[index],
        float(f"{1 / increment:.12g}"),  # 1 / (1 / fs) comes back as fs, not fs + 2 ulp
        str(properties.get("unit_string", "")),
    )


UFF_TIME_RESPONSE = 1
"""Function type of a UFF type-58 record that holds a time signal (others: spectra, FRFs)."""
UFF_EVEN_SPACING = 1
UFF_NONE = "NONE"
"""What pyuff writes and reads for an empty UFF text field."""


def _read_uff(path: Path, channel: str | None) -> _DaqChannel:
    """A type-58 time-response record of a Universal File Format file (.uff, .unv), its
    channels named by the records' ``id1``: its data, rate 1 / ``abscissa_inc`` and
    ``ordinate_axis_units_lab``."""
    pyuff = _daq_module(path)
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as error:  # pyuff raises bare Exceptions on damaged files
        raise ImportFileError(f"{path}: not a readable UFF file (truncated?): {error}") from None
    records = [r for r in ([sets] if isinstance(sets, dict) else sets) if r.get("type") == 58]
    if not records:
        raise ImportFileError(f"{path}: no type-58 record (a function at a nodal DOF)")
    names = [str(r.get("id1", "")).strip() for r in records]
    index = _named_channel(path, names, channel)
    record, name = records[index], names[index]
    values = np.asarray(record.get("data"))
    if (
        record.get("func_type") != UFF_TIME_RESPONSE
        or record.get("abscissa_spacing") != UFF_EVEN_SPACING
        or values.dtype.kind not in "iuf"
    ):
        raise ImportFileError(
            f"{path}: record {name!r} is no evenly spaced, real time response (func_type "
            f"{record.get('func_type')}, abscissa_spacing {record.get('abscissa_spacing')}, "
            f"{values.dtype} data); need func_type 1, abscissa_spacing 1"
        )
    increment = record.get("abscissa_inc")
    if not (isinstance(increment, int | float) and increment > 0):
        raise ImportFileError(f"{path}: record {name!r} has no abscissa_inc > 0, got {increment!r}")
    unit = str(record.get("ordinate_axis_units_lab", "")).strip()
    return _DaqChannel(
        values, name, float(f"{1 / increment:.12g}"), "" if unit == UFF_NONE else unit
    )


def _cell(row: dict, name: str) -> str | None:
    value = row.get(name)
    value = "" if value is None else value.strip()
    return value or None


def _number(row: dict, name: str, kind=float):
    text = _cell(row, name)
    if text is None:
        raise ValueError(f"no {name!r} given")
    try:
        value = kind(text)
    except ValueError:
        raise ValueError(
            f"{name!r} must be a{'n integer' if kind is int else ' number'}, got {text!r}"
        ) from None
    if kind is float and not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name!r} must be > 0, got {text!r}")
    return value


@dataclass(frozen=True)
class _ManifestRow:
    """One manifest row, read: its number (1: the first row under the header), the Recording
    of its file (id: the row number), the id of its recording as written (the ``recording``
    cell, default the row number), its bearing cell and that catalogue bearing, and the
    digest of its signal as read (so one signal listed twice is found however its rows name
    it: another path to the file, channel 0 or none, another units cell)."""

    number: int
    recording: Recording
    recording_id: str
    bearing_name: str | None
    geometry: BearingGeometry | None
    digest: bytes


def _check_varies(path: Path, signal: np.ndarray, what: str) -> None:
    """ImportFileError for a signal that never changes (all zero: no sensor connected)."""
    if not np.ptp(signal) > 0:
        value = "0" if signal[0] == 0 else f"{signal[0]:g} m/s^2"
        raise ImportFileError(
            f"{path}: every value of {what} is {value}: a constant is no vibration signal "
            "(a disconnected sensor or an empty channel?)"
        )


def _row_path(row: dict, directory: Path) -> Path | None:
    """The file of a manifest row (its path cell, relative to the manifest's `directory`)."""
    name = _cell(row, "path")
    return None if name is None else directory / name


def manifest_files(manifest: str | Path) -> list[tuple[int, Path]]:
    """(row number, file) of every row of a manifest that names a file: the import's inputs
    besides the manifest. Raises ImportFileError as `manifest_table`."""
    manifest = Path(manifest)
    rows = enumerate(manifest_table(manifest), start=1)
    return [(number, path) for number, row in rows if (path := _row_path(row, manifest.parent))]


def _read_manifest_row(row: dict, directory: Path, number: int) -> _ManifestRow:
    """One manifest row (a dict of lower-case column names); paths are relative to
    `directory`. Raises ValueError (ImportFileError for the data file)."""
    name = _cell(row, "path")
    if name is None:
        raise ValueError("no 'path' given")
    path = _row_path(row, directory)
    suffix = path.suffix.lower()
    label = manifest_label(_cell(row, "label") or "")
    rated = suffix in RATED_FORMATS and _cell(row, "fs") is None  # the file's rate then
    fs, rpm = None if rated else _number(row, "fs"), _number(row, "rpm")
    if suffix in DAQ_FORMATS or _cell(row, "channel") is None:  # DAQ files name channels
        channel = _cell(row, "channel")
    else:
        channel = _number(row, "channel", int)
    units = (_cell(row, "units") or "").lower()
    if units not in UNIT_SCALES:
        raise ValueError(f"unknown units {units!r}; allowed: m/s^2 (the default) or g")
    sensitivity = None if _cell(row, "sensitivity") is None else _number(row, "sensitivity")
    bearing_name = _cell(row, "bearing")
    try:
        geometry = None if bearing_name is None else bearing(bearing_name)
    except KeyError as error:
        raise ValueError(error.args[0]) from None
    if path.is_dir():
        raise ImportFileError(
            f"{path}: a folder, not a recording; list each file of it in its own row"
        )
    if suffix not in MANIFEST_FORMATS:
        raise ImportFileError(f"{path}: unknown format; allowed: {', '.join(MANIFEST_FORMATS)}")
    if not path.exists():  # a FIFO or device: refused by the reader (_check_readable)
        raise ImportFileError(f"{path}: no such file")
    rate, channel_name = None, ""
    if suffix == ".mat":
        data, what = read_mat_variable(path, _cell(row, "variable"))
        signal = _pick_channel(path, np.squeeze(data) if data.ndim > 2 else data, channel, what)
    elif suffix == ".npy":
        signal, what = _read_npy(path, channel), "the array"
    elif suffix == ".csv":
        signal, what = _read_text_csv(path, _cell(row, "column"))
    elif suffix == ".wav":
        signal, rate = _read_wav(path, channel)
        what = "the WAV file"
    else:
        _check_readable(path)
        read_daq = _read_tdms if suffix == ".tdms" else _read_uff
        daq = read_daq(path, channel)
        signal, rate, channel_name = daq.values, daq.fs, daq.name
        what = f"channel {daq.name!r}"
        units = _file_units(path, daq.unit, what, units)
    if rate is not None:
        if fs is None:
            fs = rate
        elif not math.isclose(rate, fs, rel_tol=1e-9):
            raise ImportFileError(f"{path}: {what}'s rate is {rate:g} Hz, the row says {fs:g}")
    if np.asarray(signal).dtype.kind in "iu" and sensitivity is None:
        raise ImportFileError(
            f"{path}: {what} holds integers ({np.asarray(signal).dtype}), a recorder's counts, "
            "not an acceleration: give the 'sensitivity' column (the row's units per count, "
            "e.g. 0.0012 for m/s^2)"
        )
    read = _signal(path, signal, what)
    signal = read * ((sensitivity or 1.0) * UNIT_SCALES[units])
    _check_varies(path, signal, what)
    return _ManifestRow(
        number=number,
        recording=Recording(
            signal=signal,
            fs=fs,
            label=label,
            rpm=rpm,
            recording=number,
            source=name,
            channel=channel_name,
        ),
        recording_id=_cell(row, "recording") or str(number),
        bearing_name=bearing_name,
        geometry=geometry,
        digest=hashlib.sha256(read.tobytes()).digest(),
    )


MANIFEST_DELIMITERS = ",;"
"""The cell separators a manifest may use, sniffed from its header line (';' is what
spreadsheets write where the decimal mark is a comma)."""
_INTEGER = re.compile(r"[+-]?\d+")


def manifest_table(manifest: Path) -> list[dict]:
    """The rows of a manifest as dicts of lower-case column names: UTF-8 with or without a
    byte order mark (Excel writes one), ',' or ';' between cells, header names in any case
    with any spaces around them. Raises ImportFileError for an unreadable file, a column
    named twice, a required column missing or no rows."""
    _check_readable(manifest)
    try:
        with open(manifest, newline="", encoding="utf-8-sig") as stream:
            text = stream.read()
    except (OSError, UnicodeDecodeError) as error:
        raise ImportFileError(f"{manifest}: not a readable UTF-8 CSV file: {error}") from None
    header = text.splitlines()[0] if text else ""
    try:
        delimiter = csv.Sniffer().sniff(header, delimiters=MANIFEST_DELIMITERS).delimiter
    except csv.Error:  # a single column: no separator to find
        delimiter = ","
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""), delimiter=delimiter)
        columns = [name.strip().lower() for name in reader.fieldnames or []]
        reader.fieldnames = columns
        rows = list(reader)
    except csv.Error as error:
        raise ImportFileError(f"{manifest}: not a readable CSV file: {error}") from None
    repeated = sorted({name for name in columns if name and columns.count(name) > 1})
    if repeated:
        raise ImportFileError(
            f"{manifest}: header: column(s) {', '.join(repeated)} named more than once "
            "(names are matched in any case)"
        )
    missing = [c for c in MANIFEST_REQUIRED if c not in columns]
    if missing:
        raise ImportFileError(
            f"{manifest}: missing column(s) {', '.join(missing)}; need "
            f"{', '.join(MANIFEST_REQUIRED)} (optional {', '.join(MANIFEST_OPTIONAL)})"
        )
    if not rows:
        raise ImportFileError(f"{manifest}: no rows")
    return rows


def _rows_text(manifest: Path, rows: Sequence[_ManifestRow]) -> str:
    """'MANIFEST row N (FILE)', or 'rows N, M (FILE + FILE)' for the rows of one recording."""
    numbers = ", ".join(str(row.number) for row in rows)
    files = " + ".join(row.recording.source for row in rows)
    return f"{manifest} row{'s' if len(rows) > 1 else ''} {numbers} ({files})"


def _listed_twice(manifest: Path, earlier: _ManifestRow, row: _ManifestRow) -> ImportFileError:
    where = _rows_text(manifest, [row])
    first, again = earlier.recording.label, row.recording.label
    if first != again:
        return ImportFileError(
            f"{where}: the same signal as row {earlier.number}, labelled {first!r} there and "
            f"{again!r} here; a signal has one label"
        )
    return ImportFileError(
        f"{where}: the same signal as row {earlier.number}: listed twice, its samples would "
        "be counted twice"
    )


def _join_recordings(
    manifest: Path, rows: Sequence[_ManifestRow]
) -> list[tuple[Recording, list[_ManifestRow]]]:
    """(recording, its rows) per recording id, in order of first appearance: the files of
    the rows sharing an id concatenated in row order (they must share label and rpm; every
    row has one rate). Integer ids are the recordings' ids; where any id is not an integer,
    the recordings are numbered 1, 2, ... and keep the id as written as their name."""
    numeric = all(_INTEGER.fullmatch(row.recording_id) for row in rows)
    groups: dict[int | str, list[_ManifestRow]] = {}
    for row in rows:
        group = groups.setdefault(int(row.recording_id) if numeric else row.recording_id, [])
        if group:
            first, this = group[0].recording, row.recording
            for what, there, here in (
                ("label", repr(first.label), repr(this.label)),
                ("rpm", f"{first.rpm:g}", f"{this.rpm:g}"),
            ):
                if there != here:
                    raise ImportFileError(
                        f"{_rows_text(manifest, [row])}: recording {row.recording_id!r} has "
                        f"{what} {here} here and {there} in row {group[0].number}; the files "
                        "of one recording share label, fs and rpm"
                    )
        group.append(row)
    return [
        (
            replace(
                group[0].recording,
                signal=np.concatenate([row.recording.signal for row in group]),
                recording=key if numeric else number,
                source=" + ".join(row.recording.source for row in group),
                name="" if numeric else key,
                channel=" + ".join(dict.fromkeys(c for r in group if (c := r.recording.channel))),
            ),
            group,
        )
        for number, (key, group) in enumerate(groups.items(), start=1)
    ]


def read_manifest(
    manifest: str | Path, *, bearing_name: str | None = None, length: int | None = None
) -> tuple[list[Recording], BearingGeometry]:
    """The recordings a manifest CSV lists and their bearing.

    Columns: ``path`` (relative to the manifest's folder; .mat v5 or v7.3, .npy, .csv, .wav,
    and with the daq extra LabVIEW .tdms and UFF type-58 .uff / .unv), ``label`` (a class
    name or an alias, `LABEL_ALIASES`; empty or ``unknown``: `UNKNOWN`), ``fs`` (Hz; may be
    empty for the `RATED_FORMATS`, which state their rate, else it must agree), ``rpm``;
    optional ``variable`` (.mat), ``column`` (.csv: header name or 0-based index),
    ``channel`` (0-based, a multi-channel .mat/.npy/.wav; .tdms/.uff: the channel's name or
    0-based index), ``recording`` (an id, default the row number, 1-based: an integer, or
    any text such as a file name or ``B_1000``; rows of one id are one recording, their
    files joined in row order), ``units`` (m/s^2, the default, or g; a .tdms/.uff channel's
    own unit is used and must agree), ``sensitivity`` (the units per stored value: required
    for integer counts) and ``bearing`` (a catalogue name, the same on every row that gives
    one; `bearing_name` where no row does). The file: UTF-8 (a byte order mark is fine), ','
    or ';' between cells, header names in any case. WAV integer PCM is scaled to [-1, 1]
    before `sensitivity` and `units` apply. All rows must share one rate; each recording
    must hold `length` points (default 1 s). Refused with an ImportFileError naming the
    manifest, the row and the file: any unreadable cell or file, integers without a
    sensitivity, a constant (e.g. all-zero) signal, one signal listed twice, rows of one
    recording with another label or rpm."""
    manifest = Path(manifest)
    rows = manifest_table(manifest)
    if bearing_name is not None:
        try:
            chosen = (bearing(bearing_name), f"--bearing {bearing_name!r}")
        except KeyError as error:
            raise ImportFileError(f"--bearing: {error.args[0]}") from None
    else:
        chosen = None
    read: list[_ManifestRow] = []
    signals: dict[bytes, _ManifestRow] = {}
    for number, cells in enumerate(rows, start=1):
        where = f"{manifest} row {number} ({_cell(cells, 'path') or 'no path'})"
        try:
            row = _read_manifest_row(cells, manifest.parent, number)
        except ValueError as error:
            raise ImportFileError(f"{where}: {error}") from None
        fs, first_fs = row.recording.fs, (read[0] if read else row).recording.fs
        if fs != first_fs:
            raise ImportFileError(
                f"{where}: fs {fs:g} Hz differs from row 1's {first_fs:g} Hz; "
                "all rows must share one rate (resample first)"
            )
        if row.geometry is not None:
            if chosen is None:
                chosen = (row.geometry, f"row {number}'s {row.bearing_name!r}")
            elif row.geometry != chosen[0]:
                raise ImportFileError(
                    f"{where}: bearing {row.bearing_name!r} differs from {chosen[1]}; all rows "
                    "must name the same bearing"
                )
        earlier = signals.setdefault(row.digest, row)
        if earlier is not row:
            raise _listed_twice(manifest, earlier, row)
        read.append(row)
    if chosen is None:
        raise ImportFileError(
            f"{manifest}: no bearing given: add a 'bearing' column (a catalogue name such as "
            "6205) or pass --bearing"
        )
    joined = _join_recordings(manifest, read)
    points = round(read[0].recording.fs) if length is None else int(length)
    for recording, group in joined:
        if recording.signal.size < points:
            raise ImportFileError(
                f"{_rows_text(manifest, group)}: {recording.signal.size} points, shorter than "
                f"one sample of {points}"
            )
    return [recording for recording, _ in joined], chosen[0]


def import_manifest(
    manifest: str | Path,
    out: str | Path,
    *,
    length: int | None = None,
    bearing_name: str | None = None,
    compression: str = DEFAULT_COMPRESSION,
) -> Path:
    """Convert your own recordings, listed in a CSV manifest, into one dataset file.

    Parameters
    ----------
    manifest : str or pathlib.Path
        The CSV file: one row per recording file, columns ``path``, ``label`` (empty where
        nobody knows), ``fs`` (Hz), ``rpm`` and optional ``variable``, ``column``,
        ``channel``, ``recording``, ``units`` (m/s^2 or g), ``sensitivity``, ``bearing``
        (`read_manifest`, docs/diagnosis/import.md).
    out : str or pathlib.Path
        The dataset file to write.
    bearing_name : str or None
        The catalogue bearing (`datagen.geometry.bearing`) where no row has a ``bearing``.
    length : int or None
        Points per sample (None: 1 s at the recordings' rate); each recording is cut into
        consecutive samples, the remainder dropped.
    compression : str
        ``"gzip"`` or ``"lzf"`` (`datagen.io.COMPRESSIONS`).

    Returns
    -------
    pathlib.Path
        `out`: a dataset file (docs/schema.md) of one channel ``y`` in m/s^2, written
        atomically, with the conditions ``rpm`` and ``recording`` (keep recordings whole with
        a by-condition split on ``recording``, ``split_bins`` 0). Label names: `LABEL_NAMES`,
        and `UNKNOWN` after them where a row has no label.

    Raises
    ------
    ImportFileError
        (a ValueError) naming the bad file and what is wrong; nothing is written.
    """
    recordings, geometry = read_manifest(manifest, bearing_name=bearing_name, length=length)
    unlabelled = any(r.label == UNKNOWN for r in recordings)
    return write_recordings(
        out,
        recordings,
        bearing=geometry,
        source=MANIFEST_SOURCE,
        length=length,
        label_names=(*LABEL_NAMES, UNKNOWN) if unlabelled else LABEL_NAMES,
        extra_attrs={"manifest": Path(manifest).name},
        compression=compression,
    )
