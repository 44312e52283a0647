"""The HDF5 dataset file: writer, reader and the atomic-output helper.

Layout (schema version 1; docs/schema.md):

- ``signals``: float32 [N, C, L], one sample per chunk (1, C, L), shuffled and compressed
  (gzip by default, `COMPRESSIONS`); attributes ``units`` ("m/s^2"), ``fs`` (Hz) and
  ``channels`` (C names, e.g. ["x", "y"]).
- ``labels``: int32 [N], an index into the root attribute ``label_names``.
- ``conditions/<name>``: one 1-D [N] dataset per operating condition, attribute ``units``.
- every dataset carries a fletcher32 checksum per chunk; the readers turn a checksum failure
  or a non-finite signal value into a DatasetError naming the file and the sample.
- root attributes: ``schema_version``, ``generator``, ``config`` (resolved config, TOML),
  ``seed`` (absent when None), ``bearing`` (geometry, JSON), ``created`` (ISO 8601 UTC),
  ``label_names``, ``metadata_sha256`` (`metadata_digest`: HDF5 attributes have no checksum
  of their own; absent in files of earlier versions, which are still read) and any extra
  attributes of the writer.

A writer holds an exclusive flock on its partial file for the whole run (`lock_holder` finds
the process), so a second run on the same output is refused instead of taking it over.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import secrets
import shutil
import stat
import time
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .chunks import write_rows
from .geometry import BearingGeometry

SCHEMA_VERSION = 1
SIGNAL_UNITS = "m/s^2"
METADATA_ATTR = "metadata_sha256"
RESERVED_ATTRS = (
    "schema_version",
    "generator",
    "config",
    "seed",
    "bearing",
    "created",
    METADATA_ATTR,
)
_REQUIRED_ROOT_ATTRS = ("generator", "config", "bearing", "created", "label_names")
COMPRESSIONS = ("gzip", "lzf")
"""Signal compression: gzip (HDF5's deflate: every HDF5 tool reads it) or lzf (faster to
write, but an h5py filter: h5dump, MATLAB or HDFView cannot read the signals)."""
DEFAULT_COMPRESSION = "gzip"
GZIP_LEVEL = 1
"""With the byte shuffle, higher levels shrink generated signals little for much more write
time (measured: docs/performance.md, docs/schema.md)."""


class DatasetError(ValueError):
    """A file is not a readable dataset of this schema (docs/schema.md), or it is damaged;
    the message names the file and the field or sample."""


class ResumeError(ValueError):
    """A partial file to resume was started by another run (config, seed or shape)."""


class OutputBusyError(ValueError):
    """Another live process is writing the same output (it holds the partial file's lock)."""


NAME_MAX = 255
"""Bytes in a file name (Linux, macOS and Windows file systems alike)."""


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def hidden_name(path: str | Path, suffix: str) -> Path:
    """``.<name><suffix>`` next to `path` (hidden, so globs skip it), shortened where that
    exceeds NAME_MAX bytes: any name that fits gets a companion that fits too, the digest of
    the whole name keeping shortened companions apart."""
    path = Path(path)
    name = f".{path.name}{suffix}"
    if len(os.fsencode(name)) <= NAME_MAX:
        return path.with_name(name)
    digest = hashlib.sha256(os.fsencode(path.name)).hexdigest()[:16]
    keep = NAME_MAX - len(os.fsencode(f"..{digest}{suffix}"))
    stem = os.fsencode(path.name)[:keep].decode("utf-8", "ignore")  # whole characters only
    return path.with_name(f".{stem}.{digest}{suffix}")


def partial_path(path: str | Path) -> Path:
    """The partial file `DatasetWriter` fills before it renames it to `path`."""
    return hidden_name(path, ".partial")


def partial_progress(partial: str | Path) -> tuple[int, int] | None:
    """(samples written, samples in all) of a partial file, None where it is no readable
    partial file (e.g. truncated by a kill mid-write, or held by a run writing it)."""
    try:
        with h5py.File(partial, "r") as file:
            return int(file.attrs["completed_samples"]), int(file["signals"].shape[0])
    except (OSError, KeyError):
        return None


_SPECIAL_FILES = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)


