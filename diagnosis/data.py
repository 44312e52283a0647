"""Windowed PyTorch datasets over dataset files, resampled to the model's rate
(`diagnosis.resampling`), and splits that keep whole recordings and operating points out of
training.

A dataset file (`datagen.io`, docs/schema.md) holds N samples, each one recording of C channels
x L points at fs Hz. `WindowDataset` resamples each sample to the model's rate, cuts it into
fixed-length windows and applies a representation (`diagnosis.representations`); `split`
divides the samples (never windows) into training and test indices.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np
import torch

from datagen.io import Dataset, open_hdf5, read_dataset, read_signals

from .representations import Representation, make_representation
from .resampling import resample, resampled_length

DEFAULT_WINDOW = 2048
"""Default window length, samples at the model's rate."""
FEATURE_CACHE_BYTES = 256 * 2**20
"""The most bytes of computed features a WindowDataset keeps (its representation not raw)."""
SPLIT_METHODS = ("random", "by-condition")


def read_metadata(path: str | Path) -> Dataset:
    """Labels, conditions and layout of a dataset file, without its signals."""
    if not Path(path).exists():  # a FIFO or a folder: refused by read_dataset, naming it
        raise FileNotFoundError(f"{path}: no such dataset file")
    return read_dataset(path, load_signals=False)


def _sample_indices(samples, n_samples: int, path) -> np.ndarray:
    """`samples` (None: all) as distinct int64 indices into the file's N samples."""
    if samples is None:
        return np.arange(n_samples, dtype=np.int64)
    indices = np.asarray(samples)
    if indices.ndim != 1 or indices.size == 0 or not np.issubdtype(indices.dtype, np.integer):
        raise ValueError(f"{path}: samples must be a non-empty 1-D array of sample indices")
    if indices.min() < 0 or indices.max() >= n_samples or np.unique(indices).size != indices.size:
        raise ValueError(f"{path}: samples must be distinct indices in 0..{n_samples - 1}")
    return indices.astype(np.int64)


