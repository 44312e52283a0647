"""Training a classifier on a dataset file: split, fit, early stopping, run directory.

`train(data, out, config)` splits the file's samples into training and validation
(`diagnosis.data.split`, seeded), then

- for a neural model (`diagnosis.models`): Adam on the cross-entropy, one pass over the
  shuffled training windows per epoch, the validation loss and accuracy after each epoch;
  training stops when the validation loss has not improved for `patience` epochs and the
  weights of the best epoch are kept;
- for a baseline (`diagnosis.baselines`, "rf" / "svm"): one fit on the features of the
  training windows (`diagnosis.evaluation.window_features`).

It writes into the run directory `out`, each file atomically and only once training is done:
the model (``model.pt`` or ``model.skops``, `diagnosis.checkpoint`), ``metrics.json`` (the
history per epoch, the windows in points (`resolve_windows`), the split and the report of the
best model on the validation windows, `diagnosis.evaluation.classification_report`) and, for
neural models, ``training_curve.png``.

Distributed data parallel: started by ``torchrun`` (which sets RANK, LOCAL_RANK and
WORLD_SIZE), every process joins the process group (NCCL on CUDA, Gloo on the CPU), trains a
DistributedDataParallel copy of the model on its shard of each epoch's shuffled windows
(DistributedSampler) and validates on its share of the validation windows; losses and counts
are summed over the processes, so every process takes the same early-stopping decision. Only
rank 0 logs and writes. Without torchrun the same code runs as a world of one.
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from numbers import Integral
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, Subset

from datagen.io import atomic_output

from .baselines import BASELINES, make_baseline
from .checkpoint import (
    SKLEARN_FILE,
    TORCH_FILE,
    TrainedModel,
    checkpoint_dict,
    data_fingerprint,
    save_checkpoint,
)
from .data import SPLIT_METHODS, WindowDataset, _read_metadata, split
from .evaluation import (
    DEFAULT_BANDS,
    check_baseline_input,
    dataset_report,
    predict_proba,
    window_features,
    write_json,
)
from .models import MODELS, build_model
from .representations import REPRESENTATIONS, make_representation

ENVELOPE_INPUTS = ("envelope", "order")
"""The inputs that band-pass before their Hilbert envelope (`TrainConfig.band`)."""
NEURAL_INPUT_OPTIONS = ("augment_snr", "band", "max_order", "order_bins")
"""`TrainConfig` fields that shape the neural models' input only: a baseline refuses them set
(it reads raw windows), and `diagnosis benchmark` clears them for its baselines."""

METHODS = (*MODELS, *BASELINES)
"""Names `TrainConfig.model` accepts: the neural models, then the baselines."""
DEFAULT_INPUTS = {"resnet1d": "order", "wdcnn": "raw", **dict.fromkeys(BASELINES, "raw")}
"""The input of each model where `TrainConfig.input` is None: the ResNet reads the order
spectrum (the sim-to-real recipe that measures best, docs/diagnosis.md); WDCNN raw windows (its
wide first kernel needs >= 256 points, more than the order input's 201 bins); the baselines
compute their own features from raw windows."""
WINDOW_FORMS = "points (4096), seconds (0.34s) or shaft revolutions (10rev)"
"""The forms `TrainConfig.window` and `hop` accept, for error messages."""
MIN_WINDOW = 64
"""Fewest points a window may resolve to: the ResNet's shortest input (its total stride)."""
_WINDOW_SPEC = re.compile(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z]*)\s*")
DEVICES = ("cpu", "cuda")
LR_SCHEDULES = ("constant", "cosine")
METRICS_FILE = "metrics.json"
CURVE_FILE = "training_curve.png"
Log = Callable[[str], None]


def log_to_stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def window_spec(value, name: str = "window") -> tuple[float, str]:
    """(amount, unit) of a window or hop as `TrainConfig` takes it: an int or a string of
    digits, points at the model's rate (unit "points"); "0.34s", seconds ("s"); "10rev", shaft
    revolutions ("rev"). Raises ValueError naming `name` and the accepted forms."""
    if isinstance(value, Integral) and not isinstance(value, bool):
        amount, unit = float(value), "points"
    else:
        match = _WINDOW_SPEC.fullmatch(value) if isinstance(value, str) else None
        if match is None:
            raise ValueError(f"{name} {value!r}: give {WINDOW_FORMS}")
        if match[2] not in ("", "s", "rev"):
            raise ValueError(
                f"{name} {value!r}: unit {match[2]!r} is not s or rev; give {WINDOW_FORMS}"
            )
        amount, unit = float(match[1]), match[2] or "points"
    if not (math.isfinite(amount) and amount > 0):
        raise ValueError(f"{name} {value!r} must be > 0")
    if unit == "points" and not amount.is_integer():
        raise ValueError(f"{name} {value!r}: points are whole; give {WINDOW_FORMS}")
    return amount, unit