def check_regular_file(path: str | Path) -> None:
    """DatasetError naming `path` where it exists but is no regular file: a read of a FIFO or
    a device blocks or never ends, so it is refused before anything opens it. A missing path
    passes: the open that follows reports it."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    if not stat.S_ISREG(mode):
        kind = next((text for test, text in _SPECIAL_FILES if test(mode)), "a special file")
        raise DatasetError(f"{path}: is {kind}, not a regular file; give the data file itself")


def _check_self_contained(file: h5py.File, where: str) -> None:
    """DatasetError naming the object of `file` whose data lies outside it: an external link,
    a dataset with external raw storage or a virtual dataset. Reading those reads other files
    (any readable file, a FIFO that blocks) under the name of this one. Damaged metadata met
    on the way raises OSError (`_damage_reported` names the file)."""

    def visit(name: bytes) -> str | None:  # the first answer that is not None ends it
        text = name.decode("utf-8", "replace")
        try:
            return _outside(file, text)
        except (OSError, RuntimeError, KeyError, ValueError) as error:  # h5py garbles an
            return f"damaged /{text}: {error}"  # error raised in a visit (a SystemError)

    # the low-level visit: h5py's visititems_links reads each link before the callback runs
    found = file.id.links.visit(visit)
    if found is not None and found.startswith("damaged "):
        raise OSError(found)
    if found is not None:
        raise DatasetError(f"{where}: {found}; a dataset must hold its own data")


def _outside(file: h5py.File, name: str) -> str | None:
    """What of object `name` of `file` lies outside the file; None: nothing."""
    link = file.get(name, getlink=True)
    if isinstance(link, h5py.ExternalLink):
        return f"/{name} is an external link (points at {link.filename}:{link.path})"
    if not isinstance(link, h5py.HardLink):  # a soft link names an object visited itself
        return None
    node = file[name]
    if not isinstance(node, h5py.Dataset):
        return None
    if node.external:
        files = ", ".join(sorted({os.fsdecode(entry[0]) for entry in node.external}))
        return f"/{name} uses external raw storage (points at {files})"
    if node.is_virtual:
        files = ", ".join(sorted({source.file_name for source in node.virtual_sources()}))
        return f"/{name} is a virtual dataset (its sources lie in {files})"
    return None


def open_hdf5(path: str | Path) -> h5py.File:
    """`path` opened for reading, the one way every reader of a dataset file opens it: a
    FIFO or device is refused before the open (`check_regular_file`), and a file that takes
    data from elsewhere (external links, external raw storage, virtual datasets) after it.

    Raises
    ------
    DatasetError
        Naming the file, and the object that points outside it.
    """
    where = str(path)
    check_regular_file(path)
    try:
        file = h5py.File(path, "r")
    except OSError as error:
        raise DatasetError(f"{where}: cannot open as HDF5: {error}") from None
    try:
        with _damage_reported(where):
            _check_self_contained(file, where)
    except BaseException:
        file.close()
        raise
    return file


def disk_full(error: BaseException) -> bool:
    """Whether `error` says the disk is full: an OSError of ENOSPC, or HDF5's report of one
    (h5py raises it as a RuntimeError with the errno in its text)."""
    return getattr(error, "errno", None) == errno.ENOSPC or f"errno = {errno.ENOSPC}," in str(error)


def _proc_locks_pid(fd: int) -> int:
    """The process holding a flock on the file of `fd`, from Linux's /proc/locks (0 where
    it cannot be seen there)."""
    status = os.fstat(fd)
    device = f"{os.major(status.st_dev):02x}:{os.minor(status.st_dev):02x}:{status.st_ino}"
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return 0
    found = {}  # inode field -> pid; the device may read differently on an overlay
    for fields in (line.split() for line in lines):
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[4].isdigit():
            found.setdefault(fields[5], int(fields[4]))
    if device in found:
        return found[device]
    same_inode = [pid for key, pid in found.items() if key.endswith(f":{status.st_ino}")]
    return same_inode[0] if len(same_inode) == 1 else 0


def lock_holder(path: str | Path) -> int | None:
    """The id of the process whose writer holds `path` (a partial file) now, 0 where that
    process cannot be named; None where no live process holds it."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # released by the close below
    except BlockingIOError:
        return _proc_locks_pid(fd)
    finally:
        os.close(fd)
    return None


def busy_message(partial: str | Path, pid: int, resumable: bool = True) -> str:
    """What a run refused on an output another run is writing is told (`resumable`: the
    output is a dataset file, which --resume continues)."""
    holder = f"process {pid}" if pid else "another process"
    stop = "or stop it, then continue it with --resume" if resumable else "or stop it"
    return (
        f"{partial} is in use by {holder}, a run writing the same output now: wait for it to "
        f"end ({stop}), or choose another --out"
    )


LOCK_WAIT = 1.0
"""Seconds a writer retries a lock held briefly (`lock_holder` takes one for an instant)."""


def _open_locked(partial: Path, resumable: bool = True) -> int:
    """A descriptor of `partial` (created empty where missing) under an exclusive flock,
    held until it is closed. Raises OutputBusyError naming the process that holds it
    (`busy_message`)."""
    deadline = time.monotonic() + LOCK_WAIT
    while True:
        fd = os.open(partial, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _proc_locks_pid(fd)
            os.close(fd)
            if time.monotonic() > deadline:
                raise OutputBusyError(busy_message(partial, pid, resumable)) from None
            time.sleep(0.05)
            continue
        try:  # the holder before us may have renamed or removed it: lock the file named now
            if os.stat(partial).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)