class WindowDataset(torch.utils.data.Dataset):
    """Fixed-length windows of the samples of a dataset file, through a representation.

    Window i is points starts[i] .. starts[i] + window of sample samples[i], after the sample's
    selected channels were resampled from the file's rate to the model's rate `fs` (Hz);
    window and hop are in points at that rate, the windows of a sample start at 0, hop,
    2 hop, ... and a shorter remainder at the end is dropped. Item i is (features, label):
    features float32 [C', W'] = representation(window) (C' the selected channels,
    W' = representation.output_length(window), `item_shape`), label an int64 scalar.

    Lazy: `__init__` reads only labels and conditions; the file is opened on first access in
    each process (a DataLoader worker opens its own handle, including after a fork) and one
    sample at a time is read (a whole sample, the file's chunk, kept until another is read).
    The features of a representation other than raw are kept once computed (they are
    deterministic and small: an order spectrum is a few hundred values a channel; at most
    FEATURE_CACHE_BYTES in all, else none are kept), so later epochs do not recompute them.
    No h5py handle or cache is pickled.

    Per-window metadata for evaluation, arrays of length M = len(self): `samples` (int64
    sample index in the file), `starts` (int64 first point, at the model's rate), `labels`
    (int64), `conditions` (name -> float64 values of the window's sample; units in
    `condition_units`).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        channels: Sequence[str] | None = None,
        window: int = DEFAULT_WINDOW,
        hop: int | None = None,
        representation: str | dict | Representation = "raw",
        fs: float | None = None,
        samples: Sequence[int] | np.ndarray | None = None,
        meta: Dataset | None = None,
    ):
        """path: dataset file; channels: channel names in output order (default: all);
        window, hop: points at the model's rate (hop default: window, no overlap);
        representation: a name, config dict or `Representation`; fs: the model's sampling
        rate, Hz (default: the file's); samples: the file's samples to use, e.g. one side of
        `split` (default: all, in file order); meta: the file's `read_metadata`, where the
        caller has read it (None: read here), kept as `metadata`."""
        self.path = Path(path)
        meta = read_metadata(path) if meta is None else meta
        self.metadata = meta
        n_samples, _, length = meta.shape
        if n_samples == 0:  # else every later step fails on empty arrays, naming no file
            raise ValueError(f"{path} holds no samples")
        self.channels = list(meta.channels if channels is None else channels)
        missing = [name for name in self.channels if name not in meta.channels]
        if missing or not self.channels:
            raise ValueError(
                f"{path}: no channel(s) {missing} (channels: {', '.join(meta.channels)})"
            )
        self._channel_index = [meta.channels.index(name) for name in self.channels]
        self.source_fs = meta.fs
        self.fs = float(meta.fs if fs is None else fs)
        self.window = int(window)
        self.hop = self.window if hop is None else int(hop)
        if self.window <= 0 or self.hop <= 0:
            raise ValueError(f"window and hop must be > 0 points, got {window!r} and {hop!r}")
        resampled = resampled_length(length, self.source_fs, self.fs)
        if self.window > resampled:
            raise ValueError(
                f"{path}: window of {self.window} points at {self.fs:g} Hz is longer than the "
                f"signals ({resampled} points at that rate, {length} at {self.source_fs:g} Hz)"
            )
        self.representation = make_representation(representation)
        self.label_names = meta.label_names

        chosen = _sample_indices(samples, n_samples, path)
        per_sample = 1 + (resampled - self.window) // self.hop
        self.samples = np.repeat(chosen, per_sample)
        self.starts = np.tile(np.arange(per_sample, dtype=np.int64) * self.hop, chosen.size)
        self.labels = meta.labels[self.samples].astype(np.int64)
        self.conditions = {
            name: values[self.samples] for name, (values, _) in meta.conditions.items()
        }
        self.condition_units = {name: units for name, (_, units) in meta.conditions.items()}
        self._check_representation()

        self._handle: h5py.File | None = None
        self._owner: int | None = None  # id of the process that opened _handle
        self._cache: tuple[int, np.ndarray] | None = None  # (sample, resampled [C', L'])
        feature_bytes = 4 * len(self) * int(np.prod(self.item_shape))
        keep = self.representation.name != "raw" and feature_bytes <= FEATURE_CACHE_BYTES
        self._features: dict[int, np.ndarray] | None = {} if keep else None

    def _check_representation(self) -> None:
        rpm = None
        if self.representation.needs_rpm:
            if "rpm" not in self.conditions:
                raise ValueError(
                    f"{self.path}: representation {self.representation.name!r} needs the "
                    f"condition 'rpm' (shaft speed), which the file lacks"
                )
            rpm = self.conditions["rpm"]
            bad = np.unique(self.samples[~(rpm > 0)])
            if bad.size:
                raise ValueError(
                    f"{self.path}: condition 'rpm' must be > 0 for representation "
                    f"{self.representation.name!r}, got NaN or <= 0 for samples {bad.tolist()}"
                )
        try:
            self.representation.check(self.fs, rpm)
        except ValueError as error:
            raise ValueError(f"{self.path}: {error}") from None

    @property
    def item_shape(self) -> tuple[int, int]:
        """(C', W') of every item's features."""
        return len(self.channels), self.representation.output_length(self.window)

    @property
    def input_config(self) -> dict:
        """The model-side settings, JSON-serializable: ``WindowDataset(path, **input_config)``
        prepares another file the same way."""
        return {
            "channels": self.channels,
            "window": self.window,
            "hop": self.hop,
            "fs": self.fs,
            "representation": self.representation.config,
        }

    def __len__(self) -> int:
        return self.samples.size

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        kept = None if self._features is None else self._features.get(index)
        if kept is not None:  # a copy: the caller may change its tensor in place
            return torch.from_numpy(kept.copy()), torch.tensor(self.labels[index])
        start = int(self.starts[index])
        window = self._resampled(int(self.samples[index]))[:, start : start + self.window]
        rpm = self.conditions["rpm"][index] if self.representation.needs_rpm else None
        features = self.representation(window, self.fs, rpm)
        if self._features is not None:
            self._features[index] = features.copy()
        return torch.from_numpy(features), torch.tensor(self.labels[index])

    def _resampled(self, sample: int) -> np.ndarray:
        """The selected channels of `sample` at the model's rate, [C', L']."""
        if self._cache is None or self._cache[0] != sample:
            if self._handle is None or self._owner != os.getpid():
                self._handle = open_hdf5(self.path)
                self._owner = os.getpid()
            # checked: a damaged chunk or a non-finite value is a DatasetError naming the sample
            signal = read_signals(self._handle["signals"], sample, sample + 1, str(self.path))
            signal = signal[0, self._channel_index]
            self._cache = (sample, resample(signal, self.source_fs, self.fs))
        return self._cache[1]

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.update(_handle=None, _owner=None, _cache=None)
        if state["_features"] is not None:
            state["_features"] = {}
        return state


def condition_groups(values: np.ndarray, bins: int | Sequence[float] | None = None) -> np.ndarray:
    """Group index (int64, from 0) of each of `values` [N]: with `bins` None one group per
    distinct value (e.g. a recording id); an int, that many equal-width bands between the
    smallest and the largest value; a sequence, the ascending band edges (every value must lie
    within them; a value on an inner edge goes to the band above). Raises ValueError for NaN
    values."""
    values = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{np.count_nonzero(~np.isfinite(values))} values are NaN or infinite")
    if bins is None:
        return np.unique(values, return_inverse=True)[1].astype(np.int64)
    if isinstance(bins, int | np.integer):
        if bins < 1:
            raise ValueError(f"bins must be >= 1, got {bins}")
        edges = np.linspace(values.min(), values.max(), bins + 1)
    else:
        edges = np.asarray(bins, dtype=np.float64)
        if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
            raise ValueError(f"bin edges must be >= 2 ascending values, got {list(edges)}")
        if values.min() < edges[0] or values.max() > edges[-1]:
            raise ValueError(
                f"values {values.min():g} .. {values.max():g} lie outside the bin edges "
                f"{edges[0]:g} .. {edges[-1]:g}"
            )
    band = np.searchsorted(edges, values, side="right") - 1
    return np.clip(band, 0, edges.size - 2).astype(np.int64)


def stratified_group_split(
    labels: np.ndarray, groups: np.ndarray, test_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(train, test) positions into `labels` [N] such that each group of `groups` [N] lies
    wholly on one side and each class's share on the test side comes close to `test_fraction`.

    Greedy, seeded: the groups are visited in a random order and each goes to the test side if
    that brings the per-class test counts closer (sum of absolute differences) to
    test_fraction x the class counts. If no group does (each alone overshoots), the one that
    overshoots least is held out; one group always stays in training. With one sample per
    group this is a stratified random split (per class, round(test_fraction x count) samples,
    halves rounded down)."""
    labels, groups = np.asarray(labels), np.asarray(groups)
    if not 0 < test_fraction < 1:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction!r}")
    group_ids, group_of = np.unique(groups, return_inverse=True)
    if group_ids.size < 2:
        raise ValueError(f"need at least 2 groups to split, got {group_ids.size}")
    _, class_of = np.unique(labels, return_inverse=True)
    counts = np.zeros((group_ids.size, class_of.max() + 1))
    np.add.at(counts, (group_of, class_of), 1)
    target = test_fraction * counts.sum(axis=0)

    order = np.random.default_rng(seed).permutation(group_ids.size)
    held_out = np.zeros(group_ids.size, dtype=bool)
    test_counts = np.zeros_like(target)
    for group in order:
        after = test_counts + counts[group]
        closer = np.abs(after - target).sum() < np.abs(test_counts - target).sum()
        if closer and held_out.sum() < group_ids.size - 1:
            held_out[group] = True
            test_counts = after
    if not held_out.any():
        deviation = np.abs(counts - target).sum(axis=1)
        held_out[order[np.argmin(deviation[order])]] = True
    test = held_out[group_of]
    return np.flatnonzero(~test), np.flatnonzero(test)


def split(
    path: str | Path,
    *,
    method: str = "random",
    test_fraction: float = 0.2,
    seed: int = 0,
    condition: str | None = None,
    bins: int | Sequence[float] | None = None,
    samples: Sequence[int] | np.ndarray | None = None,
    meta: Dataset | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Split the samples of a dataset file into (train, test) sample indices, sorted int64
    arrays that together hold every sample once; pass them as `WindowDataset(samples=...)`.

    method "random": by sample, so all windows of a sample (one recording) fall on one side;
    "by-condition": whole groups of `condition` (a name in the file's ``conditions/``) are
    held out, the groups formed by `condition_groups(values, bins)`: bands of e.g. "rpm" or
    "load_n" (`bins` an int or the band edges), or one group per distinct value (`bins` None,
    e.g. a "recording" id of real data). Both are seeded and stratified by class where the
    groups allow (`stratified_group_split`). `samples` restricts the split to those samples
    (e.g. the training side of an earlier split, to carve out a validation set). `meta`: the
    file's `read_metadata`, where the caller has read it (None: read here)."""
    meta = read_metadata(path) if meta is None else meta
    chosen = _sample_indices(samples, meta.shape[0], path)
    if method not in SPLIT_METHODS:
        raise ValueError(f"unknown split method {method!r}; known: {', '.join(SPLIT_METHODS)}")
    if method == "random" and (condition is not None or bins is not None):
        raise ValueError("split: condition and bins apply to method 'by-condition' only")
    if method == "by-condition" and condition not in meta.conditions:
        raise ValueError(
            f"{path}: split by-condition needs a condition of the file, got {condition!r} "
            f"(conditions: {', '.join(sorted(meta.conditions))})"
        )
    try:
        if method == "random":
            groups = chosen
        else:
            groups = condition_groups(meta.conditions[condition][0][chosen], bins)
        train, test = stratified_group_split(meta.labels[chosen], groups, test_fraction, seed)
    except ValueError as error:
        where = f"condition {condition!r}" if condition else "random split"
        raise ValueError(f"{path}: {where}: {error}") from None
    return np.sort(chosen[train]), np.sort(chosen[test])
