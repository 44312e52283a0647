"""Sim-to-real transfer: train on a labelled source file (simulated), evaluate on a target
file (real), with or without domain adaptation.

`transfer(source, target, out, config)` trains `config.training.model` on the source as
`diagnosis train` does (split, Adam, early stopping on the source validation loss) and scores
it on the target with classes matched by name (`diagnosis.evaluation.classification_report`:
the model keeps every source class, and predicting one the target lacks is an error).
Methods (`TRANSFER_METHODS`):

- ``none``: the source-only model, the plain sim-to-real number;
- ``adabn``: the source-only model with every batch-norm layer's statistics recomputed on the
  target windows, no gradient step (AdaBN: Li, Wang, Shi, Liu & Hou, "Revisiting Batch
  Normalization For Practical Domain Adaptation", arXiv:1603.04779, 2016);
- ``coral``: cross-entropy on source batches + weight x the Deep CORAL loss between the
  `features()` of a source and a target batch (Sun & Saenko, "Deep CORAL: Correlation
  Alignment for Deep Domain Adaptation", ECCV 2016 workshops);
- ``mmd``: the same with a multi-kernel Gaussian MMD (Long, Cao, Wang & Jordan, "Learning
  Transferable Features with Deep Adaptation Networks", ICML 2015);
- ``dann``: a domain classifier on `features()` behind a gradient reversal layer, its
  coefficient ramped 2 / (1 + exp(-10 p)) - 1 over the share p of training done (Ganin et
  al., "Domain-Adversarial Training of Neural Networks", JMLR 17(59), 2016);
- ``finetune``: the source-only model fine-tuned on `target_labels` labelled target windows
  per class, drawn from whole recordings held out of the test set (`finetune_split`), by
  `finetune_network`: the whole network, a fixed number of Adam steps, each on a class-balanced
  batch of the labelled windows (at random offsets within their samples) plus a weighted
  source batch, batch-norm statistics kept at the source's.

The unsupervised methods are transductive (the standard protocol): the unlabelled windows they
adapt to are the target windows they are scored on; their labels are never read. The run
directory gets ``model.pt`` (a `diagnosis train` checkpoint plus a ``transfer`` record),
``metrics.json``, ``confusion.png`` and ``embedding.png``, each written atomically once the
run succeeded, the model last.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import ConcatDataset, DataLoader, RandomSampler, Subset, WeightedRandomSampler

from datagen.baseline import baseline_samples
from datagen.io import atomic_output, read_dataset
from datagen.match import file_sha256

from .checkpoint import TORCH_FILE, TrainedModel, checkpoint_dict, data_fingerprint, save_checkpoint
from .data import WindowDataset
from .evaluation import DEFAULT_BANDS, dataset_report, plot_confusion, predict_proba, write_json
from .groups import GroupTable, recording_groups, recording_ids
from .models import MODELS
from .training import (
    METRICS_FILE,
    Log,
    TrainConfig,
    World,
    fit_network,
    log_to_stderr,
    network_config,
    resolve_device,
    resolve_windows,
    split_samples,
    thread_text,
    window_dataset,
    window_text,
)

FEATURE_ALIGNMENT_METHODS = ("coral", "mmd", "dann")
"""The methods that train with a loss on source and target features."""
UNSUPERVISED_METHODS = ("adabn", *FEATURE_ALIGNMENT_METHODS)
TRANSFER_METHODS = ("none", *UNSUPERVISED_METHODS, "finetune")
CONFUSION_FILE = "confusion.png"
EMBEDDING_FILE = "embedding.png"
EMBEDDING_WINDOWS = 500
"""Windows per domain drawn (seeded) for the embedding plot."""
MMD_BANDWIDTHS = (0.25, 0.5, 1.0, 2.0, 4.0)
"""Gaussian kernel bandwidths of `multi_kernel_mmd`, in units of the batch's mean squared
pairwise feature distance."""
DOMAIN_HIDDEN = 100
"""Hidden units of DANN's domain classifier."""
FINETUNE_LR_FACTOR = 1.0
"""Default fine-tuning learning rate, as a share of the source training's."""
FINETUNE_STEPS = 200
"""Default number of fine-tuning steps (batches)."""
FINETUNE_SOURCE_WEIGHT = 1.0
"""Default weight of the source batches' cross-entropy next to the labelled target windows'
during fine-tuning. Lower weights let the real labels overrule the simulated classes where
the two disagree, and overfit the labelled recordings sooner; on CWRU no weight in 0-1 was
better at every K and label protocol (docs/diagnosis.md)."""
LABEL_RECORDINGS = ("fewest", "spread")
"""How `finetune_split` picks the recordings that give a class's labelled windows."""
FINETUNE_OFFSETS = 16
"""Fine-tuning augmentation: the labelled windows' samples are cut into windows every
window // FINETUNE_OFFSETS points, each a labelled window of its sample's class."""
TRANSDUCTIVE = (
    "transductive: the unlabelled target windows used for adaptation are the target windows "
    "evaluated (their labels are not read)"
)


