"""Training a classifier on a dataset file: hyper-parameters, windows, split, run directory.

`train(data, out, config)` splits the file's samples into training and validation
(`diagnosis.data.split`, seeded), then fits the model (`diagnosis.estimators`):

- a neural model (`diagnosis.models`): Adam on the cross-entropy, one pass over the shuffled
  training windows per epoch, the validation loss and accuracy after each epoch; training
  stops when the validation loss has not improved for `patience` epochs and the weights of
  the best epoch are kept (`diagnosis.fitting`);
- a classical model (`diagnosis.classical`, "rf" / "svm"): one fit on the features of the training
  windows (`diagnosis.classical.window_features`).

It writes into the run directory `out`, each file atomically and only once training is done:
the model (``model.pt`` or ``model.skops``, `diagnosis.checkpoint`), ``metrics.json`` (the
history per epoch, the windows in points (`resolve_windows`), the split and the report of the
best model on the validation windows, `diagnosis.metrics.classification_report`) and, for
neural models, ``training_curve.png``.

Distributed data parallel (`diagnosis.distributed`): started by ``torchrun``, every process
trains a copy of the neural model on its shard of the windows and takes the same
early-stopping decision; only rank 0 logs and writes. Without torchrun the same code runs as
a world of one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from datagen.baseline import BASELINE_ATTR, baseline_samples
from datagen.budget import BudgetError, free_memory, size_text
from datagen.faults import UNKNOWN
from datagen.io import Dataset

from .checkpoint import save_checkpoint
from .config import DEVICES, MIN_WINDOW, TrainConfig, windowing
from .data import WindowDataset, read_metadata, split
from .distributed import World, process_group
from .estimators import Classifier, classifier_class
from .fitting import Log, log_to_stderr
from .metadata import bearing_record, checkpoint_dict, data_fingerprint
from .metrics import DEFAULT_BANDS, dataset_report
from .models import build_model
from .plots import plot_training_curve
from .reports import write_json
from .resampling import resampled_length

METRICS_FILE = "metrics.json"
CURVE_FILE = "training_curve.png"


def median_rpm(data: str | Path, name: str = "window", meta: Dataset | None = None) -> float:
    """The shaft speed, rpm, a window in revolutions is sized at: the median of the `rpm`
    condition of dataset file `data` (its samples with rpm > 0). Median: one window length
    serves every sample (a model's input has one length), and the median is the typical speed
    of a randomized range or the speed of a file at one speed, whatever its extremes. Raises
    ValueError naming the file if it has no rpm. `meta`: the file's `read_metadata`, where
    the caller has read it (None: read here)."""
    conditions = (read_metadata(data) if meta is None else meta).conditions
    rpm = conditions["rpm"][0] if "rpm" in conditions else np.array([])
    rpm = rpm[np.isfinite(rpm) & (rpm > 0)]
    if rpm.size == 0:
        raise ValueError(
            f"{data}: {name} in shaft revolutions needs the condition 'rpm' (> 0), which the "
            "file lacks; give it in points or seconds (e.g. 4096, 0.34s)"
        )
    return float(np.median(rpm))


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """The torch device of `name` ("cpu" or "cuda"; a CUDA process uses GPU `local_rank`).
    Raises ValueError when CUDA is asked for and not available."""
    if name not in DEVICES:
        raise ValueError(f"device {name!r} is not one of {', '.join(DEVICES)}")
    if name == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise ValueError(
            f"device 'cuda': CUDA is not available to torch {torch.__version__} (no GPU "
            "visible, or a CPU-only build); allowed here: cpu"
        )
    if local_rank >= torch.cuda.device_count():
        raise ValueError(
            f"device 'cuda': local rank {local_rank} but only {torch.cuda.device_count()} GPU(s)"
        )
    return torch.device("cuda", local_rank)


def split_samples(
    data: Path, config: TrainConfig, meta: Dataset | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(training, validation) sample indices of `data` by `config`'s split settings (`meta`:
    its metadata, None: read here)."""
    if config.split == "random":
        return split(data, test_fraction=config.val_fraction, seed=config.seed, meta=meta)
    return split(
        data,
        method="by-condition",
        test_fraction=config.val_fraction,
        seed=config.seed,
        condition=config.split_condition,
        bins=config.split_bins or None,
        meta=meta,
    )


def resolve_windows(
    config: TrainConfig, data: str | Path, meta: Dataset | None = None
) -> tuple[TrainConfig, dict]:
    """(`config` with its window and hop in points at the model's rate, the record of it) for
    training on dataset file `data`: seconds x fs, revolutions x 60 / `median_rpm(data)` x
    fs, rounded; fs the model's rate (`config.fs`, else the file's). The record, JSON:
    ``window``, ``hop`` as given; ``window_points``, ``hop_points``; ``fs`` (Hz); ``rpm``
    (the reference speed, rpm; None when neither is in revolutions). Raises ValueError naming
    the file where revolutions meet a file without rpm, or a window below MIN_WINDOW points.
    `meta`: the file's `read_metadata`, where the caller has read it (None: read here)."""
    meta = read_metadata(data) if meta is None else meta
    fs = config.fs or meta.fs
    given = {"window": config.window, "hop": config.hop}
    units = {name: windowing(value, name) for name, value in given.items() if value is not None}
    revolving = [name for name, (_, unit) in units.items() if unit == "rev"]
    rpm = median_rpm(data, revolving[0], meta) if revolving else None
    per_unit = {"points": 1, "s": fs}  # points per unit
    if rpm is not None:
        per_unit["rev"] = 60 / rpm * fs
    points = {name: round(amount * per_unit[unit]) for name, (amount, unit) in units.items()}
    rpm_note = f" at the median speed {rpm:g} rpm" if rpm is not None else ""
    if points["window"] < MIN_WINDOW:
        raise ValueError(
            f"{data}: window {config.window!r} is {points['window']} points at {fs:g} Hz"
            f"{rpm_note}, fewer than {MIN_WINDOW}"
        )
    if points.get("hop", 1) < 1:
        raise ValueError(f"{data}: hop {config.hop!r} is 0 points at {fs:g} Hz{rpm_note}")
    record = {
        **given,
        "window_points": points["window"],
        "hop_points": points.get("hop", points["window"]),
        "fs": float(fs),
        "rpm": rpm,
    }
    return replace(config, window=points["window"], hop=points.get("hop")), record


def window_text(windows: dict) -> str:
    """The `resolve_windows` record in words, for the logs: "window 10rev = 4114 points at
    12000 Hz (1750 rpm)"."""
    given = windows["window"]
    text = f"window {given} = " if isinstance(given, str) else "window "
    text += f"{windows['window_points']} points at {windows['fs']:g} Hz"
    if windows["rpm"] is not None:
        text += f" ({windows['rpm']:g} rpm)"
    if windows["hop_points"] != windows["window_points"]:
        text += f", hop {windows['hop_points']}"
    return text


def window_dataset(
    data: Path, config: TrainConfig, samples=None, meta: Dataset | None = None
) -> WindowDataset:
    """The windows of `samples` of `data` (default: all) as `config` sets them (channels,
    window, hop, rate, input); its window and hop in points (`resolve_windows`); `meta`: the
    file's metadata, None: read here."""
    for name in ("window", "hop"):
        if not isinstance(getattr(config, name), int | None):
            raise TypeError(f"{name} {getattr(config, name)!r}: resolve_windows first")
    return WindowDataset(
        data,
        channels=config.channels,
        window=config.window,
        hop=config.hop,
        representation=config.representation,
        fs=config.fs,
        samples=samples,
        meta=meta,
    )


COUNTED_ON_CPU = 100_000
"""Windows of at most this many values (channels x points) have `forward_values` counted by one
forward pass on the CPU (a few MB for the models here, milliseconds), larger ones on the meta
device (nothing allocated; its first call costs about 1.5 s of set-up, a tenth of a small
transfer run)."""


def forward_values(name: str, model_config: dict, item_shape: tuple[int, int]) -> int:
    """Values the layers of neural model `name` output for one window of `item_shape` (what
    training keeps for the backward pass), counted by a forward pass of one zero window: on
    the CPU for a window of up to COUNTED_ON_CPU values, else on PyTorch's meta device (the
    model's shapes only, nothing allocated, so even a window too large to train on is
    counted)."""
    device = "cpu" if math.prod(item_shape) <= COUNTED_ON_CPU else "meta"
    with torch.device(device):  # seeded: the caller's random state untouched
        model = build_model(name, model_config, seed=0).eval()
    counted = []
    for module in model.modules():
        if not any(module.children()):
            module.register_forward_hook(lambda _, __, output: counted.append(output.numel()))
    with torch.no_grad():
        model(torch.zeros((1, *item_shape), device=device))
    return sum(counted)


def check_memory(
    classifier: type[Classifier],
    config: TrainConfig,
    datasets: Sequence[WindowDataset],
    members: int = 1,
) -> None:
    """Refuse, before any window is read, a training that the memory available cannot hold
    (BudgetError, a ValueError, naming the options that set its size). The estimate: the
    windows handled at a time (a neural model: a batch of each of the `members` trained at
    once, `diagnosis.stacking`, float32, and the values its layers output for each,
    `forward_values`; a classical model: every window of a set, whose features are computed
    at once) and the longest sample of `datasets` resampled to the model's rate
    (`WindowDataset` reads a sample whole)."""
    first = datasets[0]
    channels, length = first.item_shape
    at_once, options = max(map(len, datasets)), "--fs or --window"
    windows = f"{at_once} windows"
    per_window = channels * length
    if classifier.kind == "torch":
        at_once, options = members * config.batch_size, "--fs, --window or --batch-size"
        windows = f"{config.batch_size} windows"
        if members > 1:
            windows = f"{members} members x {windows}"
            options = "--fs, --window, --batch-size or --members"
        model_config = classifier.model_config(config, first)
        per_window += forward_values(config.model, model_config, first.item_shape)
    sample = max(resampled_length(d.metadata.shape[2], d.source_fs, d.fs) for d in datasets)
    needed = 4 * (at_once * per_window + len(first.channels) * sample)  # float32
    available = free_memory()
    if available is not None and needed > available:
        raise BudgetError(
            f"{first.path}: training {config.model} needs about {size_text(needed)} of memory "
            f"({windows} of {channels} x {length} points at a time, samples of {sample} points "
            f"at {first.fs:g} Hz), {size_text(available)} are available: lower {options}"
        )


def training_meta(
    classifier: type[Classifier],
    config: TrainConfig,
    given: TrainConfig,
    train_set,
    data: Path,
    meta: Dataset | None = None,
) -> dict:
    """The checkpoint dict (no weights) of a `classifier` trained on `train_set` of file
    `data` (metadata `meta`, None: read here) with `config` (windows resolved to points);
    `given` is the config as given (window and hop in the user's units), the run's training
    record. Its ``bearing`` is the file's (`bearing_record`), and its ``data`` holds the
    file's healthy-baseline record (`datagen.baseline.BASELINE_ATTR`) where it has one, so
    that the real samples it was built on are known wherever the model is scored."""
    trained_on = train_set.metadata
    baseline = baseline_samples(trained_on.attrs)
    extra = {} if baseline is None else {BASELINE_ATTR: baseline}
    checkpoint = checkpoint_dict(
        model_name=config.model,
        model_config=classifier.model_config(config, train_set),
        label_names=train_set.label_names,
        input_config=train_set.input_config,
        training=given.to_dict(),
        data={**data_fingerprint(data, meta), **extra},
    )
    return {**checkpoint, "bearing": bearing_record(trained_on.bearing)}


def train(data: str | Path, out: str | Path, config: TrainConfig, log: Log = log_to_stderr):
    """Train `config.model` on dataset file `data` and write the run directory `out` (module
    docstring).

    Parameters
    ----------
    data
        The training file: its samples are split into training and validation.
    out
        The run directory (it may exist; the files train writes there are replaced).
        ``diagnosis train`` gives a hidden folder that it publishes as ``--out`` when the
        run is complete (`datagen.cliutil.run_directory`).
    config
        The model and hyper-parameters.
    log
        Where the progress lines go (rank 0 only).

    Returns
    -------
    dict or None
        The metrics written to ``metrics.json`` (None in the processes other than rank 0).

    Raises
    ------
    ValueError
        For bad inputs, naming the file or field, before anything is written.
    """
    data, out = Path(data), Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} is a file, not a run directory")
    world = World.from_env()
    device = resolve_device(config.device, world.local_rank)
    classifier = classifier_class(config.model)
    if world.size > 1 and not classifier.distributed:
        raise ValueError(
            f"the classical classifier {config.model!r} trains in one process, not under torchrun"
        )
    train_samples, val_samples = split_samples(data, config)
    check_split_classes(data, train_samples, val_samples, log if world.rank == 0 else None)
    given = config  # window and hop as given: the checkpoint's training record
    config, window_record = resolve_windows(given, data)
    train_set = window_dataset(data, config, train_samples)
    val_set = window_dataset(data, config, val_samples)
    for dataset in (train_set, val_set):
        classifier.check_input(dataset)
    check_memory(classifier, config, [train_set, val_set])
    meta = training_meta(classifier, config, given, train_set, data)
    trained = classifier(meta, world=world, device=device, log=log)
    if world.rank == 0:
        log(
            f"training {config.model} on {data}: {len(train_set)} windows of "
            f"{train_samples.size} samples, validation {len(val_set)} windows of "
            f"{val_samples.size} samples ({config.split} split), {window_text(window_record)}, "
            f"input {config.input} {list(train_set.item_shape)}, device {device}, "
            f"{world.size} process(es){'' if trained.torch_threads is None else thread_text()}"
        )
    with process_group(world, device):
        trained.fit(train_set, val_set)
    if world.rank != 0:
        return None

    proba = trained.predict_proba(val_set, device=device)
    report = dataset_report(val_set, proba, trained.label_names, DEFAULT_BANDS)
    metrics = {
        "model": config.model,
        "history": trained.history_,
        "best_epoch": trained.best_epoch_,
        "epochs_run": len(trained.history_),
        "world_size": world.size,
        "torch_threads": trained.torch_threads,
        "windows": window_record,
        "split": {
            "method": config.split,
            "condition": None if config.split == "random" else config.split_condition,
            "train_samples": train_samples.tolist(),
            "validation_samples": val_samples.tolist(),
            "train_windows": len(train_set),
            "validation_windows": len(val_set),
        },
        "validation": report,
    }
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / METRICS_FILE, metrics)
    if trained.history_:
        title = f"{config.model} on {data.name}"
        plot_training_curve(trained.history_, trained.best_epoch_, out / CURVE_FILE, title=title)
    save_checkpoint(out, trained)
    log(f"validation accuracy {report['accuracy']:.4f}, macro-F1 {report['macro_f1']:.4f}")
    return metrics