def _incomplete(where: str, progress: tuple[int, int]) -> str:
    done, total = progress
    return f"{where}: incomplete: {done} of {total} samples, continue with --resume"


def signal_filters(compression: str) -> dict:
    """h5py create_dataset filter options of the signals for `compression` (COMPRESSIONS):
    byte shuffle (float32 compresses better by byte plane), the compression and a fletcher32
    checksum per chunk."""
    if compression not in COMPRESSIONS:
        raise ValueError(f"unknown compression {compression!r}; allowed: {', '.join(COMPRESSIONS)}")
    level = GZIP_LEVEL if compression == "gzip" else None
    return {
        "compression": compression,
        "compression_opts": level,
        "shuffle": True,
        "fletcher32": True,
    }


def read_signals(node: h5py.Dataset, start: int, stop: int, where: str) -> np.ndarray:
    """Signals of samples start..stop - 1 of the dataset `node` ([n, C, L]), checked:
    a chunk that fails its checksum (or does not decompress) or a non-finite value raises
    DatasetError naming `where` (the file) and the first damaged sample."""
    try:
        values = node[start:stop]
    except OSError as error:
        # h5py names neither the chunk nor the sample: read one chunk (sample) at a time
        for index in range(start, stop):
            try:
                node[index]
            except OSError as sample_error:
                raise DatasetError(
                    f"{where}: sample {index} is damaged ({sample_error}: a checksum or "
                    "decompression failure); regenerate or re-import the file"
                ) from None
        raise DatasetError(f"{where}: signals {start}..{stop - 1} unreadable: {error}") from None
    finite = np.isfinite(values).reshape(len(values), -1).all(axis=1)
    if not finite.all():
        index = start + int(np.argmin(finite))
        raise DatasetError(
            f"{where}: sample {index} holds NaN or infinite values: the file is damaged; "
            "regenerate or re-import it"
        )
    return values


SIGNAL_BLOCK = 64
"""Samples read (and checked) at a time when reading every sample."""


def _signal_blocks(node: h5py.Dataset, where: str) -> Iterator[tuple[int, np.ndarray]]:
    """(start, signals of samples start..start + SIGNAL_BLOCK - 1) over every sample, checked
    by `read_signals` (a block at a time, so the check needs little memory)."""
    for start in range(0, node.shape[0], SIGNAL_BLOCK):
        yield start, read_signals(node, start, min(start + SIGNAL_BLOCK, node.shape[0]), where)


