"""Fine-tuning on a few labelled target windows (`diagnosis.transfer`'s finetune).

`finetune_split` draws the labelled windows, per class, from whole recordings that it holds
out of the test set; `offset_windows` adds the windows of their samples at other offsets;
`finetune_networks` fine-tunes the whole network on them next to source windows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import ConcatDataset, DataLoader, RandomSampler, WeightedRandomSampler

from datagen.io import Dataset

from .config import TrainConfig
from .data import WindowDataset
from .fitting import Log, member_logits, member_logs
from .groups import recording_ids
from .stacking import Stacked

FINETUNE_OFFSETS = 16
"""Fine-tuning augmentation: the labelled windows' samples are cut into windows every
window // FINETUNE_OFFSETS points, each a labelled window of its sample's class."""


class Relabelled(torch.utils.data.Dataset):
    """Windows `positions` of `dataset` with `labels`, the model's class index of each (the
    file's labels mapped to the model's, or pseudo-labels); `labels` is read without reading a
    signal."""

    def __init__(self, dataset: WindowDataset, positions: np.ndarray, labels: np.ndarray):
        self.dataset, self.positions = dataset, positions
        self.labels = np.asarray(labels, dtype=np.int64)

    def __len__(self) -> int:
        return self.positions.size

    def __getitem__(self, index):
        x, _ = self.dataset[int(self.positions[index])]
        return x, torch.tensor(self.labels[index])


def target_recordings(target: Path, meta: Dataset | None = None) -> np.ndarray:
    """The recording id of each sample of `target` (condition RECORDING_CONDITION, which
    keeps finetune's labelled recordings out of the test set; `meta`: its metadata, None: read
    here); raises ValueError, naming the file, when it has none."""
    return recording_ids(target, "method 'finetune' needs", meta)[1]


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
    shifted = WindowDataset(
        target_set.path, samples=samples, meta=target_set.metadata, **input_config
    )
    return ConcatDataset(
        [
            Relabelled(target_set, labelled, to_model[target_set.labels[labelled]]),
            Relabelled(shifted, np.arange(len(shifted)), to_model[shifted.labels]),
        ]
    )


def finetune_networks(
    models: list[nn.Module],
    labelled: list[ConcatDataset],
    source_set,
    configs: list[TrainConfig],
    lr: float,
    steps: int,
    device,
    log: Log,
    *,
    source_weight: float,
) -> list[tuple[nn.Module, list[dict]]]:
    """Fine-tune the whole of each network of `models` on labelled target windows next to
    source windows; two or more (the members of a seed ensemble) at once, as one stacked
    network (`diagnosis.stacking`), each on its own batches, its progress lines marked
    "member k:": what each gets is what it gets tuned alone, up to rounding.

    `steps` Adam steps at `lr`, each on the cross-entropy of `config.batch_size` windows of
    `labelled` (drawn with replacement, each class equally often) plus `source_weight` x that
    of `config.batch_size` windows of `source_set` (drawn with replacement: the simulation
    keeps the features general, where the few labelled recordings alone would be memorized; a
    weight below 1 lets the real labels win where the two disagree), batch norm in eval mode
    (the source statistics: a few labelled windows are too few to estimate them). No early
    stopping: no labelled target window is left to validate on. Seeded by `config.seed`.

    Parameters
    ----------
    models
        The source-only models, modified.
    labelled
        Each model's labelled target windows as `offset_windows` gives them (their parts'
        labels are read without reading a signal).
    source_set
        The source's training windows.
    configs
        Each model's training config, the same but for the seed (its batch size and
        workers are every member's).
    lr, steps
        Adam's learning rate and number of steps.
    device
        Where the models train.
    log
        Where the progress lines go.
    source_weight
        The weight of the source batches' cross-entropy (0: the labelled windows only).

    Returns
    -------
    list
        Per model: (the model, on the CPU, in eval mode; the history: the mean losses of every
        tenth of the steps).
    """
    count = len(models)
    draws = steps * configs[0].batch_size
    member_batches = []
    for windows, config in zip(labelled, configs, strict=True):
        labels = torch.from_numpy(np.concatenate([part.labels for part in windows.datasets]))
        counts = torch.bincount(labels)
        generator = torch.Generator().manual_seed(config.seed)
        target_batches = DataLoader(
            windows,
            batch_size=config.batch_size,
            sampler=WeightedRandomSampler(1.0 / counts[labels], draws, generator=generator),
            num_workers=config.workers,
        )
        source_batches = DataLoader(
            source_set,
            batch_size=config.batch_size,
            sampler=RandomSampler(
                source_set, replacement=True, num_samples=draws, generator=generator
            ),
            num_workers=config.workers,
        )
        member_batches.append(zip(target_batches, source_batches, strict=True))
    network = models[0] if count == 1 else Stacked(models)
    network.to(device).eval()
    optimizer = torch.optim.Adam(network.parameters(), lr=lr)
    logs = member_logs(log, count)
    histories = [[] for _ in range(count)]
    sums, every = torch.zeros(count, 2, dtype=torch.float64), max(1, steps // 10)
    for step, batches in enumerate(zip(*member_batches, strict=True), 1):
        targets = member_logits(network, [x.to(device) for (x, _), _ in batches])
        sources = member_logits(network, [x.to(device) for _, (x, _) in batches])
        losses = torch.zeros(count, 2, dtype=torch.float64)
        total = 0
        for k, ((_, y), (_, ys)) in enumerate(batches):
            target_loss = nn.functional.cross_entropy(targets[:, k], y.to(device))
            source_loss = nn.functional.cross_entropy(sources[:, k], ys.to(device))
            total = total + target_loss + source_weight * source_loss
            losses[k] = torch.tensor([target_loss.item(), source_loss.item()])
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()
        sums += losses
        if step % every == 0 or step == steps:
            n = (step - 1) % every + 1
            for k, (history, member_log) in enumerate(zip(histories, logs, strict=True)):
                target_mean, source_mean = (sums[k] / n).tolist()
                history.append(
                    {"step": step, "target_loss": target_mean, "source_loss": source_mean}
                )
                member_log(
                    f"fine-tune step {step}/{steps}: target loss {target_mean:.4f}, source "
                    f"loss {source_mean:.4f}"
                )
            sums.zero_()
    tuned = []
    for k, (model, history) in enumerate(zip(models, histories, strict=True)):
        if count > 1:
            model.load_state_dict(network.member_state(k))
        tuned.append((model.cpu().eval(), history))
    return tuned
