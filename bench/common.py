"""Shared by the benchmarks: timing by interleaved medians, and the machine they ran on."""

import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent  # the environment's datagen / diagnosis entry points


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (or what the platform module knows)."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def print_torch_provenance(script: str, threads: int) -> None:
    """Print the machine (CPU, cores, Python, torch and its thread count) and the command line
    of bench script `script` (its path from the project root), for the torch benchmarks."""
    import torch

    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"torch {torch.__version__}, {threads} torch thread(s)"
    )
    print("command: " + shlex.join(["python", script, *sys.argv[1:]]))


def wall_times(repeats: int, calls: dict) -> dict:
    """Wall-clock times (s) of each zero-argument call in `calls`, one per round, over
    `repeats` rounds that run every call once, so that load from other processes spreads over
    all of them."""
    times = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            start = time.perf_counter()
            call()
            times[name].append(time.perf_counter() - start)
    return times


def median_wall_times(repeats: int, calls: dict) -> dict:
    """Median wall-clock time (s) of each call in `calls` over `repeats` rounds (`wall_times`)."""
    return {name: statistics.median(values) for name, values in wall_times(repeats, calls).items()}


def tool(name: str) -> str:
    """The environment's console script `name` (datagen, diagnosis), else `name` on PATH."""
    path = BIN / name
    return str(path) if path.exists() else name


def run(command: list) -> float:
    """Run a command line, echoing it to stderr, stopping on failure; its wall time, s."""
    command = [str(part) for part in command]
    print("$ " + shlex.join(command), file=sys.stderr, flush=True)
    start = time.perf_counter()
    subprocess.run(command, check=True)
    return time.perf_counter() - start
