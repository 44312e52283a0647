"""What a run needs, checked before it starts: the output's size on disk and the memory of the
samples simulated at a time, against what is free (`check_budget`). A run that cannot fit is
refused with both figures rather than failing hours later, or leaving a partial file behind.

The estimates are upper bounds of the common case: the signals stored as float32 without
compression (generated signals shrink by a few % only, docs/schema.md), and per sample in
flight the kernel's arrays at the internal rate plus copies of the record.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .integrator import SampleGrid
from .spec import SimulationSpec

STORED_BYTES = 4
"""Bytes per stored point: float32."""
STEP_BYTES = 64
"""Memory per internal RK4 step of one sample: the acceleration [2] and the angle track of a
sample's motion ([2 per step, 3]), float64."""
POINT_BYTES = 48
"""Memory per output point and channel of one sample: the decimated record, its noise and
transmission path (float64) and the float32 copy written."""


class BudgetError(ValueError):
    """A run needs more disk or memory than is free (the message gives both)."""


def output_bytes(n_samples: int, n_channels: int, length: int) -> int:
    """Bytes the signals of a dataset file take on disk, at most (uncompressed float32)."""
    return n_samples * n_channels * length * STORED_BYTES


def sample_memory(spec: SimulationSpec, n_channels: int) -> int:
    """Bytes one sample of `spec` needs while it is simulated."""
    grid = SampleGrid.for_record(spec.fs, spec.duration, spec.settle, spec.max_step)
    return grid.n_steps * STEP_BYTES + grid.n_out * n_channels * POINT_BYTES


def free_disk(directory: Path) -> int:
    """Bytes free for this user in `directory`."""
    return shutil.disk_usage(directory).free


def free_memory() -> int | None:
    """Bytes of memory available (Linux's MemAvailable, else the free pages); None where
    unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def size_text(n_bytes: float) -> str:
    """`n_bytes` in B, kB, MB, GB, TB or PB (powers of 1000)."""
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n_bytes) < 1000:
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1000
    return f"{n_bytes:.3g} PB"


def check_budget(
    out: str | Path, spec: SimulationSpec, n_samples: int, n_channels: int, in_flight: int
) -> None:
    """Refuse a run of `n_samples` records of `spec` (`n_channels` channels) into `out`, with
    `in_flight` samples simulated at a time (the worker threads), that the free disk or
    memory cannot hold.

    Raises
    ------
    BudgetError
        Giving the estimate, what is free and what to change.
    """
    out = Path(out)
    length = round(spec.duration * spec.fs)
    needed = output_bytes(n_samples, n_channels, length)
    directory = out.resolve().parent
    free = free_disk(directory)
    if needed > free:
        raise BudgetError(
            f"{out}: needs about {size_text(needed)} on disk ({n_samples} samples x "
            f"{n_channels} channel(s) x {length} points, float32), {size_text(free)} are free "
            f"in {directory}: generate fewer samples, or shorter records"
        )
    per_sample = sample_memory(spec, n_channels)
    available = free_memory()
    if available is not None and per_sample * in_flight > available:
        raise BudgetError(
            f"{out}: each sample needs about {size_text(per_sample)} of memory while it is "
            f"simulated (simulation.fs {spec.fs:g} Hz, simulation.duration {spec.duration:g} s "
            f"after {spec.settle:g} s of settling), {in_flight} at a time: "
            f"{size_text(per_sample * in_flight)}, {size_text(available)} are available: lower "
            "simulation.fs or simulation.duration (or --workers)"
        )
