"""The neural models' training loop: Adam on the cross-entropy, early stopping, noise
augmentation, distributed data parallel.

`fit_network` builds the model of a checkpoint dict with fresh weights from the seed, then
makes one pass over the shuffled training windows per epoch (Adam, the lr constant or cosine
annealed step by step) and computes the validation loss and accuracy after each epoch;
training stops when the validation loss has not improved for `patience` epochs and the weights
of the best epoch are kept. Under torchrun (`diagnosis.distributed`) every process trains a
DistributedDataParallel copy of the model on its shard of each epoch's windows
(DistributedSampler) and validates on its share of the validation windows; the losses and
counts are summed over the processes, so every process takes the same early-stopping
decision. Only rank 0 logs.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Subset

from .config import TrainConfig
from .distributed import World, share_rank0_buffers, sum_over_world
from .models import build_model

Log = Callable[[str], None]


def log_to_stderr(message: str) -> None:
    """The default `Log`: one line on stderr, flushed (progress shows while a run goes on)."""
    print(message, file=sys.stderr, flush=True)


def fit_network(
    meta: dict,
    train_set: Dataset,
    val_set: Dataset,
    config: TrainConfig,
    world: World,
    device: torch.device,
    log: Log,
    objective: nn.Module | None = None,
) -> tuple[nn.Module, list[dict], int]:
    """Train the neural model of the checkpoint metadata `meta` (module docstring).

    Parameters
    ----------
    meta
        The checkpoint dict (`diagnosis.checkpoint.checkpoint_dict`): its ``model`` is built
        with fresh weights from ``config.seed``.
    train_set, val_set
        The training and validation windows.
    config
        The hyper-parameters (epochs, batch size, lr and schedule, patience, seed, workers,
        noise augmentation).
    world
        This process's place among the torchrun processes.
    device
        Where the model trains.
    log
        Where the progress lines go (rank 0 only).
    objective
        Called as ``objective(model, x, y, progress)`` -> (logits, loss) for each training
        batch in place of the cross-entropy of ``model(x)`` (progress: the share of the
        epochs done, in [0, 1)); its parameters are trained with the model's. None: the
        cross-entropy.

    Returns
    -------
    tuple
        (the model with the best epoch's weights, on the CPU in eval mode, the history: one
        dict per epoch, the best epoch).

    Raises
    ------
    ValueError
        With fewer than 2 training windows per process, or a NaN validation loss in every
        epoch.
    """
    model = build_model(meta["model"]["name"], meta["model"]["config"], seed=config.seed)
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
        train_loss, train_accuracy = _means(sum_over_world(sums, world))
        share_rank0_buffers(model, world)
        val_loss, val_accuracy = _means(
            sum_over_world(_validation_sums(model, val_loader, device), world)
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
    """Raw windows plus white Gaussian noise at a random SNR per window.

    Parameters
    ----------
    x
        Raw windows [N, C, L], z-scored (unit power per channel).
    snr_range
        (low, high) dB: each window's SNR is drawn uniformly from it.
    generator
        The noise's random generator, on the windows' device.

    Returns
    -------
    torch.Tensor
        [N, C, L], the noisy windows z-scored again.
    """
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