@dataclass(frozen=True)
class Dataset:
    """The contents of a dataset file (`read_dataset`; layout in docs/schema.md).

    Attributes
    ----------
    signals : numpy.ndarray or None
        [N, C, L] float32, m/s^2 (None when not loaded).
    shape : tuple of int
        (N samples, C channels, L points).
    labels : numpy.ndarray
        [N] int32, index into `label_names`.
    fs : float
        Sampling rate, Hz.
    channels : list of str
        The channel names (``x``, ``y``, ...).
    label_names : list of str
        The class names.
    conditions : dict of str to tuple
        Name -> ([N] values, units): every drawn or recorded condition (``rpm``, ``load_n``,
        ``snr_db``, ``outer_width``, ...; NaN where it does not apply).
    config : str
        The generating config as TOML text (for an imported file, the import's record:
        source, files, length, fs).
    bearing : BearingGeometry
        The bearing.
    seed : int or None
        The generator's seed (None: deterministic or imported).
    attrs : dict
        Every root attribute as plain Python values (extra attributes of the writer included).
    """

    signals: np.ndarray | None
    shape: tuple[int, int, int]
    labels: np.ndarray
    fs: float
    channels: list[str]
    label_names: list[str]
    conditions: dict[str, tuple[np.ndarray, str]]
    config: str
    bearing: BearingGeometry
    seed: int | None
    attrs: dict


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to `path`; it replaces `path` when the block succeeds and
    is removed when it fails, so no half-written file ever carries the final name."""
    # Same directory, so os.replace is an atomic rename.
    path = Path(path)
    temporary = hidden_name(path, f".{secrets.token_hex(4)}.tmp")
    try:
        yield temporary
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_directory(path: str | Path) -> Iterator[Path]:
    """Yield an empty hidden folder next to `path` (a run directory, its parents created),
    under an exclusive lock: another run into `path` meanwhile raises OutputBusyError naming
    this process. When the block succeeds the folder takes the name `path` (an existing
    `path` is moved aside first and removed only once the new one carries the name); when it
    fails the folder and the parents made for it are removed and `path` is left as it was."""
    path = Path(path)
    made = [parent for parent in path.parents if not parent.exists()]  # deepest first
    path.parent.mkdir(parents=True, exist_ok=True)
    lock_file = hidden_name(path, ".lock")
    partial, replaced = hidden_name(path, ".partial"), hidden_name(path, ".replaced")
    lock = _open_locked(lock_file, resumable=False)
    try:
        _undo_unfinished(path, partial, replaced)  # of a run killed (kill -9) holding the lock
        partial.mkdir()
        yield partial
        if os.path.lexists(path):
            os.rename(path, replaced)
        os.rename(partial, path)
        shutil.rmtree(replaced, ignore_errors=True)
    except BaseException:
        _undo_unfinished(path, partial, replaced)
        raise
    finally:
        lock_file.unlink(missing_ok=True)  # still locked: a run waiting for it locks anew
        os.close(lock)
        for parent in made:  # left empty by a failed run (one that succeeded fills them)
            with contextlib.suppress(OSError):
                parent.rmdir()


def _undo_unfinished(path: Path, partial: Path, replaced: Path) -> None:
    """What a run into `path` that did not finish left, undone: its `partial` folder removed,
    and the earlier run it had moved aside (`replaced`) put back, or removed where the new
    run already took its place."""
    if replaced.exists() and not path.exists():  # stopped between its two renames
        os.rename(replaced, path)
    shutil.rmtree(replaced, ignore_errors=True)
    shutil.rmtree(partial, ignore_errors=True)


def _set_attr(attrs: h5py.AttributeManager, name: str, value) -> None:
    """Store `value` natively, or as JSON text where HDF5 has no type for it (mixed or nested
    lists, None)."""
    try:
        attrs[name] = value
    except (TypeError, ValueError):
        attrs[name] = json.dumps(value)


def write_dataset(
    path: str | Path,
    signals: np.ndarray,
    *,
    fs: float,
    labels,
    label_names,
    channels,
    conditions: dict[str, tuple[np.ndarray, str]],
    config_toml: str,
    bearing: BearingGeometry,
    seed: int | None = None,
    extra_attrs: dict | None = None,
    compression: str = DEFAULT_COMPRESSION,
) -> Path:
    """Write N samples of C channels x L points (m/s^2, sampled at `fs` Hz) atomically.

    labels: [N] indices into `label_names`; conditions: name -> ([N] values, units);
    extra_attrs: further root attributes (names must not clash with the schema's);
    compression: one of COMPRESSIONS."""
    signals = np.asarray(signals, dtype=np.float32)
    labels = np.asarray(labels)
    channels, label_names = list(channels), list(label_names)
    extra_attrs = dict(extra_attrs or {})
    if signals.ndim != 3 or 0 in signals.shape:
        raise ValueError(f"signals must be a non-empty [N, C, L] array, got shape {signals.shape}")
    n_samples, n_channels, _ = signals.shape
    if len(channels) != n_channels or len(set(channels)) != n_channels:
        raise ValueError(f"need {n_channels} distinct channel names, got {channels!r}")
    if not fs > 0:
        raise ValueError(f"fs must be > 0 Hz, got {fs!r}")
    if labels.shape != (n_samples,) or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"labels must be {n_samples} integers, got {labels!r}")
    if not label_names or labels.min() < 0 or labels.max() >= len(label_names):
        raise ValueError(f"labels must index label_names {label_names!r}, got {labels!r}")
    for name, (values, units) in conditions.items():
        if np.shape(values) != (n_samples,) or not isinstance(units, str) or "/" in name:
            raise ValueError(
                f"condition {name!r} must be {n_samples} values with a units string, "
                f"got shape {np.shape(values)} and units {units!r}"
            )
    clashes = set(extra_attrs) & {*RESERVED_ATTRS, "label_names"}
    if clashes:
        raise ValueError(f"extra_attrs may not set the schema's attributes {sorted(clashes)}")

    writer = DatasetWriter(
        path,
        n_samples=n_samples,
        channels=channels,
        length=signals.shape[2],
        fs=fs,
        label_names=label_names,
        condition_units={name: units for name, (_, units) in conditions.items()},
        config_toml=config_toml,
        bearing=bearing,
        seed=seed,
        extra_attrs=extra_attrs,
        compression=compression,
    )
    try:
        writer.write(0, signals, labels, {name: v for name, (v, _) in conditions.items()})
    except BaseException:
        writer.discard()
        raise
    return writer.finish()


class DatasetWriter:
    """Incremental, resumable writer of the dataset layout.

    Rows go into a partial file ``.<name>.partial`` next to `path`, whose root attribute
    ``completed_samples`` counts the rows written so far (always a prefix, flushed after every
    write). `finish` marks the file complete and renames it to `path`; a run that is killed
    leaves only the partial file, which `resume=True` continues if it was made by the same
    config and seed (otherwise it is replaced). A continued file keeps the compression it
    was started with (`compression` applies to a new file only)."""

    def __init__(
        self,
        path: str | Path,
        *,
        n_samples: int,
        channels,
        length: int,
        fs: float,
        label_names,
        condition_units: dict[str, str],
        config_toml: str,
        bearing: BearingGeometry,
        seed: int | None = None,
        extra_attrs: dict | None = None,
        resume: bool = False,
        compression: str = DEFAULT_COMPRESSION,
    ):
        self.path = Path(path)
        self.partial = partial_path(self.path)
        self.n_samples = n_samples
        identity = {"config": config_toml, "seed": -1 if seed is None else int(seed)}
        self.file = None
        self.restarted = False
        self.damaged: list[int] = []
        """Samples of a resumed partial file that failed their check: write them again."""
        filters = signal_filters(compression)  # a bad name fails before any file is touched
        self._lock = _open_locked(self.partial)  # held until the run ends
        try:
            if resume and os.fstat(self._lock).st_size > 0:
                self.file = self._reopen(identity, n_samples, len(channels), length)
            if self.file is None:
                # truncated in place: the file locked stays the file named
                self.file = h5py.File(self.partial, "w", locking=False)
                self._create(
                    n_samples,
                    list(channels),
                    length,
                    fs,
                    list(label_names),
                    condition_units,
                    config_toml,
                    bearing,
                    seed,
                    extra_attrs or {},
                    filters,
                )
                self.file.attrs["completed_samples"] = 0
                self.file.attrs["run_seed"] = identity["seed"]
                self.file.flush()
        except ResumeError:  # another run's partial file: left as it is
            os.close(self._lock)
            raise
        except BaseException:
            self.discard()
            raise

    @property
    def completed(self) -> int:
        """Rows written so far (the next write starts here)."""
        return int(self.file.attrs["completed_samples"])

    def _reopen(self, identity: dict, n_samples: int, n_channels: int, length: int):
        """The partial file if it belongs to this run, its written samples checked (those
        that fail go to `damaged`); None where it cannot be opened or its labels or
        conditions are damaged (it will be replaced); ResumeError where it belongs to another
        run. HDF5's own file lock is off: this writer's flock stands for it."""
        try:
            file = h5py.File(self.partial, "r+", locking=False)
        except OSError:  # truncated by a kill mid-write: start afresh
            self.restarted = True
            return None
        try:
            int(file.attrs["completed_samples"])
            stored = (
                file.attrs.get("config"),
                int(file.attrs.get("run_seed", -2)),
                file["signals"].shape,
            )
        except (OSError, KeyError):  # created but killed before its layout was flushed
            file.close()
            self.restarted = True
            return None
        wanted = (identity["config"], identity["seed"], (n_samples, n_channels, length))
        if stored == wanted:
            try:
                self.damaged = _damaged_rows(file)
            except OSError:  # labels or conditions unreadable: their rows are unknown
                file.close()
                self.restarted = True
                return None
            return file
        file.close()
        differences = config_differences(stored[0], wanted[0])
        if stored[1] != wanted[1] and not differences:
            differences = [f"seed {stored[1]} there, {wanted[1]} here"]
        if stored[2] != wanted[2] and not differences:
            differences = [f"shape {stored[2]} there, {wanted[2]} here"]
        raise ResumeError(f"{self.partial} was started by another run: {'; '.join(differences)}")

    def _create(
        self,
        n_samples,
        channels,
        length,
        fs,
        label_names,
        condition_units,
        config_toml,
        bearing,
        seed,
        extra_attrs,
        filters,
    ):
        file = self.file
        data = file.create_dataset(
            "signals",
            shape=(n_samples, len(channels), length),
            dtype=np.float32,
            chunks=(1, len(channels), length),
            **filters,
        )
        data.attrs["units"] = SIGNAL_UNITS
        data.attrs["fs"] = float(fs)
        data.attrs["channels"] = channels
        # checksums on the small datasets too: a damaged label is as wrong as a damaged signal
        file.create_dataset(
            "labels", shape=(n_samples,), dtype=np.int32, fillvalue=-1, fletcher32=True
        )
        group = file.create_group("conditions")
        for name, units in condition_units.items():
            group.create_dataset(
                name, shape=(n_samples,), dtype=np.float64, fillvalue=np.nan, fletcher32=True
            ).attrs["units"] = units
        file.attrs["schema_version"] = SCHEMA_VERSION
        file.attrs["generator"] = f"bearingsim {__version__}"
        file.attrs["config"] = config_toml
        if seed is not None:
            file.attrs["seed"] = int(seed)
        file.attrs["bearing"] = json.dumps(bearing.to_dict())
        file.attrs["created"] = datetime.now(UTC).isoformat(timespec="seconds")
        file.attrs["label_names"] = label_names
        for name, value in extra_attrs.items():
            _set_attr(file.attrs, name, value)

    def write(self, start: int, signals, labels, conditions: dict[str, np.ndarray]) -> None:
        """Rows start..start + B: signals [B, C, L], labels [B], conditions name -> [B]. Rows
        are appended in order (start = `completed`), or written again (start < `completed`:
        the `damaged` samples of a resumed file)."""
        if start > self.completed:
            raise ValueError(
                f"rows must be written in order: expected {self.completed}, got {start}"
            )
        stop = start + len(labels)
        signals = np.asarray(signals, dtype=np.float32)
        finite = np.isfinite(signals).reshape(len(signals), -1).all(axis=1)
        if not finite.all():  # the readers would take the file for damaged
            raise ValueError(
                f"{self.path}: signals of sample {start + int(np.argmin(finite))} are NaN or "
                "infinite; a dataset holds finite values only"
            )
        write_rows(self.file["signals"], start, signals, GZIP_LEVEL)
        self.file["labels"][start:stop] = np.asarray(labels, dtype=np.int32)
        for name, values in conditions.items():
            self.file["conditions"][name][start:stop] = values
        self.file.attrs["completed_samples"] = max(stop, self.completed)
        self.file.flush()

    def finish(self) -> Path:
        """Mark the file complete (its metadata checksummed) and give it its final name."""
        if self.completed != self.n_samples:
            raise ValueError(f"{self.completed} of {self.n_samples} samples written")
        del self.file.attrs["completed_samples"]
        del self.file.attrs["run_seed"]
        self.file.attrs[METADATA_ATTR] = metadata_digest(self.file)
        self.file.close()
        os.replace(self.partial, self.path)  # still locked: no other run takes the name over
        os.close(self._lock)
        return self.path

    def close(self) -> None:
        """Close without finishing: the partial file stays for a later resume."""
        try:
            self.file.close()
        finally:  # a close that fails (after a full disk) still releases the output
            os.close(self._lock)

    def discard(self) -> None:
        """Close and delete the partial file."""
        if self.file is not None:
            self.file.close()
        self.partial.unlink(missing_ok=True)
        os.close(self._lock)


def _damaged_rows(file: h5py.File) -> list[int]:
    """The written samples (rows 0..completed_samples - 1) of a partial file whose signals
    fail their checksum or hold a non-finite value. Raises OSError where the labels or the
    conditions cannot be read."""
    file["labels"][()]
    for node in file["conditions"].values():
        node[()]
    signals = file["signals"]
    damaged = []
    for index in range(int(file.attrs["completed_samples"])):
        try:
            finite = np.isfinite(signals[index]).all()
        except OSError:
            finite = False
        if not finite:
            damaged.append(index)
    return damaged


def metadata_digest(file: h5py.File) -> str:
    """SHA-256 of what gives a dataset file's values their meaning: the schema version, the
    label names and the labels, the signals' type, shape, rate, units and channels, the
    conditions' names and units, the bearing, the config and the seed (not the creation
    time, nor extra attributes)."""
    signals = file["signals"]
    record = {
        "schema_version": _plain(file.attrs.get("schema_version")),
        "label_names": _plain(file.attrs.get("label_names")),
        "labels": hashlib.sha256(
            np.ascontiguousarray(file["labels"][()], dtype="<i4").tobytes()
        ).hexdigest(),
        "signals": [signals.dtype.str, list(signals.shape)],
        "fs": _plain(signals.attrs.get("fs")),
        "units": _plain(signals.attrs.get("units")),
        "channels": _plain(signals.attrs.get("channels")),
        "conditions": {
            name: _plain(node.attrs.get("units")) for name, node in file["conditions"].items()
        },
        "bearing": _plain(file.attrs.get("bearing")),
        "config": _plain(file.attrs.get("config")),
        "seed": _plain(file.attrs.get("seed")),
    }
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def config_differences(stored: str, wanted: str) -> list[str]:
    """'key X there, Y here' for each key that the TOML config texts `stored` and `wanted`
    set differently (dotted keys, sorted)."""

    def flat(table: dict, prefix: str = "") -> dict:
        items = {}
        for key, value in table.items():
            if isinstance(value, dict):
                items.update(flat(value, f"{prefix}{key}."))
            else:
                items[f"{prefix}{key}"] = value
        return items

    try:
        there, here = (flat(tomllib.loads(text or "")) for text in (stored, wanted))
    except (tomllib.TOMLDecodeError, TypeError):  # not TOML: the texts differ as a whole
        return [] if stored == wanted else ["the config text"]
    unset = "unset"
    return [
        f"{key} {there.get(key, unset)!r} there, {here.get(key, unset)!r} here"
        for key in sorted(there.keys() | here.keys())
        if there.get(key, unset) != here.get(key, unset)
    ]


def _plain(value):
    """An h5py attribute value as a plain Python value (lists for arrays)."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    return value


