"""Distributed data parallel training: this process's place among torchrun's processes.

Started by ``torchrun`` (which sets RANK, LOCAL_RANK and WORLD_SIZE), every process joins the
process group (NCCL on CUDA, Gloo on the CPU) for the training (`process_group`); the training
loop (`diagnosis.fitting`) sums its losses and counts over the processes (`sum_over_world`),
so that every process takes the same early-stopping decision, and gives them rank 0's
batch-norm statistics (`share_rank0_buffers`). Without torchrun the same code runs as a world
of one, where all of these do nothing.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import torch
import torch.distributed as dist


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


@contextmanager
def process_group(world: World, device: torch.device) -> Iterator[None]:
    """Join torchrun's process group for the block (nothing to do in a world of one).

    Parameters
    ----------
    world
        This process's place among the processes.
    device
        Its device: NCCL on CUDA, Gloo on the CPU.
    """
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


def sum_over_world(values: torch.Tensor, world: World) -> torch.Tensor:
    """`values` summed over the processes, in place (as they are in a world of one)."""
    if world.size > 1:
        dist.all_reduce(values, op=dist.ReduceOp.SUM)
    return values


def share_rank0_buffers(model: torch.nn.Module, world: World) -> None:
    """Give every process rank 0's batch-norm statistics, the ones rank 0 saves (each process
    updated its own with its last batch)."""
    if world.size > 1:
        for buffer in model.buffers():
            dist.broadcast(buffer, src=0)
