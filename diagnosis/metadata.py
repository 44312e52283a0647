"""A model's checkpoint dict without its weights, the fingerprint of its training file, and
the checks of a file against what the model was made for.

`checkpoint_dict` is what every `diagnosis.estimators.Classifier` carries as ``meta`` and
`diagnosis.checkpoint` writes beside the weights (its keys: `diagnosis.checkpoint`);
`data_fingerprint` identifies a dataset file in it, `bearing_record` the bearing, and
`bearing_mismatch` compares that with a file's. `built_on` gives the samples of a file that a
healthy-baseline training file was built from (`datagen.baseline`). Below the estimators and
the envelope method, which make the dict, and the checkpoint files, which store it.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from datagen import __version__
from datagen.geometry import BearingGeometry, characteristic_frequencies
from datagen.io import Dataset, file_sha256, read_dataset

FORMAT = "bearingsim-diagnosis-model"
FORMAT_VERSION = 1


def data_fingerprint(path: str | Path, meta: Dataset | None = None) -> dict:
    """Identity of a dataset file: ``{"file": name, "sha256": hex, "samples": N}``, the hash
    over its labels (int32 little-endian), its label names (one per line) and its ``config``
    attribute, so regenerating the same config and seed gives the same fingerprint. `meta`:
    the file's metadata, where the caller has read it (None: read here)."""
    meta = read_dataset(path, load_signals=False) if meta is None else meta
    digest = hashlib.sha256(np.ascontiguousarray(meta.labels, dtype="<i4").tobytes())
    digest.update("\n".join(meta.label_names).encode())
    digest.update(meta.config.encode())
    return {"file": Path(path).name, "sha256": digest.hexdigest(), "samples": meta.shape[0]}


def checkpoint_dict(
    *,
    model_name: str,
    model_config: dict,
    label_names: Sequence[str],
    input_config: dict,
    training: dict,
    data: dict,
) -> dict:
    """The checkpoint's metadata (everything but the weights or estimator), plain types."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "bearingsim_version": __version__,
        "model": {"name": model_name, "config": dict(model_config)},
        "label_names": list(label_names),
        "input": dict(input_config),
        "training": dict(training),
        "data": dict(data),
    }


def fault_orders(geometry: BearingGeometry) -> dict[str, float]:
    """BPFO, BPFI, BSF and FTF of `geometry` in orders (multiples of the shaft speed)."""
    rates = characteristic_frequencies(geometry, 1.0)
    return {name: float(rates[name]) for name in ("bpfo", "bpfi", "bsf", "ftf")}


def bearing_record(geometry: BearingGeometry) -> dict:
    """The checkpoint's ``bearing``: the training file's bearing by name and `fault_orders`,
    the orders its fault lines lie at in every window the model saw."""
    return {"name": geometry.name, "orders": fault_orders(geometry)}


def bearing_mismatch(model: str, bearing: dict, fs: float, data: str | Path, meta: Dataset):
    """The message where dataset file `data` (metadata `meta`) holds a bearing of other fault
    orders than `bearing` (a `bearing_record`) of `model` (its name in the message) at the
    model's rate `fs` Hz, naming both bearings and rates; None where the orders agree (a rate
    that differs is resampled, `diagnosis.resampling`)."""
    orders = fault_orders(meta.bearing)
    trained = bearing["orders"]
    if np.allclose([orders[name] for name in trained], list(trained.values())):
        return None
    return (
        f"{model} was made for bearing {bearing['name']} at {fs:g} Hz; {data} is bearing "
        f"{meta.bearing.name} at {meta.fs:g} Hz, whose fault lines lie at other orders (BPFO "
        f"{orders['bpfo']:.3f}, not {trained['bpfo']:.3f})"
    )


OTHER_BEARING = "--other-bearing"
"""The option of evaluate, predict and transfer that scores a neural model on a file of
another bearing, with a warning (docs/diagnosis.md)."""


def bearing_warning(mismatch: str | None, allowed: bool) -> str | None:
    """The warning of a `bearing_mismatch` message where `allowed` (OTHER_BEARING given);
    None where there is no mismatch. Raises ValueError with the message otherwise: a neural
    model reads another bearing's fault lines at orders it never saw them at."""
    if mismatch is None:
        return None
    if not allowed:
        raise ValueError(f"{mismatch}; {OTHER_BEARING} scores it anyway (a study, not a diagnosis)")
    return f"warning: {mismatch}: scored as {OTHER_BEARING} asks"


def built_on(records, data: str | Path) -> np.ndarray:
    """The sorted samples of dataset file `data` that a model or file was built on: the union
    over `records` (each None or a dict of ``samples`` and the ``sha256`` of their file, e.g.
    a `datagen.baseline.BASELINE_ATTR` record) of those whose ``sha256`` is the file's; empty
    where none is."""
    records = [record for record in records if record is not None]
    sha256 = file_sha256(data) if records else None
    used = {sample for r in records if r.get("sha256") == sha256 for sample in r["samples"]}
    return np.array(sorted(used), dtype=np.int64)