def _dataset(group: h5py.Group, name: str, ndim: int, kind: str, where: str) -> h5py.Dataset:
    node = group.get(name)
    if not isinstance(node, h5py.Dataset):
        raise DatasetError(f"{where}: missing dataset {name!r}")
    if node.ndim != ndim or node.dtype.kind not in kind:
        raise DatasetError(
            f"{where}: dataset {name!r} must be {ndim}-D of kind {kind!r}, "
            f"got shape {node.shape} dtype {node.dtype}"
        )
    return node


def _attr(node, name: str, where: str):
    if name not in node.attrs:
        raise DatasetError(f"{where}: missing attribute {name!r} of {node.name!r}")
    return _plain(node.attrs[name])


def read_dataset(path: str | Path, load_signals: bool = True) -> Dataset:
    """Read and validate a dataset file (docs/schema.md): generated or imported.

    Parameters
    ----------
    path : str or pathlib.Path
        The HDF5 file.
    load_signals : bool
        False: leave `Dataset.signals` None and read everything else (labels, conditions,
        attributes), for a quick look at a large file.

    Returns
    -------
    Dataset
        Signals in m/s^2, labels, conditions with their units, bearing, config and seed.

    Raises
    ------
    DatasetError
        For a missing or unreadable file, one of another schema version, a partial file of an
        interrupted run, a malformed field or a damaged chunk, naming the file and the field.
    """
    where = str(path)
    partial = partial_path(path)
    if not os.path.lexists(path):
        if (pid := lock_holder(partial)) is not None:
            raise DatasetError(f"{where}: no such file yet: {busy_message(partial, pid)}")
        if (progress := partial_progress(partial)) is not None:
            left = _incomplete(str(partial), progress)
            raise DatasetError(f"{where}: no such file; an interrupted run left {left}")
    with open_hdf5(path) as file, _damage_reported(where):
        return _read_open(file, where, load_signals)


