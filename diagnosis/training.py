"""Training a classifier on a dataset file: hyper-parameters, windows, split, run directory.

`train(data, out, config)` splits the file's samples into training and validation
(`diagnosis.data.split`, seeded), then fits the model (`diagnosis.estimators`):

- a neural model (`diagnosis.models`): Adam on the cross-entropy, one pass over the shuffled
  training windows per epoch, the validation loss and accuracy after each epoch; training
  stops when the validation loss has not improved for `patience` epochs and the weights of
  the best epoch are kept (`diagnosis.fitting`);
- a baseline (`diagnosis.baselines`, "rf" / "svm"): one fit on the features of the training
  windows (`diagnosis.baselines.window_features`).

It writes into the run directory `out`, each file atomically and only once training is done:
the model (``model.pt`` or ``model.skops``, `diagnosis.checkpoint`), ``metrics.json`` (the
history per epoch, the windows in points (`resolve_windows`), the split and the report of the
best model on the validation windows, `diagnosis.evaluation.classification_report`) and, for
neural models, ``training_curve.png``.

Distributed data parallel (`diagnosis.distributed`): started by ``torchrun``, every process
trains a copy of the neural model on its shard of the windows and takes the same
early-stopping decision; only rank 0 logs and writes. Without torchrun the same code runs as
a world of one.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import asdict, dataclass, replace
from numbers import Integral
from pathlib import Path

import numpy as np
import torch

from .baselines import BASELINES
from .checkpoint import checkpoint_dict, data_fingerprint, save_checkpoint
from .data import SPLIT_METHODS, WindowDataset, read_metadata, split
from .distributed import World, process_group
from .estimators import Classifier, classifier_class
from .evaluation import DEFAULT_BANDS, dataset_report, write_json
from .fitting import Log
from .models import MODELS
from .plots import plot_training_curve
from .representations import REPRESENTATIONS, make_representation

ENVELOPE_INPUTS = ("envelope", "order")
ORDER_INPUTS = ("order", "ses")
"""The inputs on an order axis (`max_order`, `order_bins`)."""
"""The inputs that band-pass before their Hilbert envelope (`TrainConfig.band`)."""
NEURAL_INPUT_OPTIONS = ("augment_snr", "band", "max_order", "order_bins", "input_options")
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
    conditions = read_metadata(data).conditions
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
    """The hyper-parameters of `train` (and of `diagnosis.transfer`'s source training),
    stored in the checkpoint (``training``) as given; checked when made.

    The defaults are the sim-to-real recipe that measures best (docs/diagnosis.md): a ResNet
    on the order spectrum of 10-revolution windows, 8 epochs, constant lr 1e-3, patience 5.

    Parameters
    ----------
    model : str
        A name of `METHODS`: the neural models ``resnet1d``, ``wdcnn``; the baselines ``rf``,
        ``svm`` (which read raw windows).
    input : str or None
        A representation name (``raw``, ``fft``, ``envelope``, ``order``; neural models);
        None: the model's `DEFAULT_INPUTS` entry, filled in.
    channels : list of str or None
        Channel names (None: all of the file's).
    fs : float or None
        The model's sampling rate, Hz, every file's signals resampled to it (None: the
        training file's rate).
    window, hop : int or str
        An int or a string of digits: points at the model's rate; ``"0.34s"``: seconds;
        ``"10rev"``: shaft revolutions at the median rpm of the training file
        (`reference_rpm`). Resolved to points once, against the training file
        (`resolve_windows`: round(seconds x fs), round(revolutions x 60 / rpm x fs)); hop
        None: the window.
    epochs : int
        At most this many passes over the training windows.
    batch_size : int
        Windows per step (per process under torchrun).
    lr : float
        Adam's learning rate.
    lr_schedule : str
        ``"constant"`` (lr throughout) or ``"cosine"`` (lr annealed to 0 over the `epochs`,
        step by step).
    patience : int
        Epochs without a lower validation loss before stopping.
    split : str
        ``"random"`` (by sample) or ``"by-condition"``: whole bands of `split_condition` held
        out for validation.
    split_condition : str
        The condition of the by-condition split (``rpm``, ``load_n``, ``recording``, ...).
    split_bins : int
        Its equal-width bands (0: one group per distinct value).
    val_fraction : float
        The share of samples held out for validation.
    seed : int
        Seeds the split, the initial weights, the shuffling and the augmentation noise.
    device : str
        ``"cpu"`` or ``"cuda"``.
    workers : int
        DataLoader worker processes (0: load in the training process).
    augment_snr : list of float or None
        [low, high], dB: every training window (raw input) gets white Gaussian noise at an
        SNR drawn uniformly from that range, anew every epoch (`with_noise`); the validation
        windows are left as they are. None: no augmentation.
    band : list of float or None
        [low, high], Hz: the band-pass before the Hilbert envelope of the envelope and order
        inputs (around the structural resonances the impacts excite); None: the whole band.
    max_order, order_bins : float, int or None
        The order input's highest order (multiples of the shaft speed) and number of bins
        (None: the representation's defaults, order 10 in 201 bins,
        `diagnosis.representations.OrderSpectrum`; a bearing whose fault orders or their
        harmonics lie above order 10 needs a higher max_order).
    input_options : dict or None
        Further parameters of the input representation (`diagnosis.representations`), e.g.
        ``{"whiten": False}`` for ``ses``; checked by the representation.

    Raises
    ------
    ValueError
        Naming the field: an unknown name, a value out of range, an option the model or input
        does not take.

    References
    ----------
    .. [1] I. Loshchilov, F. Hutter, "SGDR: Stochastic Gradient Descent with Warm Restarts",
       ICLR 2017: the cosine schedule (without restarts).
    .. [2] The models and their papers: `diagnosis.models` (WDCNN: Zhang et al., Sensors 17
       (2017) 425; the ResNet: He et al., CVPR 2016, in 1-D as Wang et al., IJCNN 2017).
    """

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
    input_options: dict | None = None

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
        if order_options and (self.input not in ORDER_INPUTS or self.model in BASELINES):
            raise ValueError(
                f"{', '.join(order_options)}: options of the neural models' inputs "
                f"{', '.join(ORDER_INPUTS)}, not "
                f"of model {self.model!r} with input {self.input!r}"
            )
        if self.input_options is not None:
            if self.model in BASELINES:
                raise ValueError(
                    f"input_options apply to the neural models' inputs, not to model {self.model!r}"
                )
            named = {"band", "max_order", "n_bins"} & set(self.input_options)
            if named:
                raise ValueError(
                    f"input_options {sorted(named)}: set them with band, max_order, order_bins"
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
        return {**config, **(self.input_options or {})}

    def to_dict(self) -> dict:
        return asdict(self)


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
    fs = config.fs or read_metadata(data).fs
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


def training_meta(
    classifier: type[Classifier], config: TrainConfig, spec: TrainConfig, train_set, data: Path
) -> dict:
    """The checkpoint dict (no weights) of a `classifier` trained on `train_set` of file
    `data` with `config` (windows resolved to points); `spec` is the config as given (window
    and hop in the user's units), the run's training record."""
    return checkpoint_dict(
        model_name=config.model,
        model_config=classifier.model_config(config, train_set),
        label_names=train_set.label_names,
        input_config=train_set.input_config,
        training=spec.to_dict(),
        data=data_fingerprint(data),
    )


def train(data: str | Path, out: str | Path, config: TrainConfig, log: Log = log_to_stderr):
    """Train `config.model` on dataset file `data` and write the run directory `out` (module
    docstring).

    Parameters
    ----------
    data
        The training file: its samples are split into training and validation.
    out
        The run directory (it may exist; the files train writes there are replaced).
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
        raise ValueError(f"the baseline {config.model!r} trains in one process, not under torchrun")
    train_samples, val_samples = split_samples(data, config)
    check_split_classes(data, train_samples, val_samples, log if world.rank == 0 else None)
    spec = config  # window and hop as given: the checkpoint's training record
    config, window_record = resolve_windows(spec, data)
    train_set = window_dataset(data, config, train_samples)
    val_set = window_dataset(data, config, val_samples)
    for dataset in (train_set, val_set):
        classifier.check_input(dataset)
    trained = classifier(training_meta(classifier, config, spec, train_set, data))
    if world.rank == 0:
        log(
            f"training {config.model} on {data}: {len(train_set)} windows of "
            f"{train_samples.size} samples, validation {len(val_set)} windows of "
            f"{val_samples.size} samples ({config.split} split), {window_text(window_record)}, "
            f"input {config.input} {list(train_set.item_shape)}, device {device}, "
            f"{world.size} process(es){'' if trained.torch_threads is None else thread_text()}"
        )
    with process_group(world, device):
        trained.fit(train_set, val_set, config, world, device, log)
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
    model_file = save_checkpoint(out, trained)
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
    meta = read_metadata(data)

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