@dataclass(frozen=True)
class TransferConfig:
    """The settings of `transfer`: method (`TRANSFER_METHODS`); training: the source training
    (`TrainConfig`, a neural model; `channels` None: the channels both files have, in the
    source's order); target_labels: labelled target windows per class, finetune only;
    adapt_weight: weight of the coral / mmd / dann loss next to the cross-entropy;
    finetune_lr: Adam learning rate of the fine-tuning (default: FINETUNE_LR_FACTOR x
    training.lr); finetune_steps: its number of steps; finetune_source_weight: the weight of
    the source batches' cross-entropy (`finetune_network`; 0: the labelled target windows
    only); label_recordings: where a class's labelled windows come from (`finetune_split`):
    "fewest" recordings that hold them, or "spread" over as many recordings as there are
    labels; label_seed: the seed of that draw (default: training.seed), so that runs at
    several training seeds can share their labelled windows and test windows (and be averaged
    with `diagnosis ensemble`)."""

    method: str
    training: TrainConfig = field(default_factory=TrainConfig)
    target_labels: int | None = None
    adapt_weight: float = 1.0
    finetune_lr: float | None = None
    finetune_steps: int = FINETUNE_STEPS
    finetune_source_weight: float = FINETUNE_SOURCE_WEIGHT
    label_recordings: str = "fewest"
    label_seed: int | None = None

    def __post_init__(self):
        if self.method not in TRANSFER_METHODS:
            raise ValueError(
                f"unknown transfer method {self.method!r}; allowed: {', '.join(TRANSFER_METHODS)}"
            )
        if self.training.model not in MODELS:
            raise ValueError(
                f"model {self.training.model!r}: transfer trains the neural models "
                f"{', '.join(MODELS)}"
            )
        if self.method == "finetune":
            if self.target_labels is None or self.target_labels < 1:
                raise ValueError(
                    "method 'finetune' needs --target-labels K >= 1 (labelled target windows "
                    f"per class), got {self.target_labels}"
                )
        elif self.target_labels is not None:
            raise ValueError(f"--target-labels applies to method 'finetune', not {self.method!r}")
        elif self.label_seed is not None:
            raise ValueError(f"--label-seed applies to method 'finetune', not {self.method!r}")
        if not self.adapt_weight > 0:
            raise ValueError(f"adapt_weight must be > 0, got {self.adapt_weight}")
        if self.finetune_lr is not None and not self.finetune_lr > 0:
            raise ValueError(f"finetune_lr must be > 0, got {self.finetune_lr}")
        if self.finetune_steps < 1:
            raise ValueError(f"finetune_steps must be >= 1, got {self.finetune_steps}")
        if not self.finetune_source_weight >= 0:
            raise ValueError(
                f"finetune_source_weight must be >= 0, got {self.finetune_source_weight}"
            )
        if self.label_recordings not in LABEL_RECORDINGS:
            raise ValueError(
                f"label_recordings {self.label_recordings!r} is not one of "
                f"{', '.join(LABEL_RECORDINGS)}"
            )

    @property
    def label_draw_seed(self) -> int:
        """The seed of finetune's draw of labelled windows: label_seed, else training.seed."""
        return self.training.seed if self.label_seed is None else self.label_seed

    def parameters(self) -> dict:
        """The method's own parameters (JSON), as recorded in the checkpoint and metrics."""
        if self.method in FEATURE_ALIGNMENT_METHODS:
            parameters = {"adapt_weight": self.adapt_weight}
            if self.method == "mmd":
                parameters["bandwidths"] = list(MMD_BANDWIDTHS)
            if self.method == "dann":
                parameters.update(domain_hidden=DOMAIN_HIDDEN, ramp="2/(1+exp(-10p))-1")
            return parameters
        if self.method == "finetune":
            lr = self.finetune_lr or FINETUNE_LR_FACTOR * self.training.lr
            return {
                "target_labels": self.target_labels,
                "lr": lr,
                "steps": self.finetune_steps,
                "batch": "class-balanced labelled target windows + source windows, "
                f"{self.training.batch_size} each",
                "source_weight": self.finetune_source_weight,
                "offsets": f"window // {FINETUNE_OFFSETS}",
                "batch_norm": "source statistics (eval mode)",
                "label_recordings": self.label_recordings,
                "label_seed": self.label_draw_seed,
            }
        return {}