@contextmanager
def _damage_reported(where: str) -> Iterator[None]:
    """h5py's errors for a damaged chunk or damaged metadata as a DatasetError naming `where`
    (a damaged datatype message raises ValueError in h5py)."""
    try:
        yield
    except DatasetError:
        raise
    except (OSError, RuntimeError, ValueError) as error:
        raise DatasetError(
            f"{where}: damaged, cannot be read ({error}); regenerate or re-import the file"
        ) from None


def _read_open(file: h5py.File, where: str, load_signals: bool) -> Dataset:
    """`read_dataset` of the open `file`."""
    if "completed_samples" in file.attrs:  # a partial file (DatasetWriter)
        total = file["signals"].shape[0] if "signals" in file else "?"
        raise DatasetError(_incomplete(where, (int(file.attrs["completed_samples"]), total)))
    version = _attr(file, "schema_version", where)
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"{where}: schema_version {version!r} is not supported (expected {SCHEMA_VERSION})"
        )
    attrs = {name: _plain(value) for name, value in file.attrs.items()}
    for name in _REQUIRED_ROOT_ATTRS:
        _attr(file, name, where)
    signals = _dataset(file, "signals", 3, "f", where)
    n_samples, n_channels, _ = signals.shape
    units = _attr(signals, "units", where)
    if units != SIGNAL_UNITS:
        raise DatasetError(f"{where}: signals units must be {SIGNAL_UNITS!r}, got {units!r}")
    channels = _attr(signals, "channels", where)
    if not isinstance(channels, list) or len(channels) != n_channels:
        raise DatasetError(
            f"{where}: signals attribute 'channels' must name {n_channels} channels, "
            f"got {channels!r}"
        )
    label_names = attrs["label_names"]
    labels = _dataset(file, "labels", 1, "iu", where)[()]
    if labels.shape != (n_samples,) or not np.all((labels >= 0) & (labels < len(label_names))):
        raise DatasetError(
            f"{where}: labels must be {n_samples} indices into label_names {label_names!r}"
        )
    group = file.get("conditions")
    if not isinstance(group, h5py.Group):
        raise DatasetError(f"{where}: missing group 'conditions'")
    conditions = {}
    for name in group:
        values = _dataset(group, name, 1, "biuf", where)
        if values.shape != (n_samples,):
            raise DatasetError(
                f"{where}: condition {name!r} has {values.shape[0]} values, expected {n_samples}"
            )
        conditions[name] = (values[()], _attr(values, "units", where))
    try:
        geometry = BearingGeometry(**json.loads(attrs["bearing"]))
    except (TypeError, ValueError) as error:
        raise DatasetError(f"{where}: attribute 'bearing' is not a bearing: {error}") from None
    if METADATA_ATTR in attrs and attrs[METADATA_ATTR] != metadata_digest(file):
        raise DatasetError(
            f"{where}: metadata checksum mismatch: an attribute that gives the values their "
            "meaning (fs, units, channels, label_names, labels, bearing, config, seed) is "
            "damaged; regenerate or re-import the file"
        )
    loaded = None
    if load_signals:
        loaded = np.empty(signals.shape, dtype=signals.dtype)
        for start, block in _signal_blocks(signals, where):
            loaded[start : start + len(block)] = block
    return Dataset(
        signals=loaded,
        shape=signals.shape,
        labels=labels,
        fs=float(_attr(signals, "fs", where)),
        channels=channels,
        label_names=label_names,
        conditions=conditions,
        config=attrs["config"],
        bearing=geometry,
        seed=attrs.get("seed"),
        attrs=attrs,
    )


