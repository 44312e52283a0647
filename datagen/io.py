"""The HDF5 dataset file: writer, reader and the atomic-output helper.

Layout (schema version 1; docs/config.md, section "Dataset file"):

- ``signals``: float32 [N, C, L], one sample per chunk (1, C, L), gzip + shuffle; attributes
  ``units`` ("m/s^2"), ``fs`` (Hz) and ``channels`` (C names, e.g. ["x", "y"]).
- ``labels``: int32 [N], an index into the root attribute ``label_names``.
- ``conditions/<name>``: one 1-D [N] dataset per operating condition, attribute ``units``.
- root attributes: ``schema_version``, ``generator``, ``config`` (resolved config, TOML),
  ``seed`` (absent when None), ``bearing`` (geometry, JSON), ``created`` (ISO 8601 UTC),
  ``label_names`` and any extra attributes of the writer.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .geometry import BearingGeometry

SCHEMA_VERSION = 1
SIGNAL_UNITS = "m/s^2"
RESERVED_ATTRS = ("schema_version", "generator", "config", "seed", "bearing", "created")
_REQUIRED_ROOT_ATTRS = ("generator", "config", "bearing", "created", "label_names")


class DatasetError(ValueError):
    """A file is not a readable dataset of this schema."""


@dataclass(frozen=True)
class Dataset:
    """Contents of a dataset file.

    signals: [N, C, L] float32, m/s^2; labels: [N] int32, index into label_names;
    conditions: name -> ([N] values, units); attrs: every root attribute as plain Python
    values (extra attributes of the writer included)."""

    signals: np.ndarray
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
    path = Path(path)
    # Same directory, so os.replace is an atomic rename; hidden so globs skip it.
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        yield temporary
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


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
) -> Path:
    """Write N samples of C channels x L points (m/s^2, sampled at `fs` Hz) atomically.

    labels: [N] indices into `label_names`; conditions: name -> ([N] values, units);
    extra_attrs: further root attributes (names must not clash with the schema's)."""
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

    path = Path(path)
    with atomic_output(path) as temporary, h5py.File(temporary, "x") as file:
        data = file.create_dataset(
            "signals",
            data=signals,
            chunks=(1, n_channels, signals.shape[2]),
            compression="gzip",
            shuffle=True,  # byte-shuffling roughly doubles gzip's ratio on float32 samples
        )
        data.attrs["units"] = SIGNAL_UNITS
        data.attrs["fs"] = float(fs)
        data.attrs["channels"] = channels
        file.create_dataset("labels", data=labels.astype(np.int32))
        group = file.create_group("conditions")
        for name, (values, units) in conditions.items():
            group.create_dataset(name, data=np.asarray(values)).attrs["units"] = units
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
    return path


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


def read_dataset(path: str | Path) -> Dataset:
    """Read and validate a dataset file; DatasetError names the file and the bad field."""
    where = str(path)
    try:
        file = h5py.File(path, "r")
    except OSError as error:
        raise DatasetError(f"{where}: cannot open as HDF5: {error}") from None
    with file:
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
                    f"{where}: condition {name!r} has {values.shape[0]} values, "
                    f"expected {n_samples}"
                )
            conditions[name] = (values[()], _attr(values, "units", where))
        try:
            geometry = BearingGeometry(**json.loads(attrs["bearing"]))
        except (TypeError, ValueError) as error:
            raise DatasetError(f"{where}: attribute 'bearing' is not a bearing: {error}") from None
        return Dataset(
            signals=signals[()],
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