# ---- discrepancies between source and target features ---------------------------------------


def coral_loss(source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Deep CORAL loss (Sun & Saenko 2016, eq. 1) of features [Ns, d] and [Nt, d]:
    ||C_s - C_t||_F^2 / (4 d^2), C the unbiased feature covariances (N >= 2 each)."""
    d = source.shape[1]
    return (torch.cov(source.T) - torch.cov(target.T)).pow(2).sum() / (4 * d * d)


def multi_kernel_mmd(
    source: torch.Tensor, target: torch.Tensor, bandwidths=MMD_BANDWIDTHS
) -> torch.Tensor:
    """Squared MMD (biased estimate) of features [Ns, d] and [Nt, d] under the equally
    weighted sum of Gaussian kernels exp(-||a - b||^2 / (m s)), m in `bandwidths` and s the mean
    squared distance between distinct points of both batches (not back-propagated). Long et al.
    2015 use such a family of 2^k-spaced bandwidths (their kernel weights are learnt; here
    fixed and equal)."""
    joint = torch.cat([source, target])
    squared = joint.pow(2).sum(1)
    distances = (squared[:, None] + squared[None, :] - 2 * joint @ joint.T).clamp_min(0)
    n = len(joint)
    scale = (distances.detach().sum() / (n * n - n)).clamp_min(1e-12)
    kernel = sum(torch.exp(-distances / (m * scale)) for m in bandwidths)
    ns = len(source)
    return kernel[:ns, :ns].mean() + kernel[ns:, ns:].mean() - 2 * kernel[:ns, ns:].mean()


class _ReverseGradient(torch.autograd.Function):
    """Identity forward, gradient times -coefficient backward (Ganin et al. 2016)."""

    @staticmethod
    def forward(ctx, x, coefficient):
        ctx.coefficient = coefficient
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad):
        return -ctx.coefficient * grad, None


def dann_coefficient(progress: float) -> float:
    """Gradient reversal coefficient 2 / (1 + exp(-10 p)) - 1 at training progress p in [0, 1]
    (Ganin et al. 2016, section 5.2.2): 0 at the start, towards 1 at the end."""
    return 2 / (1 + math.exp(-10 * progress)) - 1


class _Coral(nn.Module):
    def forward(self, source, target, progress):
        return coral_loss(source, target)


class _MMD(nn.Module):
    def forward(self, source, target, progress):
        return multi_kernel_mmd(source, target)


class _DomainAdversary(nn.Module):
    """DANN's domain classifier (feature_dim -> DOMAIN_HIDDEN -> ReLU -> 1 logit) behind a
    gradient reversal layer: its binary cross-entropy (source 0, target 1) trains it to tell
    the domains apart and, reversed, the features to confuse it."""

    def __init__(self, feature_dim: int):
        super().__init__()
        self.classifier = nn.Sequential(
            nn.Linear(feature_dim, DOMAIN_HIDDEN), nn.ReLU(), nn.Linear(DOMAIN_HIDDEN, 1)
        )

    def forward(self, source, target, progress):
        features = _ReverseGradient.apply(torch.cat([source, target]), dann_coefficient(progress))
        domain = torch.cat([torch.zeros(len(source)), torch.ones(len(target))]).to(source.device)
        logits = self.classifier(features).squeeze(1)
        return nn.functional.binary_cross_entropy_with_logits(logits, domain)


class _AdaptationObjective(nn.Module):
    """The `fit_network` objective of coral, mmd and dann: cross-entropy of the source batch +
    weight x discrepancy(source features, target features, progress), the features of both
    batches computed in one forward pass (so batch norm sees both domains, in training as in
    its running statistics). Target batches are drawn from a seeded, endlessly reshuffled
    loader of the target windows."""

    def __init__(self, discrepancy: nn.Module, target: WindowDataset, weight: float, config):
        super().__init__()
        self.discrepancy, self.weight = discrepancy, weight
        generator = torch.Generator().manual_seed(config.seed)
        loader = DataLoader(
            target,
            batch_size=config.batch_size,
            shuffle=True,
            generator=generator,
            drop_last=len(target) > config.batch_size,  # each batch >= 2 for the covariance
        )
        self._batches = _endless(loader)

    def forward(self, model, x, y, progress):
        target_x = next(self._batches)[0].to(x.device)
        features = model.features(torch.cat([x, target_x]))
        source, target = features[: len(x)], features[len(x) :]
        logits = model.head(source)
        loss = nn.functional.cross_entropy(logits, y)
        return logits, loss + self.weight * self.discrepancy(source, target, progress)


def _endless(loader):
    while True:
        yield from loader


@torch.no_grad()
def adapt_batch_norm(model: nn.Module, dataset, batch_size: int, device) -> nn.Module:
    """AdaBN (Li et al. 2016): `model` with every batch-norm layer's running mean and variance
    replaced by their averages over the batches of `dataset` (forward passes in training mode,
    cumulative average, no gradient; a last batch of one window is dropped). Modifies and
    returns `model`, in eval mode."""
    norms = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    momenta = [m.momentum for m in norms]
    for norm in norms:
        norm.reset_running_stats()
        norm.momentum = None  # cumulative moving average
    model.to(device).train()
    for x, _ in DataLoader(dataset, batch_size=batch_size, drop_last=len(dataset) > batch_size):
        model(x.to(device))
    for norm, momentum in zip(norms, momenta, strict=True):
        norm.momentum = momentum
    return model.cpu().eval()


# ---- target windows and labels ---------------------------------------------------------------


class _Relabelled(torch.utils.data.Dataset):
    """Windows `positions` of `dataset` with labels mapped to the model's class indices."""

    def __init__(self, dataset: WindowDataset, positions: np.ndarray, to_model: np.ndarray):
        self.dataset, self.positions, self.to_model = dataset, positions, to_model

    def __len__(self) -> int:
        return self.positions.size

    @property
    def labels(self) -> np.ndarray:
        """The model's class index of each window (no signal read)."""
        return self.to_model[self.dataset.labels[self.positions]]

    def __getitem__(self, index):
        x, label = self.dataset[int(self.positions[index])]
        return x, torch.tensor(self.to_model[int(label)])


def label_mapping(source_labels, target_labels, target: Path) -> np.ndarray:
    """int64 [len(target_labels)]: each target class's index among the source classes (-1 when
    the source lacks it). Raises ValueError, naming the files' classes, when none is shared."""
    mapping = np.array(
        [source_labels.index(name) if name in source_labels else -1 for name in target_labels],
        dtype=np.int64,
    )
    if not (mapping >= 0).any():
        raise ValueError(
            f"{target}: no class in common with the source (source: {', '.join(source_labels)}; "
            f"target: {', '.join(target_labels)})"
        )
    return mapping


def target_recordings(target: Path) -> np.ndarray:
    """The recording id of each sample of `target` (condition RECORDING_CONDITION, which
    keeps finetune's labelled recordings out of the test set); raises ValueError, naming the
    file, when it has none."""
    return recording_ids(target, "method 'finetune' needs")[1]


def finetune_split(
    target_set: WindowDataset,
    recordings: np.ndarray,
    to_model: np.ndarray,
    per_class: int,
    seed: int,
    spread: bool = False,
) -> tuple[np.ndarray, np.ndarray, dict[str, list[int]]]:
    """(labelled window positions into `target_set`, held-out sample indices, class -> held
    recording ids): for each target class the model knows (`to_model` >= 0), its recordings
    (`recordings`: id per sample of the file) in a seeded random order until they hold
    `per_class` windows, or with `spread` the first min(per_class, number of recordings) of
    them (one labelled window from each in turn, so the labels span as many recordings, i.e.
    fault sizes and loads, as they can); `per_class` of their windows, drawn at random, are
    labelled, and every sample of those recordings leaves the test set. Raises ValueError when
    a class has fewer than `per_class` windows."""
    rng = np.random.default_rng(seed)
    window_recordings = recordings[target_set.samples]
    labelled, held_recordings = [], {}
    for label, name in enumerate(target_set.label_names):
        if to_model[label] < 0 or not (target_set.labels == label).any():
            continue
        of_class = target_set.labels == label
        ids = rng.permutation(np.unique(window_recordings[of_class]))
        counts = np.array([np.count_nonzero(of_class & (window_recordings == i)) for i in ids])
        if counts.sum() < per_class:
            raise ValueError(
                f"{target_set.path}: --target-labels {per_class}: class {name!r} has only "
                f"{counts.sum()} windows (in {ids.size} recording(s))"
            )
        if spread:
            chosen = ids[:per_class]
            pools = [
                rng.permutation(np.flatnonzero(of_class & (window_recordings == i))) for i in chosen
            ]
            # round robin over the chosen recordings, a recording's windows in random order
            turns = [
                pool[n] for n in range(max(map(len, pools))) for pool in pools if n < len(pool)
            ]
            labelled.append(np.sort(np.array(turns[:per_class])))
        else:
            chosen = ids[: np.searchsorted(np.cumsum(counts), per_class) + 1]
            pool = np.flatnonzero(of_class & np.isin(window_recordings, chosen))
            labelled.append(np.sort(rng.choice(pool, per_class, replace=False)))
        held_recordings[name] = sorted(int(i) for i in chosen)
    held = np.isin(recordings, [i for ids in held_recordings.values() for i in ids])
    return np.concatenate(labelled), np.flatnonzero(held), held_recordings


def offset_windows(
    target_set: WindowDataset, labelled: np.ndarray, to_model: np.ndarray
) -> torch.utils.data.Dataset:
    """The fine-tuning windows: the labelled windows `labelled` of `target_set` and every window
    of their samples at a hop of window // FINETUNE_OFFSETS, labels mapped by `to_model` (each
    window is of its sample's class). Only the labelled windows' samples are read."""
    input_config = {**target_set.input_config, "hop": max(1, target_set.window // FINETUNE_OFFSETS)}
    samples = np.unique(target_set.samples[labelled])
    shifted = WindowDataset(target_set.path, samples=samples, **input_config)
    return ConcatDataset(
        [
            _Relabelled(target_set, labelled, to_model),
            _Relabelled(shifted, np.arange(len(shifted)), to_model),
        ]
    )


def finetune_network(
    model: nn.Module,
    labelled: ConcatDataset,
    source_set,
    config: TrainConfig,
    lr: float,
    steps: int,
    device,
    log: Log = log_to_stderr,
    source_weight: float = FINETUNE_SOURCE_WEIGHT,
) -> tuple[nn.Module, list[dict]]:
    """(`model` fine-tuned, history): `steps` Adam steps at `lr` on the whole network, each on
    the cross-entropy of `config.batch_size` windows of `labelled` (the `_Relabelled` parts of
    `offset_windows`; drawn with replacement, each class equally often) plus `source_weight` x
    that of `config.batch_size` windows of `source_set` (drawn with replacement: the simulation
    keeps the features general, where the few labelled recordings alone would be memorized; a
    weight below 1 lets the real labels win where the two disagree), batch norm in eval mode (the
    source statistics: a few labelled windows are too few to estimate them). No early
    stopping: no labelled target window is left to validate on. Seeded by `config.seed`;
    history: the mean losses of every tenth of the steps. Modifies and returns `model`, on the
    CPU, in eval mode."""
    labels = torch.from_numpy(np.concatenate([part.labels for part in labelled.datasets]))
    counts = torch.bincount(labels)
    generator = torch.Generator().manual_seed(config.seed)
    draws = steps * config.batch_size
    target_batches = DataLoader(
        labelled,
        batch_size=config.batch_size,
        sampler=WeightedRandomSampler(1.0 / counts[labels], draws, generator=generator),
        num_workers=config.workers,
    )
    source_batches = DataLoader(
        source_set,
        batch_size=config.batch_size,
        sampler=RandomSampler(source_set, replacement=True, num_samples=draws, generator=generator),
        num_workers=config.workers,
    )
    model.to(device).eval()
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    history, sums, every = [], torch.zeros(2, dtype=torch.float64), max(1, steps // 10)
    for step, ((x, y), (xs, ys)) in enumerate(zip(target_batches, source_batches, strict=True), 1):
        target_loss = nn.functional.cross_entropy(model(x.to(device)), y.to(device))
        source_loss = nn.functional.cross_entropy(model(xs.to(device)), ys.to(device))
        optimizer.zero_grad(set_to_none=True)
        (target_loss + source_weight * source_loss).backward()
        optimizer.step()
        sums += torch.tensor([target_loss.item(), source_loss.item()], dtype=torch.float64)
        if step % every == 0 or step == steps:
            n = (step - 1) % every + 1
            target_mean, source_mean = (sums / n).tolist()
            history.append({"step": step, "target_loss": target_mean, "source_loss": source_mean})
            log(
                f"fine-tune step {step}/{steps}: target loss {target_mean:.4f}, source loss "
                f"{source_mean:.4f}"
            )
            sums.zero_()
    return model.cpu().eval(), history


# ---- the run ---------------------------------------------------------------------------------


def _common_channels(source: Path, target: Path, config: TrainConfig) -> list[str]:
    if config.channels is not None:
        return config.channels
    source_channels = read_dataset(source, load_signals=False).channels
    target_channels = read_dataset(target, load_signals=False).channels
    common = [name for name in source_channels if name in target_channels]
    if not common:
        raise ValueError(
            f"{target}: no channel in common with the source (source: "
            f"{', '.join(source_channels)}; target: {', '.join(target_channels)}); pick "
            "--channels"
        )
    return common


def _check_inputs(source: Path, target: Path, out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} is a file, not a run directory")
    for option, path in (("--source", source), ("--target", target)):
        if not path.is_file():
            raise FileNotFoundError(f"{option} {path}: no such dataset file")
    if World.from_env().size > 1:
        raise ValueError("transfer runs in one process, not under torchrun")


def background_samples(source: Path, target: Path) -> np.ndarray:
    """The target samples that the healthy-baseline source file `source` is built on
    (`datagen.baseline`, its `BASELINE_ATTR` record) where `target` is that very file (same
    sha256); empty otherwise."""
    record = baseline_samples(read_dataset(source, load_signals=False).attrs)
    if record is None or record["sha256"] != file_sha256(target):
        return np.array([], dtype=np.int64)
    return np.array(sorted(record["samples"]), dtype=np.int64)


def _target_samples(target: Path, excluded: np.ndarray) -> np.ndarray | None:
    """Every sample of `target` but `excluded` (None: all of them)."""
    if not excluded.size:
        return None
    n_samples = read_dataset(target, load_signals=False).shape[0]
    return np.setdiff1d(np.arange(n_samples), excluded)


def transfer(
    source: str | Path,
    target: str | Path,
    out: str | Path,
    config: TransferConfig,
    log: Log = log_to_stderr,
    groups: GroupTable | None = None,
) -> dict:
    """Train on `source`, adapt by `config.method`, score on `target` and write the run
    directory `out` (module docstring). With `groups` (a table of the target's recordings,
    `diagnosis.groups.read_groups`) the report has ``by_group``. Returns the metrics written
    to ``metrics.json``. Raises ValueError (FileNotFoundError for a missing file) naming the
    file or option before anything is written."""
    source, target, out = Path(source), Path(target), Path(out)
    _check_inputs(source, target, out)
    target_groups = None if groups is None else recording_groups(groups, target)
    spec = replace(config.training, channels=_common_channels(source, target, config.training))
    training, window_record = resolve_windows(spec, source)  # the source is the training file
    device = resolve_device(training.device)
    train_samples, val_samples = split_samples(source, training)
    train_set = window_dataset(source, training, train_samples)
    val_set = window_dataset(source, training, val_samples)
    background = background_samples(source, target)
    target_set = WindowDataset(
        target, samples=_target_samples(target, background), **train_set.input_config
    )
    if background.size:
        log(
            f"{target.name}: samples {', '.join(map(str, background))} are the real healthy "
            f"segments {source.name} is built on: kept out of adaptation and test"
        )
    to_model = label_mapping(train_set.label_names, target_set.label_names, target)
    if config.method in UNSUPERVISED_METHODS and len(target_set) < 2:
        raise ValueError(f"{target}: method {config.method!r} needs at least 2 target windows")
    held_out = np.array([], dtype=np.int64)
    if config.method == "finetune":
        labelled, held_out, held_recordings = finetune_split(
            target_set,
            target_recordings(target),
            to_model,
            config.target_labels,
            config.label_draw_seed,
            spread=config.label_recordings == "spread",
        )
    test_samples = np.setdiff1d(np.unique(target_set.samples), held_out)
    if test_samples.size == 0:
        raise ValueError(f"{target}: no target windows left to test on")
    test_set = WindowDataset(target, samples=test_samples, **train_set.input_config)
    untested = [
        name
        for k, name in enumerate(target_set.label_names)
        if (target_set.labels == k).any() and not (test_set.labels == k).any()
    ]
    if untested:
        log(f"warning: no test windows of {', '.join(untested)} (all its recordings are held)")
    meta = checkpoint_dict(
        model_name=training.model,
        model_config=network_config(training, train_set),
        label_names=train_set.label_names,
        input_config=train_set.input_config,
        training=spec.to_dict(),
        data=data_fingerprint(source),
    )
    log(
        f"transfer {config.method}: {training.model} on {source.name} ({len(train_set)} "
        f"training, {len(val_set)} validation windows) -> {target.name} ({len(test_set)} test "
        f"windows), {window_text(window_record)}, input {training.input} "
        f"{list(train_set.item_shape)}, device {device}{thread_text()}"
    )

    fit = dict(val_set=val_set, config=training, world=World(), device=device, log=log)
    source_only, history, best_epoch = fit_network(meta, train_set, **fit)
    adapted, adaptation = source_only, {}
    if config.method == "adabn":
        adapted = adapt_batch_norm(
            copy.deepcopy(source_only), target_set, training.batch_size, device
        )
    elif config.method in FEATURE_ALIGNMENT_METHODS:
        discrepancy = {
            "coral": _Coral,
            "mmd": _MMD,
            "dann": lambda: _DomainAdversary(source_only.feature_dim),
        }[config.method]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(training.seed)
            objective = _AdaptationObjective(
                discrepancy(), target_set, config.adapt_weight, training
            )
        log(f"adaptation: {config.method}, weight {config.adapt_weight:g}")
        adapted, *run = fit_network(meta, train_set, **fit, objective=objective)
        adaptation = dict(zip(("history", "best_epoch"), run, strict=True))
    elif config.method == "finetune":
        parameters = config.parameters()
        windows = offset_windows(target_set, labelled, to_model)
        log(
            f"fine-tuning on {labelled.size} labelled target windows ({len(windows)} with "
            f"offsets), {parameters['steps']} steps, lr {parameters['lr']:g}"
        )
        adapted, finetune_history = finetune_network(
            copy.deepcopy(source_only),
            windows,
            train_set,
            training,
            parameters["lr"],
            parameters["steps"],
            device,
            log,
            source_weight=config.finetune_source_weight,
        )
        adaptation = {
            "history": finetune_history,
            "training_windows": len(windows),
            "labelled_windows": [
                {"sample": int(target_set.samples[i]), "start": int(target_set.starts[i])}
                for i in labelled
            ],
            "held_recordings": held_recordings,
            "held_samples": held_out.tolist(),
        }

    model_file = out / TORCH_FILE
    report = _report(adapted, meta, model_file, test_set, device, target_groups)
    baseline = (
        report
        if adapted is source_only
        else _report(source_only, meta, model_file, test_set, device, target_groups)
    )
    record = {
        "method": config.method,
        "parameters": config.parameters(),
        "protocol": _protocol(config.method),
        "target": data_fingerprint(target),
    }
    metrics = {
        **record,
        "model": training.model,
        "training": spec.to_dict(),
        "windows": window_record,
        "torch_threads": torch.get_num_threads(),
        "source": {
            "history": history,
            "best_epoch": best_epoch,
            "train_samples": train_samples.tolist(),
            "validation_samples": val_samples.tolist(),
            "train_windows": len(train_set),
            "validation_windows": len(val_set),
        },
        "labels": {
            "common": [n for n in target_set.label_names if n in train_set.label_names],
            "source_only": [n for n in train_set.label_names if n not in target_set.label_names],
            "target_only": [n for n in target_set.label_names if n not in train_set.label_names],
        },
        "test": {
            "samples": test_samples.tolist(),
            "windows": len(test_set),
            "adaptation_windows": len(target_set) if config.method in UNSUPERVISED_METHODS else 0,
            "classes_without_windows": untested,
            "background_samples": background.tolist(),
        },
        "source_only_balanced_accuracy": baseline["balanced_accuracy"],
        "source_only_accuracy": baseline["accuracy"],
        "source_only_macro_f1": baseline["macro_f1"],
        "groups": None if groups is None else groups.path.name,
        "adaptation": adaptation,
        "report": report,
    }

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / METRICS_FILE, metrics)
    title = f"{training.model} {config.method}: {source.name} -> {target.name}"
    plot_confusion(report, out / CONFUSION_FILE, title=title)
    panels = [("source only (none)", source_only, source_only)]
    if config.method != "none":
        # AdaBN keeps the source statistics for source windows (domain-specific batch norm)
        source_view = source_only if config.method == "adabn" else adapted
        panels.append((f"after {config.method}", source_view, adapted))
    _plot_embedding(panels, val_set, test_set, training.seed, device, out / EMBEDDING_FILE)
    save_checkpoint(out, {**meta, "transfer": record}, adapted)
    log(
        f"target balanced accuracy {report['balanced_accuracy']:.4f}, accuracy "
        f"{report['accuracy']:.4f} (source only: {baseline['balanced_accuracy']:.4f}, "
        f"{baseline['accuracy']:.4f}); wrote {model_file}"
    )
    return metrics


def _protocol(method: str) -> str:
    if method == "none":
        return "source only: no target window is seen before testing"
    if method == "finetune":
        return (
            "labelled target windows drawn from whole recordings held out of the test set; the "
            "test set is every window of the other recordings"
        )
    return TRANSDUCTIVE


def _report(
    model: nn.Module, meta: dict, model_file: Path, test_set: WindowDataset, device, groups
):
    """The evaluation report of `model` on the target's test windows (groups: group name ->
    recording ids, or None)."""
    trained = TrainedModel("torch", model, meta, model_file)
    proba = predict_proba(trained, test_set, device=device)
    return dataset_report(test_set, proba, meta["label_names"], DEFAULT_BANDS, groups)


@torch.no_grad()
def embedding_features(model: nn.Module, dataset, positions: np.ndarray, device) -> np.ndarray:
    """`model.features` [len(positions), feature_dim] (float64) of windows `positions` of
    `dataset`, in eval mode."""
    model.to(device).eval()
    loader = DataLoader(Subset(dataset, positions.tolist()), batch_size=256)
    features = torch.cat([model.features(x.to(device)).cpu() for x, _ in loader])
    model.cpu()
    return features.double().numpy()


def _plot_embedding(
    panels: list[tuple[str, nn.Module, nn.Module]],
    source_set: WindowDataset,
    target_set: WindowDataset,
    seed: int,
    device,
    path: Path,
) -> None:
    """PCA to 2-D of the features of up to EMBEDDING_WINDOWS seeded windows per domain, one
    panel per (title, model for the source windows, model for the target windows), colour =
    class, marker = domain; PNG written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from sklearn.decomposition import PCA

    rng = np.random.default_rng(seed)
    domains = []
    for name, marker, dataset in (("source", "o", source_set), ("target", "x", target_set)):
        size = min(EMBEDDING_WINDOWS, len(dataset))
        positions = np.sort(rng.choice(len(dataset), size, replace=False))
        names = np.array(dataset.label_names)[dataset.labels[positions]]
        domains.append((name, marker, dataset, positions, names))
    classes = list(dict.fromkeys([*source_set.label_names, *target_set.label_names]))
    colours = {name: plt.cm.tab10(k % 10) for k, name in enumerate(classes)}
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 5), squeeze=False)
    for ax, (title, source_model, target_model) in zip(axes[0], panels, strict=True):
        features = [
            embedding_features(model, dataset, positions, device)
            for model, (_, _, dataset, positions, _) in zip(
                (source_model, target_model), domains, strict=True
            )
        ]
        points = PCA(n_components=2, svd_solver="full").fit_transform(np.vstack(features))
        parts = np.split(points, [len(features[0])])
        for part, (_, marker, _, _, names) in zip(parts, domains, strict=True):
            ax.scatter(
                part[:, 0],
                part[:, 1],
                c=[colours[n] for n in names],
                marker=marker,
                s=14,
                alpha=0.6,
                linewidths=1,
            )
        ax.set_title(title)
        ax.set_xlabel("PC 1")
        ax.set_ylabel("PC 2")
    handles = [Line2D([], [], color=colours[n], marker="s", linestyle="", label=n) for n in classes]
    handles += [
        Line2D([], [], color="black", marker=marker, linestyle="", label=name)
        for name, marker, *_ in domains
    ]
    axes[0][-1].legend(handles=handles, loc="best", fontsize="small")
    fig.tight_layout()
    with atomic_output(path) as temporary:
        fig.savefig(temporary, format="png", dpi=100)
    plt.close(fig)