def _storage(path: str | Path) -> str:
    """How the signals are stored: compression and checksums."""
    with open_hdf5(path) as file:
        node = file["signals"]
        compression, level, checksums = node.compression, node.compression_opts, node.fletcher32
    if compression == "gzip":
        text = f"gzip level {level}"
    elif compression == "lzf":
        text = "lzf (h5py only: h5dump, MATLAB and HDFView cannot read the signals)"
    else:
        text = compression or "uncompressed"
    if checksums:
        return f"{text}, fletcher32 checksums (datagen inspect --verify checks every chunk)"
    return f"{text}, no checksums"


def summarize(path: str | Path) -> str:
    """Human-readable summary of a dataset file: counts per class, condition ranges, fs,
    length and size on disk (signals are not loaded)."""
    data = read_dataset(path, load_signals=False)
    n_samples, n_channels, length = data.shape
    size = Path(path).stat().st_size
    lines = [
        f"{path}: {n_samples} samples x {n_channels} channels ({', '.join(data.channels)}) x "
        f"{length} points at {data.fs:g} Hz ({length / data.fs:g} s), {size / 1e6:.1f} MB",
        f"generator {data.attrs['generator']}, schema {data.attrs['schema_version']}, "
        f"seed {data.seed}, created {data.attrs['created']}, bearing {data.bearing.name}",
        f"signals stored {_storage(path)}",
        "classes:",
    ]
    counts = np.bincount(data.labels, minlength=len(data.label_names))
    for index, (name, count) in enumerate(zip(data.label_names, counts, strict=True)):
        lines.append(f"  {index} {name:<14} {count:>7}")
    lines.append("conditions (min .. max over the samples where they apply):")
    for name, (values, units) in sorted(data.conditions.items()):
        finite = values[np.isfinite(values)]
        span = f"{finite.min():.6g} .. {finite.max():.6g}" if finite.size else "n/a"
        lines.append(f"  {name:<28} {span:>28} {units}")
    return "\n".join(lines)


