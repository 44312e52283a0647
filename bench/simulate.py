"""Simulation speed of the numba RK4 path, per fault type, against a user's solve_ivp anchor and
the scipy reference.

    python bench/simulate.py [--repeats N]

Runs pinned to one CPU core with one numba thread, on the reference paper's case of
configs/paper_er16k.toml (ER-16K, 1750 rpm, 50 N, 1.2 mm defects, fs = 25.6 kHz) at the default
internal step, side by side in one run, interleaved:

- the kernel in-process: `simulate()` on the config's record (2 s after 0.2 s settling); a
  run's wall time is the whole call, static equilibrium and decimation included, and
  "simulated seconds" count all integrated model time (settling, record and FIR tail);
- the CLI path: `datagen simulate` of the compound fault (config, simulation, HDF5 file), its
  cost per simulated second from the difference of a 5 s and a 1 s record run back to back, so
  that the start-up cancels (the median of the rounds' differences); run two ways: as whole
  processes, and in this process through `datagen.cli.main` (the same command after the
  start-up: on a shared machine the start-up's seconds of imports vary between runs by more
  than the 4 s of simulation cost);
- the anchor (bench/anchor.py): the same equations in NumPy through solve_ivp's RK45 at
  rtol 1e-6, the right-hand side vectorized over the balls, on a 0.1 s record from t = 0;
- the reference (datagen.reference, DOP853 at rtol 1e-10) on the same 0.1 s record.

Rates are medians of rounds that run every case once. Prints markdown tables, the machine and
the command.
"""

import argparse
import contextlib
import io
import os
import platform
import shlex
import statistics
import sys
import tempfile
from dataclasses import replace
from functools import partial
from pathlib import Path

import numba
from anchor import simulate_anchor  # bench/anchor.py, beside this script
from common import cpu_model, run, tool, wall_times

from datagen.cli import main as cli_main
from datagen.config import build_spec, load_config
from datagen.faults import FAULTS
from datagen.integrator import SampleGrid, simulate
from datagen.reference import simulate_reference
from datagen.spec import DEFAULT_MAX_STEP

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper_er16k.toml"
# From t = 0 through the pitted ball's first pass of the load zone (about 61-69 ms).
SHORT_RECORD = {"duration": 0.1, "settle": 0.0}
CLI_DURATIONS = (1.0, 5.0)  # s: the CLI's cost per simulated second from their difference
TARGET_RATE = 150.0  # simulated s per wall-clock s per core, compound fault
TARGET_SPEEDUP = 1000.0  # over the anchor


def simulated_seconds(fs: float, duration: float, settle: float) -> float:
    """Model time integrated for a record (settling + record + FIR tail), s."""
    grid = SampleGrid.for_record(fs, duration, settle, DEFAULT_MAX_STEP)
    return grid.n_steps * grid.dt


def cli_command(duration: float, directory: Path) -> list[str]:
    """`datagen simulate` of the compound fault, `duration` s, its arguments after the tool."""
    command = ["simulate", "--config", str(CONFIG), "--fault", "compound"]
    command += ["--set", f"simulation.duration={duration}", "--overwrite"]
    return [*command, "--out", str(directory / f"run-{duration:g}.h5")]


