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
decision. Only rank 0 logs. `fit_networks` trains the members of a seed ensemble at once, as
one stacked network (`diagnosis.stacking`), each as `fit_network` trains it alone.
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
from .stacking import Stacked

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
    ((model, history, best_epoch),) = fit_networks(
        meta, train_set, val_set, [config], world, device, log, objective
    )
    return model, history, best_epoch


def fit_networks(
    meta: dict,
    train_set: Dataset,
    val_set: Dataset,
    configs: list[TrainConfig],
    world: World,
    device: torch.device,
    log: Log,
    objective: nn.Module | None = None,
) -> list[tuple[nn.Module, list[dict], int]]:
    """`fit_network` of one model per config of `configs` (the same but for the seed: the
    members of a seed ensemble), trained at once: two or more as one stacked network
    (`diagnosis.stacking`), each on its own seed's batches, its own early stopping and best
    epoch, its progress lines marked "member k:"; what each gets is what it gets trained alone,
    up to rounding. Several members train in one process, by the cross-entropy (ValueError
    with `objective` or under torchrun). Returns `fit_network`'s tuple per config."""
    count = len(configs)
    if count > 1 and (objective is not None or world.size > 1):
        raise ValueError("members train at once by the cross-entropy, in one process")
    config = configs[0]
    models = [
        build_model(meta["model"]["name"], meta["model"]["config"], seed=member.seed)
        for member in configs
    ]
    network = models[0] if count == 1 else Stacked(models)
    network.to(device)
    wrapped = (
        DistributedDataParallel(
            network, device_ids=[device.index] if device.type == "cuda" else None
        )
        if world.size > 1
        else network
    )
    samplers = [
        DistributedSampler(
            train_set, num_replicas=world.size, rank=world.rank, shuffle=True, seed=member.seed
        )
        for member in configs
    ]
    if len(samplers[0]) < 2:
        raise ValueError(
            f"{len(train_set)} training window(s) for {world.size} process(es): batch "
            "normalisation needs at least 2 per process"
        )
    # drop the last short batch (it may hold a single window, which batch norm refuses); the
    # sampler reshuffles every epoch, so no window is left out for good
    loaders = [
        DataLoader(
            train_set,
            batch_size=config.batch_size,
            sampler=sampler,
            drop_last=len(sampler) > config.batch_size,
            num_workers=config.workers,
            persistent_workers=config.workers > 0,
        )
        for sampler in samplers
    ]
    val_share = Subset(val_set, range(world.rank, len(val_set), world.size))
    val_loader = DataLoader(val_share, batch_size=config.batch_size, num_workers=config.workers)
    parameters = list(network.parameters())
    if objective is not None:
        parameters += list(objective.to(device).parameters())
    optimizer = torch.optim.Adam(parameters, lr=config.lr)
    steps = len(loaders[0])
    schedule = (
        torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.epochs * steps)
        if config.lr_schedule == "cosine"
        else None
    )
    noises = [
        torch.Generator(device=device).manual_seed(member.seed + world.rank) for member in configs
    ]
    if count == 1:
        states = [
            lambda: {key: value.detach().clone() for key, value in network.state_dict().items()}
        ]
    else:  # each member's own weights, not the whole stacked network's
        states = [lambda k=k: network.member_state(k) for k in range(count)]
    progress = [
        _Progress(member_log, state)
        for member_log, state in zip(member_logs(log, count), states, strict=True)
    ]
    for epoch in range(1, config.epochs + 1):
        started = time.perf_counter()
        for sampler in samplers:
            sampler.set_epoch(epoch)
        wrapped.train()
        sums = torch.zeros(count, 3, dtype=torch.float64, device=device)  # loss x n, correct, n
        for step, batches in enumerate(zip(*loaders, strict=True)):
            xs = [x.to(device) for x, _ in batches]
            ys = [y.to(device) for _, y in batches]
            if config.augment_snr is not None:
                xs = [with_noise(x, config.augment_snr, g) for x, g in zip(xs, noises, strict=True)]
            optimizer.zero_grad(set_to_none=True)
            if objective is None:
                logits = member_logits(wrapped, xs)
                losses = [
                    torch.nn.functional.cross_entropy(logits[:, k], y) for k, y in enumerate(ys)
                ]
            else:
                share = (epoch - 1 + step / steps) / config.epochs
                logits, loss = objective(wrapped, xs[0], ys[0], share)
                logits, losses = logits[:, None], [loss]
            sum(losses[1:], losses[0]).backward()
            optimizer.step()
            if schedule is not None:
                schedule.step()
            for k, (y, loss) in enumerate(zip(ys, losses, strict=True)):
                sums[k] += _batch_sums(logits[:, k].detach(), y, loss.detach() * len(y))
        train_sums = sum_over_world(sums, world)
        share_rank0_buffers(network, world)
        val_sums = sum_over_world(_validation_sums(network, val_loader, device, count), world)
        seconds = round(time.perf_counter() - started, 3)
        for k, member in enumerate(progress):
            if member.stopped:
                continue
            member.record(
                epoch,
                train_sums[k],
                val_sums[k],
                optimizer.param_groups[0]["lr"],
                seconds,
                config,
                world,
            )
        if all(member.stopped for member in progress):
            break
    fitted = []
    for model, member in zip(models, progress, strict=True):
        if member.best_state is None:
            raise ValueError(
                f"the validation loss was NaN in every epoch: lower the lr ({config.lr:g})"
            )
        model.load_state_dict(member.best_state)
        if world.rank == 0:
            member.log(f"best epoch {member.best_epoch}: val loss {member.best_loss:.4f}")
        fitted.append((model.cpu().eval(), member.history, member.best_epoch))
    return fitted