def verify(path: str | Path) -> str:
    """Read every chunk of a dataset file: its layout, labels and conditions (`read_dataset`)
    and every sample's signals, each chunk checked against its checksum and every value for
    finiteness. Returns a one-line report; raises DatasetError naming the file and the first
    damaged sample."""
    data = read_dataset(path, load_signals=False)
    where = str(path)
    with open_hdf5(path) as file, _damage_reported(where):
        for _ in _signal_blocks(file["signals"], where):
            pass
        nodes = [file["signals"], file["labels"], *file["conditions"].values()]
        unchecked = [node.name for node in nodes if not node.fletcher32]
    damaged = [name for name in unchecked if not isinstance(name, str)]
    if damaged:  # h5py gives a name that no longer decodes as UTF-8 as bytes
        raise DatasetError(
            f"{where}: damaged, the name {damaged[0]!r} is not text; regenerate or re-import "
            "the file"
        )
    checks = "every chunk's checksum matched, every signal value finite"
    if unchecked:  # a file written before the checksums (or by another tool)
        checks = (
            f"every value readable and finite; no checksums in {', '.join(unchecked)}, so "
            "damage that decodes cleanly cannot be detected there"
        )
    if METADATA_ATTR in data.attrs:  # read_dataset compared it
        checks += "; the metadata checksum matched"
    else:  # a file of an earlier version
        checks += "; no metadata checksum, so damaged attributes cannot be detected"
    return f"{path}: OK, {data.shape[0]} samples: {checks}"