def reference_rpm(data: str | Path, name: str = "window") -> float:
    """The shaft speed, rpm, a window in revolutions is sized at: the median of the `rpm`
    condition of dataset file `data` (its samples with rpm > 0). Median: one window length
    serves every sample (a model's input has one length), and the median is the typical speed
    of a randomized range or the speed of a file at one speed, whatever its extremes. Raises
    ValueError naming the file if it has no rpm."""
    conditions = _read_metadata(data).conditions
    rpm = conditions["rpm"][0] if "rpm" in conditions else np.array([])
    rpm = rpm[np.isfinite(rpm) & (rpm > 0)]
    if rpm.size == 0:
        raise ValueError(
            f"{data}: {name} in shaft revolutions needs the condition 'rpm' (> 0), which the "
            "file lacks; give it in points or seconds (e.g. 4096, 0.34s)"
        )
    return float(np.median(rpm))


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of `train`, stored in the checkpoint (``training``) as given.

    The defaults are the sim-to-real recipe that measures best (docs/diagnosis.md): a ResNet
    on the order spectrum of 10-revolution windows, 8 epochs, constant lr 1e-3, patience 5.

    model: a name of METHODS; input: a representation name (neural models; the baselines
    read ``raw`` windows; None: the model's DEFAULT_INPUTS entry, filled in); channels: channel
    names (None: all of the file's); fs: the model's sampling rate, Hz, the file's signals
    resampled to it (None: the training file's rate); window, hop: an int or a string of
    digits, points at the model's rate; "0.34s", seconds; "10rev", shaft revolutions at the
    median rpm of the training file (`reference_rpm`); resolved to points once, against the
    training file (`resolve_windows`: round(seconds x fs), round(revolutions x 60 / rpm x fs));
    hop None: the window; epochs: at most this many passes;
    batch_size: windows per step (per process under torchrun); lr: Adam's learning rate;
    lr_schedule: "constant" (Adam at lr throughout) or "cosine" (lr annealed to 0 over the
    `epochs`, step by step: Loshchilov & Hutter 2017, SGDR without restarts); patience: epochs
    without a lower validation loss before stopping; split: "random" or
    "by-condition", holding out whole bands of `split_condition` (`split_bins` equal-width
    bands; 0: one group per distinct value) for validation; val_fraction: the share held
    out; seed: the split, the initial weights, the shuffling and the augmentation noise;
    device: "cpu" or "cuda"; workers: DataLoader worker processes (0: load in the training
    process); augment_snr: [low, high] dB, or None: every training window (raw input) gets
    white Gaussian noise at an SNR drawn uniformly from that range, anew every epoch
    (`with_noise`); the validation windows are left as they are; band: [low, high] Hz, or
    None: the band-pass before the Hilbert envelope of the envelope and order inputs (around
    the structural resonances the impacts excite; None: the whole band); max_order,
    order_bins: the order input's highest order and number of bins (None: the
    representation's defaults, `diagnosis.representations.OrderSpectrum`; a bearing whose
    fault orders or their harmonics lie above order 10 needs a higher max_order)."""

    model: str = "resnet1d"
    input: str | None = None
    channels: list[str] | None = None
    fs: float | None = None
    window: int | str = "10rev"
    hop: int | str | None = None
    epochs: int = 8
    batch_size: int = 64
    lr: float = 1e-3
    lr_schedule: str = "constant"
    patience: int = 5
    split: str = "random"
    split_condition: str = "rpm"
    split_bins: int = 5
    val_fraction: float = 0.2
    seed: int = 0
    device: str = "cpu"
    workers: int = 0
    augment_snr: list[float] | None = None
    band: list[float] | None = None
    max_order: float | None = None
    order_bins: int | None = None

    def __post_init__(self):
        if self.input is None and self.model in DEFAULT_INPUTS:
            object.__setattr__(self, "input", DEFAULT_INPUTS[self.model])
        for name in ("window", "hop"):
            spec = getattr(self, name)
            if spec is None and name == "hop":
                continue
            amount, unit = window_spec(spec, name)
            # "4096" from the command line is 4096
            object.__setattr__(self, name, int(amount) if unit == "points" else spec.strip())
        if isinstance(self.window, int) and self.window < MIN_WINDOW:
            raise ValueError(f"window must be >= {MIN_WINDOW} points, got {self.window}")
        choices = {
            "model": METHODS,
            "input": tuple(REPRESENTATIONS),
            "split": SPLIT_METHODS,
            "device": DEVICES,
            "lr_schedule": LR_SCHEDULES,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name} {getattr(self, name)!r} is not one of {', '.join(allowed)}"
                )
        if self.model in BASELINES and self.input != "raw":
            raise ValueError(
                f"input {self.input!r}: the baselines {', '.join(BASELINES)} compute their own "
                "features from raw windows; --input applies to the neural models "
                f"{', '.join(MODELS)}"
            )
        minimum = {"epochs": 1, "batch_size": 2, "patience": 1, "split_bins": 0, "workers": 0}
        for name, least in minimum.items():
            if getattr(self, name) < least:
                raise ValueError(f"{name} must be >= {least}, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.fs is not None and not self.fs > 0:
            raise ValueError(f"fs must be > 0 Hz, got {self.fs}")
        if self.band is not None and (self.input not in ENVELOPE_INPUTS or self.model in BASELINES):
            raise ValueError(
                f"band applies to the neural models' inputs {', '.join(ENVELOPE_INPUTS)}, not to "
                f"model {self.model!r} with input {self.input!r}"
            )
        order_options = [
            name for name in ("max_order", "order_bins") if getattr(self, name) is not None
        ]
        if order_options and (self.input != "order" or self.model in BASELINES):
            raise ValueError(
                f"{', '.join(order_options)}: options of the neural models' input 'order', not "
                f"of model {self.model!r} with input {self.input!r}"
            )
        make_representation(self.representation)  # a bad band or order axis fails here
        if self.augment_snr is not None:
            if len(self.augment_snr) != 2 or not self.augment_snr[0] <= self.augment_snr[1]:
                raise ValueError(
                    f"augment_snr must be [low, high] dB with low <= high, got {self.augment_snr}"
                )
            if self.input != "raw" or self.model in BASELINES:
                raise ValueError(
                    "augment_snr: noise augmentation applies to the neural models' raw input, "
                    f"not to model {self.model!r} with input {self.input!r}"
                )

    @property
    def representation(self) -> dict:
        """The input representation's config (`diagnosis.representations`)."""
        config = {"name": self.input}
        if self.band is not None:
            config["band"] = list(self.band)
        if self.max_order is not None:
            config["max_order"] = self.max_order
        if self.order_bins is not None:
            config["n_bins"] = self.order_bins
        return config

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class World:
    """This process's place among the torchrun processes (rank 0 of 1 without torchrun)."""

    rank: int = 0
    local_rank: int = 0
    size: int = 1

    @classmethod
    def from_env(cls) -> World:
        """From torchrun's environment variables RANK, LOCAL_RANK and WORLD_SIZE."""
        env = os.environ
        return cls(
            int(env.get("RANK", 0)), int(env.get("LOCAL_RANK", 0)), int(env.get("WORLD_SIZE", 1))
        )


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


@contextmanager
def _process_group(world: World, device: torch.device) -> Iterator[None]:
    """Join torchrun's process group for the block (nothing to do in a world of one)."""
    if world.size == 1:
        yield
        return
    if device.type == "cuda":
        torch.cuda.set_device(device)
    dist.init_process_group("nccl" if device.type == "cuda" else "gloo", init_method="env://")
    try:
        yield
    finally:
        dist.destroy_process_group()


def _sum_over_world(values: torch.Tensor, world: World) -> torch.Tensor:
    if world.size > 1:
        dist.all_reduce(values, op=dist.ReduceOp.SUM)
    return values


def split_samples(data: Path, config: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """(training, validation) sample indices of `data` by `config`'s split settings."""
    if config.split == "random":
        return split(data, test_fraction=config.val_fraction, seed=config.seed)
    return split(
        data,
        method="by-condition",
        test_fraction=config.val_fraction,
        seed=config.seed,
        condition=config.split_condition,
        bins=config.split_bins or None,
    )


def resolve_windows(config: TrainConfig, data: str | Path) -> tuple[TrainConfig, dict]:
    """(`config` with its window and hop in points at the model's rate, the record of it) for
    training on dataset file `data`: seconds x fs, revolutions x 60 / `reference_rpm(data)` x
    fs, rounded; fs the model's rate (`config.fs`, else the file's). The record, JSON:
    ``window``, ``hop`` as given; ``window_points``, ``hop_points``; ``fs`` (Hz); ``rpm``
    (the reference speed, rpm; None when neither is in revolutions). Raises ValueError naming
    the file where revolutions meet a file without rpm, or a window below MIN_WINDOW points."""
    fs = config.fs or _read_metadata(data).fs
    specs = {"window": config.window, "hop": config.hop}
    units = {name: window_spec(spec, name) for name, spec in specs.items() if spec is not None}
    revolving = [name for name, (_, unit) in units.items() if unit == "rev"]
    rpm = reference_rpm(data, revolving[0]) if revolving else None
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
        **specs,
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


def window_dataset(data: Path, config: TrainConfig, samples=None) -> WindowDataset:
    """The windows of `samples` of `data` (default: all) as `config` sets them (channels,
    window, hop, rate, input); its window and hop in points (`resolve_windows`)."""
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
    )


def train(data: str | Path, out: str | Path, config: TrainConfig, log: Log = log_to_stderr):
    """Train `config.model` on dataset file `data` and write the run directory `out` (module
    docstring). Returns the metrics written to ``metrics.json`` (None in the processes other
    than rank 0). Raises ValueError for bad inputs (naming the file or field) before anything
    is written."""
    data, out = Path(data), Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} is a file, not a run directory")
    world = World.from_env()
    device = resolve_device(config.device, world.local_rank)
    baseline = config.model in BASELINES
    if baseline and world.size > 1:
        raise ValueError(f"the baseline {config.model!r} trains in one process, not under torchrun")
    train_samples, val_samples = split_samples(data, config)
    check_split_classes(data, train_samples, val_samples, log if world.rank == 0 else None)
    spec = config  # window and hop as given: the checkpoint's training record
    config, window_record = resolve_windows(spec, data)
    train_set = window_dataset(data, config, train_samples)
    val_set = window_dataset(data, config, val_samples)
    if baseline:
        for dataset in (train_set, val_set):
            check_baseline_input(dataset)
    meta = checkpoint_dict(
        model_name=config.model,
        model_config={} if baseline else network_config(config, train_set),
        label_names=train_set.label_names,
        input_config=train_set.input_config,
        training=spec.to_dict(),
        data=data_fingerprint(data),
    )
    if world.rank == 0:
        log(
            f"training {config.model} on {data}: {len(train_set)} windows of "
            f"{train_samples.size} samples, validation {len(val_set)} windows of "
            f"{val_samples.size} samples ({config.split} split), {window_text(window_record)}, "
            f"input {config.input} {list(train_set.item_shape)}, device {device}, "
            f"{world.size} process(es){'' if baseline else thread_text()}"
        )
    if baseline:
        model = make_baseline(config.model, config.seed)
        model.fit(window_features(train_set), train_set.labels)
        history, best_epoch = [], None
    else:
        with _process_group(world, device):
            model, history, best_epoch = fit_network(
                meta, train_set, val_set, config, world, device, log
            )
    if world.rank != 0:
        return None

    model_file = out / (SKLEARN_FILE if baseline else TORCH_FILE)
    trained = TrainedModel("sklearn" if baseline else "torch", model, meta, model_file)
    proba = predict_proba(trained, val_set, device=device)
    report = dataset_report(val_set, proba, train_set.label_names, DEFAULT_BANDS)
    metrics = {
        "model": config.model,
        "history": history,
        "best_epoch": best_epoch,
        "epochs_run": len(history),
        "world_size": world.size,
        "torch_threads": None if baseline else torch.get_num_threads(),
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
    if history:
        title = f"{config.model} on {data.name}"
        plot_training_curve(history, best_epoch, out / CURVE_FILE, title=title)
    save_checkpoint(out, meta, model)
    log(
        f"validation accuracy {report['accuracy']:.4f}, macro-F1 {report['macro_f1']:.4f}; "
        f"wrote {model_file}"
    )
    return metrics


def thread_text() -> str:
    """', N torch thread(s)': the trained weights depend on the count (diagnosis/threads.py)."""
    return f", {torch.get_num_threads()} torch thread(s)"


def check_split_classes(data: Path, train_samples, val_samples, log: Log | None) -> None:
    """Refuse a training split of fewer than two classes (ValueError naming the file and the
    classes present). A class without validation samples, or without training samples, is
    only a warning (to `log`, unless None): real data with one recording of a class, split by
    recording, cannot have both, and the model still learns what training holds; the warning
    says which classes the validation figures and early stopping leave out."""
    meta = _read_metadata(data)

    def classes(samples) -> list[str]:
        return [meta.label_names[label] for label in np.unique(meta.labels[samples])]

    trained, validated = classes(train_samples), classes(val_samples)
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


def network_config(config: TrainConfig, dataset: WindowDataset) -> dict:
    """The neural model's constructor arguments for `dataset`'s items, defaults filled in."""
    channels, length = dataset.item_shape
    model_config = {
        "in_channels": channels,
        "n_classes": len(dataset.label_names),
        "input_length": length,
    }
    try:
        return build_model(config.model, model_config).config
    except ValueError as error:
        raise ValueError(
            f"model {config.model!r} with input {config.input!r} (window {config.window} -> "
            f"{length} points): {error}"
        ) from None


def fit_network(
    meta, train_set, val_set, config, world, device, log, objective=None, initial_state=None
):
    """The training loop (module docstring): (model with the best weights, history, best
    epoch).

    objective: optional `nn.Module` called as ``objective(model, x, y, progress)`` -> (logits,
    loss) for each training batch in place of the cross-entropy of ``model(x)`` (progress: the
    share of the epochs done, in [0, 1)); its parameters are trained with the model's.
    initial_state: a state_dict to start from (default: fresh weights from config.seed)."""
    model = build_model(meta["model"]["name"], meta["model"]["config"], seed=config.seed)
    if initial_state is not None:
        model.load_state_dict(initial_state)
    model.to(device)
    wrapped = (
        DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
        if world.size > 1
        else model
    )
    sampler = DistributedSampler(
        train_set, num_replicas=world.size, rank=world.rank, shuffle=True, seed=config.seed
    )
    if len(sampler) < 2:
        raise ValueError(
            f"{len(train_set)} training window(s) for {world.size} process(es): batch "
            "normalisation needs at least 2 per process"
        )
    # drop the last short batch (it may hold a single window, which batch norm refuses); the
    # sampler reshuffles every epoch, so no window is left out for good
    loader = DataLoader(
        train_set,
        batch_size=config.batch_size,
        sampler=sampler,
        drop_last=len(sampler) > config.batch_size,
        num_workers=config.workers,
        persistent_workers=config.workers > 0,
    )
    val_share = Subset(val_set, range(world.rank, len(val_set), world.size))
    val_loader = DataLoader(val_share, batch_size=config.batch_size, num_workers=config.workers)
    parameters = list(model.parameters())
    if objective is not None:
        parameters += list(objective.to(device).parameters())
    optimizer = torch.optim.Adam(parameters, lr=config.lr)
    schedule = (
        torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.epochs * len(loader))
        if config.lr_schedule == "cosine"
        else None
    )
    noise = torch.Generator(device=device).manual_seed(config.seed + world.rank)
    history, best_loss, best_epoch, best_state = [], float("inf"), 0, None
    for epoch in range(1, config.epochs + 1):
        started = time.perf_counter()
        sampler.set_epoch(epoch)
        wrapped.train()
        sums = torch.zeros(3, dtype=torch.float64, device=device)  # loss x n, correct, n
        for step, (x, y) in enumerate(loader):
            x, y = x.to(device), y.to(device)
            if config.augment_snr is not None:
                x = with_noise(x, config.augment_snr, noise)
            optimizer.zero_grad(set_to_none=True)
            if objective is None:
                logits = wrapped(x)
                loss = torch.nn.functional.cross_entropy(logits, y)
            else:
                progress = (epoch - 1 + step / len(loader)) / config.epochs
                logits, loss = objective(wrapped, x, y, progress)
            loss.backward()
            optimizer.step()
            if schedule is not None:
                schedule.step()
            sums += _batch_sums(logits.detach(), y, loss.detach() * len(y))
        train_loss, train_accuracy = _means(_sum_over_world(sums, world))
        _share_rank0_buffers(model, world)
        val_loss, val_accuracy = _means(
            _sum_over_world(_validation_sums(model, val_loader, device), world)
        )
        entry = {
            "epoch": epoch,
            "train_loss": train_loss,
            "train_accuracy": train_accuracy,
            "val_loss": val_loss,
            "val_accuracy": val_accuracy,
            "lr": optimizer.param_groups[0]["lr"],  # after the epoch's last step
            "seconds": round(time.perf_counter() - started, 3),
        }
        history.append(entry)
        improved = val_loss < best_loss
        if improved:
            best_loss, best_epoch = val_loss, epoch
            best_state = {key: value.detach().clone() for key, value in model.state_dict().items()}
        if world.rank == 0:
            log(
                f"epoch {epoch}/{config.epochs}: train loss {train_loss:.4f} acc "
                f"{train_accuracy:.3f}, val loss {val_loss:.4f} acc {val_accuracy:.3f}"
                f"{' (best)' if improved else ''}, {entry['seconds']:.1f} s"
            )
        if epoch - best_epoch >= config.patience:
            if world.rank == 0:
                log(f"early stop: no lower validation loss for {config.patience} epochs")
            break
    if best_state is None:
        raise ValueError(
            f"the validation loss was NaN in every epoch: lower the lr ({config.lr:g})"
        )
    model.load_state_dict(best_state)
    if world.rank == 0:
        log(f"best epoch {best_epoch}: val loss {best_loss:.4f}")
    return model.cpu().eval(), history, best_epoch


def with_noise(x: torch.Tensor, snr_range, generator: torch.Generator) -> torch.Tensor:
    """Raw windows x [N, C, L], z-scored (unit power per channel), plus white Gaussian noise
    at an SNR drawn uniformly from snr_range = (low, high) dB per window, z-scored again."""
    low, high = snr_range
    draw = torch.rand(x.shape[0], 1, 1, generator=generator, device=x.device, dtype=x.dtype)
    scale = 10 ** (-(low + (high - low) * draw) / 20)
    noisy = x + scale * torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
    centred = noisy - noisy.mean(dim=-1, keepdim=True)
    return centred / centred.std(dim=-1, correction=0, keepdim=True)


def _batch_sums(logits: torch.Tensor, y: torch.Tensor, loss_sum: torch.Tensor) -> torch.Tensor:
    """(loss x n, correct, n) of one batch, float64 [3] on the batch's device."""
    correct = (logits.argmax(1) == y).sum()
    count = torch.tensor(len(y), device=y.device)
    return torch.stack([loss_sum.double(), correct.double(), count.double()])


def _means(sums: torch.Tensor) -> tuple[float, float]:
    """(mean loss, accuracy) from the sums (loss x n, correct, n)."""
    loss, correct, count = sums.tolist()
    return loss / count, correct / count


def _share_rank0_buffers(model: torch.nn.Module, world: World) -> None:
    """Give every process rank 0's batch-norm statistics, the ones rank 0 saves (each process
    updated its own with its last batch)."""
    if world.size > 1:
        for buffer in model.buffers():
            dist.broadcast(buffer, src=0)


@torch.no_grad()
def _validation_sums(model, loader, device) -> torch.Tensor:
    """(loss x n, correct, n) of `model` in eval mode over `loader`."""
    model.eval()
    sums = torch.zeros(3, dtype=torch.float64, device=device)
    for x, y in loader:
        x, y = x.to(device), y.to(device)
        logits = model(x)
        sums += _batch_sums(
            logits, y, torch.nn.functional.cross_entropy(logits, y, reduction="sum")
        )
    return sums


def plot_training_curve(history: list[dict], best_epoch: int, path: Path, title: str = "") -> None:
    """Loss and accuracy per epoch (training and validation), the best epoch marked, as a
    PNG written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    epochs = [entry["epoch"] for entry in history]
    fig, (loss_ax, accuracy_ax) = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in (
        (loss_ax, "loss", "cross-entropy"),
        (accuracy_ax, "accuracy", "accuracy"),
    ):
        for side, style in (("train", "-"), ("val", "--")):
            ax.plot(
                epochs, [entry[f"{side}_{key}"] for entry in history], style, marker="o", label=side
            )
        ax.axvline(best_epoch, color="grey", linestyle=":", label=f"best epoch {best_epoch}")
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(label)
        ax.legend()
    accuracy_ax.set_ylim(0, 1.02)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_output(path) as temporary:
        fig.savefig(temporary, format="png", dpi=100)
    plt.close(fig)