class _Progress:
    """One member's history, best epoch and early stopping in `fit_networks`."""

    def __init__(self, log: Log, state: Callable[[], dict]):
        self.log, self.state = log, state  # state: a copy of the member's weights now
        self.history: list[dict] = []
        self.best_loss, self.best_epoch, self.best_state = float("inf"), 0, None
        self.stopped = False

    def record(self, epoch, train_sums, val_sums, lr, seconds, config, world) -> None:
        """The epoch's entry from its (loss x n, correct, n) sums; the member's weights kept
        when the validation loss is the lowest yet; stopped after `patience` epochs without."""
        train_loss, train_accuracy = _means(train_sums)
        val_loss, val_accuracy = _means(val_sums)
        entry = {
            "epoch": epoch,
            "train_loss": train_loss,
            "train_accuracy": train_accuracy,
            "val_loss": val_loss,
            "val_accuracy": val_accuracy,
            "lr": lr,  # after the epoch's last step
            "seconds": seconds,
        }
        self.history.append(entry)
        improved = val_loss < self.best_loss
        if improved:
            self.best_loss, self.best_epoch = val_loss, epoch
            self.best_state = self.state()
        if world.rank == 0:
            self.log(
                f"epoch {epoch}/{config.epochs}: train loss {train_loss:.4f} acc "
                f"{train_accuracy:.3f}, val loss {val_loss:.4f} acc {val_accuracy:.3f}"
                f"{' (best)' if improved else ''}, {seconds:.1f} s"
            )
        if epoch - self.best_epoch >= config.patience:
            self.stopped = True
            if world.rank == 0:
                self.log(f"early stop: no lower validation loss for {config.patience} epochs")


def member_logits(network: nn.Module, windows: list[torch.Tensor]) -> torch.Tensor:
    """Each member's logits of its windows, [N, members, n_classes]: one model's, or a
    `Stacked` network's of the members' windows side by side."""
    if len(windows) == 1:
        return network(windows[0])[:, None]
    return network(network.inputs(windows))


def member_logs(log: Log, count: int) -> list[Log]:
    """One log per member of `count`: `log` itself for a single model, else `log` with every
    line of member k starting "member k: " (k from 1)."""
    if count == 1:
        return [log]
    return [lambda line, k=k: log(f"member {k}: {line}") for k in range(1, count + 1)]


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
def _validation_sums(model, loader, device, members: int = 1) -> torch.Tensor:
    """(loss x n, correct, n) of each of the `members` of `model` (one model, or a `Stacked`
    network, each member reading the same windows) in eval mode over `loader`: [members, 3]."""
    model.eval()
    sums = torch.zeros(members, 3, dtype=torch.float64, device=device)
    for x, y in loader:
        x, y = x.to(device), y.to(device)
        logits = member_logits(model, [x] * members)
        for k in range(members):
            loss = torch.nn.functional.cross_entropy(logits[:, k], y, reduction="sum")
            sums[k] += _batch_sums(logits[:, k], y, loss)
    return sums