def in_process_cli(argv: list[str]) -> None:
    """`datagen.cli.main(argv)` with its report line discarded; stops on failure."""
    with contextlib.redirect_stdout(io.StringIO()):
        if cli_main(argv) != 0:
            raise RuntimeError(f"datagen {shlex.join(argv)} failed")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="interleaved rounds")
    args = parser.parse_args()
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # inherited by the CLI runs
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

    with tempfile.TemporaryDirectory(prefix="bench-simulate-") as directory:
        calls = {}
        for d in CLI_DURATIONS:
            argv = cli_command(d, Path(directory))
            calls[("cli", d)] = partial(run, [tool("datagen"), *argv])
            calls[("cli in-process", d)] = partial(in_process_cli, argv)
        for fault, spec in runs(record).items():
            calls[("numba", fault)] = partial(simulate, spec)
        for fault, spec in runs(SHORT_RECORD).items():
            calls[("anchor", fault)] = partial(simulate_anchor, spec, SHORT_RECORD["duration"])
            calls[("reference", fault)] = partial(simulate_reference, spec)
        times = wall_times(args.repeats, calls)
    short, long = CLI_DURATIONS
    # The difference within each round (the two runs back to back), then its median: the
    # start-up varies between rounds by more than the 4 s of simulation cost.
    cli_cost = {
        way: statistics.median(
            (b - a) / (long - short)
            for a, b in zip(times.pop((way, short)), times.pop((way, long)), strict=True)
        )
        for way in ("cli", "cli in-process")
    }
    walls = {name: statistics.median(values) for name, values in times.items()}

    simulated = {"numba": simulated_seconds(fs, **record)}
    simulated["anchor"] = SHORT_RECORD["duration"]
    simulated["reference"] = simulated_seconds(fs, **SHORT_RECORD)
    rate = {key: simulated[key[0]] / wall for key, wall in walls.items()}

    print(
        "| fault | RK4 (numba), simulated s / s | anchor (solve_ivp RK45), simulated s / s "
        "| RK4 / anchor | reference (DOP853), simulated s / s | RK4 / reference |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for fault in specs:
        numba_rate, anchor, reference = (rate[(k, fault)] for k in ("numba", "anchor", "reference"))
        print(
            f"| {fault} | {numba_rate:.1f} | {anchor:.4f} | {numba_rate / anchor:,.0f}x "
            f"| {reference:.4f} | {numba_rate / reference:,.0f}x |"
        )
    compound, anchor = rate[("numba", "compound")], rate[("anchor", "compound")]
    cli_rate = 1.0 / cli_cost["cli in-process"]
    whole = 1.0 / cli_cost["cli"]
    print()
    print(
        f"CLI path (`datagen simulate --fault compound`, from a {CLI_DURATIONS[1]:g} s and a "
        f"{CLI_DURATIONS[0]:g} s record): {cli_rate:.1f} simulated s / s "
        f"({cli_cost['cli in-process'] * 1e3:.1f} ms per simulated s), {cli_rate / anchor:,.0f}x "
        f"the anchor, run in-process (`datagen.cli.main`); as whole processes {whole:.1f} "
        f"simulated s / s ({cli_cost['cli'] * 1e3:.1f} ms per simulated s), "
        f"{whole / anchor:,.0f}x; in-process `simulate()` {compound:.1f} simulated s / s, "
        f"{compound / anchor:,.0f}x; the anchor {1 / anchor:.2f} s per simulated s."
    )
    print(
        f"Targets: >= {TARGET_RATE:g} simulated s / s per core on the compound fault "
        f"(`simulate()` {compound:.1f}, CLI {cli_rate:.1f}: "
        f"{'met' if min(compound, cli_rate) >= TARGET_RATE else 'NOT met'}); >= "
        f"{TARGET_SPEEDUP:g}x the anchor (CLI {cli_rate / anchor:,.0f}x, "
        f"{'met' if cli_rate / anchor >= TARGET_SPEEDUP else 'NOT met'})."
    )
    print(
        f"Machine: {cpu_model()}, {os.cpu_count()} cores (run pinned to 1 core, "
        f"{numba.get_num_threads()} numba thread); Python {platform.python_version()}, "
        f"numba {numba.__version__}."
    )
    print(
        f"Case: {CONFIG.name}, fs = {fs:g} Hz, internal step <= {DEFAULT_MAX_STEP:g} s; RK4 "
        f"record {record['duration']:g} s after {record['settle']:g} s settling, anchor and "
        f"reference records {SHORT_RECORD['duration']:g} s from t = 0; medians of "
        f"{args.repeats} rounds, each running every case once (interleaved)."
    )
    print(f"Command: python {shlex.join(sys.argv)}")


if __name__ == "__main__":
    main()
