"""How close the simulation comes to real machines, class by class: `datagen compare` on every
development rig at several simulated seeds, as the table docs/experiments.md logs per variant.

    python bench/signatures.py --rig NAME=REAL.h5 [--rig NAME=REAL.h5 ...]
        [--config generic] [--samples 300] [--seeds 0,1] [--set KEY=VALUE ...]
        [--work DIR] [--variant NAME]

Each `--rig` is an imported real file (`diagnosis import cwru | mfpt | manifest`). For every
rig and seed it runs the one recipe, `datagen generate --config CONFIG --match REAL.h5
--samples N --seed S` plus the `--set` options, then `datagen compare SIM REAL --out DIR`, and
prints one markdown row per rig and class:

- inside: the features whose simulated median lies in the real class's 5-95 % range, of how
  many (mean over the seeds, min-max);
- distance / bound: the energy distance over the bootstrap bound of the real recordings (a
  class with one recording has no bound: the distance itself, marked);
- kurtosis: the simulated median against the real range;
- the three features farthest outside (`datagen compare`'s ranking), of the first seed;

then the totals the physics issue's acceptance reads: the pairs with at least 22 features
inside and with distance <= 2 x bound (<= 2 where there is no bound). Big files go to `--work`
(default: a temporary directory, removed at the end). A benchmark, not a test.
"""

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from common import cpu_model, tool  # bench/common.py, beside this script

INSIDE_TARGET = 22
DISTANCE_TARGET = 2.0


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rig", action="append", required=True, metavar="NAME=REAL.h5")
    parser.add_argument("--config", default="generic")
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--work", type=Path)
    parser.add_argument("--variant", default="default")
    return parser.parse_args(argv)


def run(command: list) -> None:
    """Run a command line, echoing it to stderr, its output dropped; stop on failure."""
    command = [str(part) for part in command]
    print("$ " + shlex.join(command), file=sys.stderr, flush=True)
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)


def reports(args, work: Path) -> dict:
    """{rig: [compare.json of each seed]}."""
    out = {}
    for spec in args.rig:
        name, _, real = spec.partition("=")
        out[name] = []
        for seed in (int(s) for s in args.seeds.split(",")):
            sim = work / f"{args.variant}_{name}_{seed}.h5"
            folder = work / f"{args.variant}_{name}_{seed}_compare"
            generate = [tool("datagen"), "generate", "--config", args.config, "--match", real]
            generate += ["--samples", args.samples, "--seed", seed, "--out", sim, "--overwrite"]
            for item in args.set:
                generate += ["--set", item]
            run(generate)
            run([tool("datagen"), "compare", sim, real, "--out", folder, "--overwrite"])
            out[name].append(json.loads((folder / "compare.json").read_text()))
    return out


def spread(values) -> str:
    values = np.asarray(values, dtype=float)
    if values.size == 1:
        return f"{values[0]:.3g}"
    return f"{values.mean():.3g} ({values.min():.3g}-{values.max():.3g})"


def ratio(row: dict) -> tuple[float, bool]:
    """(distance / bound, whether there is a bound): the distance alone without one."""
    if row["interval"] is None:
        return row["distance"], False
    return row["distance"] / row["interval"][1], True


def table(results: dict) -> list[str]:
    lines = [
        "| rig | class | inside (of 28) | distance / bound | sim kurtosis (real range) | "
        "farthest outside (first seed) |",
        "|---|---|---|---|---|---|",
    ]
    met_inside = met_distance = pairs = 0
    for rig, seeds in results.items():
        for name in seeds[0]["classes"]:
            rows = [report["classes"][name] for report in seeds]
            inside = [row["inside"] for row in rows]
            ratios = [ratio(row) for row in rows]
            bounded = ratios[0][1]
            kurtosis = [row["features"]["kurtosis"]["sim_median"] for row in rows]
            real = rows[0]["features"]["kurtosis"]
            farthest = ", ".join(
                f"{feature} ({rows[0]['features'][feature]['excess']:.2g})"
                for feature in rows[0]["outside"][:3]
            )
            pairs += 1
            met_inside += np.mean(inside) >= INSIDE_TARGET
            met_distance += np.mean([r for r, _ in ratios]) <= DISTANCE_TARGET
            lines.append(
                f"| {rig} | {name} | {spread(inside)} | "
                f"{spread([r for r, _ in ratios])}{'' if bounded else ' (no bound)'} | "
                f"{spread(kurtosis)} ({real['real_low']:.3g}-{real['real_high']:.3g}) | "
                f"{farthest or 'none'} |"
            )
    lines.append("")
    lines.append(
        f"pairs with >= {INSIDE_TARGET} features inside: {met_inside} of {pairs}; with "
        f"distance <= {DISTANCE_TARGET:g} x bound: {met_distance} of {pairs}"
    )
    return lines


def main(argv=None) -> int:
    args = parse_args(argv)
    with tempfile.TemporaryDirectory() as temporary:
        work = args.work or Path(temporary)
        work.mkdir(parents=True, exist_ok=True)
        results = reports(args, work)
    print(f"machine: {cpu_model()}")
    print("command: " + shlex.join(["python", "bench/signatures.py", *sys.argv[1:]]))
    print(f"variant: {args.variant}; seeds {args.seeds}; {args.samples} samples per set\n")
    print("\n".join(table(results)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
