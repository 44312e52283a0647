"""Shared by the benchmarks: timing by interleaved medians, and the machine they ran on."""

import platform
import statistics
import time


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


def median_wall_times(repeats: int, calls: dict) -> dict:
    """Median wall-clock time (s) of each zero-argument call in `calls`, over `repeats` rounds
    that run every call once, so that load from other processes spreads over all of them."""
    times = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            start = time.perf_counter()
            call()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in times.items()}
