"""Simulation speed of the numba RK4 path, per fault type, against the scipy reference.

    python bench/simulate.py [--repeats N] [--reference-repeats N]

Runs pinned to one CPU core with one numba thread, on the reference paper's case of
configs/paper_er16k.toml (ER-16K, 1750 rpm, 50 N, 1.2 mm defects, fs = 25.6 kHz) at the default
internal step; the RK4 path on the config's record (2 s after 0.2 s settling), the reference
(datagen.reference) on a 0.1 s record in the same process. "Simulated seconds" count all
integrated model time (settling, record and FIR tail); a run's wall time is the whole
`simulate()` call, static equilibrium and decimation included; rates are medians of the repeats,
which are interleaved over the fault types.
Prints a markdown table, the machine and the command.
"""

import argparse
import os
import platform
import shlex
import sys
from dataclasses import replace
from functools import partial
from pathlib import Path

import numba
from common import cpu_model, median_wall_times  # bench/common.py, beside this script

from datagen.config import build_spec, load_config
from datagen.faults import FAULTS
from datagen.integrator import SampleGrid, simulate
from datagen.reference import simulate_reference
from datagen.spec import DEFAULT_MAX_STEP

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper_er16k.toml"
# From t = 0 through the pitted ball's first pass of the load zone (about 61-69 ms).
REFERENCE_RECORD = {"duration": 0.1, "settle": 0.0}
TARGET_RATE = 20.0  # simulated s per wall-clock s per core
TARGET_SPEEDUP = 500.0


def simulated_seconds(fs: float, duration: float, settle: float) -> float:
    """Model time integrated for a record (settling + record + FIR tail), s."""
    grid = SampleGrid.for_record(fs, duration, settle, DEFAULT_MAX_STEP)
    return grid.n_steps * grid.dt


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs per case (numba path)")
    parser.add_argument("--reference-repeats", type=int, default=3, help="runs per case (scipy)")
    args = parser.parse_args()
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    numba.set_num_threads(1)

    config = load_config(CONFIG)
    specs = {fault: build_spec(config, fault, str(CONFIG)) for fault in FAULTS}
    fs, duration, settle = (getattr(specs["healthy"], key) for key in ("fs", "duration", "settle"))
    record = {"duration": duration, "settle": settle}

    def runs(record):
        """The specs of every fault with the record `record` at the default step."""
        return {
            fault: replace(spec, **record, max_step=DEFAULT_MAX_STEP)
            for fault, spec in specs.items()
        }

    simulate(replace(specs["compound"], duration=0.01, settle=0.0))  # JIT warm-up

    numba_walls = median_wall_times(
        args.repeats,
        {fault: partial(simulate, spec) for fault, spec in runs(record).items()},
    )
    reference_walls = median_wall_times(
        args.reference_repeats,
        {
            fault: partial(simulate_reference, spec)
            for fault, spec in runs(REFERENCE_RECORD).items()
        },
    )
    rows = []
    for fault in specs:
        numba_rate = simulated_seconds(fs, **record) / numba_walls[fault]
        reference_rate = simulated_seconds(fs, **REFERENCE_RECORD) / reference_walls[fault]
        rows.append((fault, numba_rate, reference_rate, numba_rate / reference_rate))

    print(
        "| fault | RK4 (numba), simulated s / s | reference (scipy DOP853), simulated s / s "
        "| speed-up |"
    )
    print("|---|---:|---:|---:|")
    for fault, numba_rate, reference_rate, speedup in rows:
        print(f"| {fault} | {numba_rate:.1f} | {reference_rate:.4f} | {speedup:,.0f}x |")
    slowest = min(row[1] for row in rows)
    least = min(row[3] for row in rows)
    print()
    print(
        f"Targets: >= {TARGET_RATE:g} simulated s / s per core (slowest: {slowest:.1f}, "
        f"{'met' if slowest >= TARGET_RATE else 'NOT met'}); >= {TARGET_SPEEDUP:g}x the "
        f"reference (least: {least:,.0f}x, {'met' if least >= TARGET_SPEEDUP else 'NOT met'})."
    )
    print(
        f"Machine: {cpu_model()}, {os.cpu_count()} cores (run pinned to 1 core, "
        f"{numba.get_num_threads()} numba thread); Python {platform.python_version()}, "
        f"numba {numba.__version__}."
    )
    print(
        f"Case: {CONFIG.name}, fs = {fs:g} Hz, internal step <= {DEFAULT_MAX_STEP:g} s; RK4 "
        f"record {record['duration']:g} s after {record['settle']:g} s settling, reference "
        f"record {REFERENCE_RECORD['duration']:g} s from t = 0; medians of {args.repeats} (RK4) "
        f"and {args.reference_repeats} (reference) runs."
    )
    print(f"Command: python {shlex.join(sys.argv)}")


if __name__ == "__main__":
    main()