def thread_text() -> str:
    """', N torch thread(s)': the trained weights depend on the count (diagnosis/threads.py)."""
    return f", {torch.get_num_threads()} torch thread(s)"


def check_split_classes(
    data: Path, train_samples, val_samples, log: Log | None, meta: Dataset | None = None
) -> None:
    """Refuse a file with unlabelled samples (`UNKNOWN`: nothing to learn from them) and a
    training split of fewer than two classes (ValueError naming the file and the classes
    present). A class without validation samples, or without training samples, is
    only a warning (to `log`, unless None): real data with one recording of a class, split by
    recording, cannot have both, and the model still learns what training holds; the warning
    says which classes the validation figures and early stopping leave out. `meta`: the
    file's metadata where already read (`diagnosis.data.read_metadata`)."""
    meta = read_metadata(data) if meta is None else meta

    def classes(samples) -> list[str]:
        return [meta.label_names[label] for label in np.unique(meta.labels[samples])]

    trained, validated = classes(train_samples), classes(val_samples)
    if UNKNOWN in meta.label_names and (meta.labels == meta.label_names.index(UNKNOWN)).any():
        raise ValueError(
            f"{data}: holds unlabelled samples ({UNKNOWN!r}), which a classifier cannot learn "
            "from: train on a labelled file (e.g. simulated with datagen generate --match) and "
            "give this one as the target of diagnosis transfer or to diagnosis predict"
        )
    if len(trained) < 2:
        in_file = classes(np.arange(meta.shape[0]))
        if len(in_file) < 2:
            raise ValueError(
                f"{data}: only class {', '.join(in_file)} is present; a classifier needs "
                "samples of at least 2 classes"
            )
        raise ValueError(
            f"{data}: the training split holds only class {', '.join(trained)} (the file has "
            f"{', '.join(in_file)}); a classifier needs at least 2: hold out less or split "
            "otherwise"
        )
    if log is None:
        return
    unvalidated = [name for name in trained if name not in validated]
    if unvalidated:
        log(
            f"warning: {data}: no validation windows of class(es) {', '.join(unvalidated)}: "
            "the validation figures and early stopping do not see them"
        )
    untrained = [name for name in validated if name not in trained]
    if untrained:
        log(
            f"warning: {data}: no training windows of class(es) {', '.join(untrained)}: the "
            "model cannot learn them"
        )
