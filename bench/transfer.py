"""Sim-to-real transfer on real bearing data, every method: one config and one command line for
every target.

    python bench/transfer.py [--cwru DIR] [--mfpt DIR] [--pu MANIFEST.csv]
        [--config configs/generic.toml] [--grades data/cwru_smith_randall_2015.csv]
        [--work DIR] [--samples N] [--methods none,adabn,coral,mmd,dann] [--finetune 1,5,10]
        [--model resnet1d] [--input order] [--window 10rev] [--epochs 8] [--patience 5]
        [--lr 1e-3] [--lr-schedule constant|cosine] [--band LOW,HIGH] [--seeds 0,1,2]
        [--threads 1] [--label-recordings fewest|spread] [--finetune-source-weight W]
        [--label-seed S] [--figures docs/figures | --no-figures] [--set KEY=VALUE ...]
        [--members 3] [--input-option KEY=JSON ...] [--sources DIR]
        [--evidence-false-alarm 0.01] [--decision network|lines] [--speed stated|recording]
        [--sample-seconds S]

`--members` (default: `diagnosis transfer`'s, 3) is each run's seed ensemble; the cross-seed
"ensemble" rows below are made only for runs of one member (an ensemble of ensembles is
refused). `--sources DIR` reuses the simulated sources of an earlier `--work`, so that two
runs differ in the training options only. `--decision lines` (`diagnosis transfer --decision`)
gives each trained method two rows from the same runs: "<method> lines", its report under the
lines decision, and "<method>", the network's decision (the run's `network_report`).

Targets, each optional, at least one: `--cwru DIR` (the CWRU 12 kHz drive-end .mat files),
`--mfpt DIR` (the MFPT .mat files), `--pu MANIFEST.csv` (Paderborn recordings listed in a
manifest). The training options default to `diagnosis transfer`'s (the `TrainConfig` recipe).
`--window` takes points (4096), seconds (0.34s) or shaft revolutions (10rev), so that one value
serves rigs sampled at 12 to 64 kHz; it is sized once per target, against the imported real
file (`diagnosis.training.resolve_windows`: its rate and median speed), so that every seed's
model reads windows of the same points and the seeds' models can be averaged.

1. imports each target (`diagnosis import cwru DIR`, `diagnosis import mfpt DIR`, `diagnosis
   import manifest MANIFEST.csv`) and resolves the CWRU grade table `--grades` against the
   imported file (`diagnosis.groups`; default: Smith & Randall's grades, data/README.md);
2. for each of `--seeds` and each target, generates the simulated source matched to it with the
   same command for every target, `datagen generate --config CONFIG --match REAL.h5 --samples
   N --seed S` (plus the `--set` options), and trains with that seed: the spread between seeds
   is the run-to-run uncertainty of every figure;
3. runs `diagnosis transfer` (the Python API, `diagnosis.transfer.transfer`) of every method
   and of finetune with each K of `--finetune` on every target, with the same training options;
   no real label is read for training except finetune's K labelled windows per class; the
   method `envelope` (`diagnosis envelope`, not trained, once per target) is scored on the
   same test windows, with its analytic thresholds or, in the healthy-baseline mode, the
   thresholds of the source's healthy segments;
4. prints per target and method the balanced accuracy, each class's recall (healthy recall =
   1 - the healthy false-alarm rate), then the accuracy, on the target's test windows, and the
   balanced accuracy and healthy recall per test recording (the mean probability of its
   windows); and for
   CWRU the accuracy per grade group (the groups of `--grades`: Y1, Y (= Y1 + Y2), Y2, P1, P
   (= P1 + P2), P2, N1, healthy). Each cell is the mean over the seeds with the min-max range
   in brackets; the balanced accuracy, the accuracy and the Y and P accuracies are also given
   per seed. With two or more seeds, a row "<method> ensemble" scores the average of the
   seeds' models (`diagnosis ensemble`; for finetune only with `--label-seed`, which gives
   every seed's run the same labelled and test windows);
5. copies the first seed's confusion matrix and embedding plot of each run into `--figures`:
   `transfer_<method>_confusion.png` / `transfer_<method>_embedding.png` for CWRU (finetune:
   `transfer_finetune<K>_...`), `transfer_<target>_<method>_...` for the others (`mfpt`, `pu`).

`--healthy-baseline` generates each source in the healthy-baseline mode (`datagen generate
--background REAL.h5`: the target's own healthy recordings as the healthy class and under every
simulated fault; its default choice of recordings, the rest held out); `diagnosis transfer`
keeps the used segments out of the test windows, and targets without healthy recordings (MFPT)
are skipped. A manifest target with a `condition` column (Paderborn) is also scored by
operating condition ("condition 1", ...), and in that mode by "background conditions" (those of
the used healthy recordings) and "other conditions".

Big files (imports, simulated sets, run directories) go to `--work` (default: a temporary
directory, removed at the end); nothing generated is written into the repository except the
figures. Prints markdown tables, the machine and the command. A benchmark, not a test.
"""

import argparse
import csv
import json
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from common import print_torch_provenance, run, tool  # bench/common.py, beside this script

from datagen.baseline import SPEEDS, baseline_samples
from datagen.io import read_dataset
from diagnosis.checkpoint import load_checkpoint, save_checkpoint
from diagnosis.config import TrainConfig
from diagnosis.data import WindowDataset, read_metadata
from diagnosis.decisions import DECISIONS
from diagnosis.envelope import ENVELOPE, envelope_model
from diagnosis.groups import GroupTable, read_groups, recording_groups
from diagnosis.importers import manifest_table
from diagnosis.metrics import DEFAULT_BANDS, HEALTHY, dataset_report
from diagnosis.speeds import SPEED_MODES
from diagnosis.training import resolve_windows, window_text
from diagnosis.transfer import (
    FINETUNE_SOURCE_WEIGHT,
    TransferConfig,
    background_samples,
    transfer,
)

ROOT = Path(__file__).resolve().parents[1]
GENERIC_CONFIG = ROOT / "configs" / "generic.toml"
GRADES = ROOT / "data" / "cwru_smith_randall_2015.csv"
UNSUPERVISED = ("none", "adabn", "coral", "mmd", "dann")
CLASSES = (HEALTHY, "inner", "outer", "ball")
PER_SEED_GROUPS = ("Y", "P")
"""The grade groups whose accuracy is also given per seed: the issue's targets."""
DEFAULTS = TrainConfig()


@dataclass(frozen=True)
class Target:
    """A real data set: its name in the tables, the `diagnosis import` source and its input,
    the imported file, the group table of its recordings (or None) and the prefix of its
    figures."""

    name: str
    importer: str
    source: Path
    real: Path
    groups: GroupTable | None
    prefix: str
    windows: dict
    """`resolve_windows`' record of `--window` on the real file: window_points, fs, rpm."""


@dataclass(frozen=True)
class Run:
    """One scored model: its report on the target's test windows, seconds, run directory."""

    report: dict
    seconds: float
    run_dir: Path | None
    """None for a `none` row read from an adabn run's source-only report (no model file)."""
    test_samples: list[int]
    metrics: dict | None = None


def score(run_dir: Path, target: Target, test_samples: list[int]) -> dict:
    """The evaluation report of the run's model on `test_samples` of the target, by group."""
    trained = load_checkpoint(run_dir)
    dataset = WindowDataset(target.real, samples=np.asarray(test_samples), **trained.input_config)
    groups = None if target.groups is None else recording_groups(target.groups, target.real)
    proba = trained.predict_proba(dataset)
    return dataset_report(dataset, proba, trained.label_names, DEFAULT_BANDS, groups)


def spread(values) -> str:
    """Mean of the shares `values` (None: undefined, left out) in %, with their min-max range
    in brackets when there are several."""
    shares = [100 * value for value in values if value is not None]
    if not shares:
        return "-"
    text = f"{np.mean(shares):.1f}"
    return text + (f" ({min(shares):.1f}-{max(shares):.1f})" if len(shares) > 1 else "")


def per_seed(values) -> str:
    return " / ".join("-" if value is None else f"{100 * value:.1f}" for value in values)


def recall(report: dict, name: str) -> float | None:
    return report["per_class"].get(name, {}).get("recall")


def group_accuracy(report: dict, name: str) -> float | None:
    return (report["by_group"] or {}).get(name, {}).get("accuracy")


def training_config(args, seed: int, window: int | str | None = None) -> TrainConfig:
    """The training options of every run; window: in points (default: `--window` as given)."""
    return TrainConfig(
        model=args.model,
        input=args.input,
        window=args.window if window is None else window,
        epochs=args.epochs,
        patience=args.patience,
        seed=seed,
        lr=args.lr,
        lr_schedule=args.lr_schedule,
        band=args.band,
        input_options=dict(args.input_options) or None,
    )


def transfer_run(args, target: Target, method, source, out, seed, k=None) -> Run:
    config = TransferConfig(
        method=method,
        training=training_config(args, seed, target.windows["window_points"]),
        target_labels=k,
        label_recordings=args.label_recordings,
        finetune_source_weight=args.finetune_source_weight,
        finetune_steps=args.finetune_steps,
        label_seed=args.label_seed if method == "finetune" else None,
        members=args.members,
        evidence_false_alarm=args.evidence_false_alarm,
        decision=args.decision,
        speed=args.speed,
    )
    start = time.perf_counter()
    metrics = transfer(source, target.real, out, config, groups=target.groups)
    seconds = time.perf_counter() - start
    return Run(metrics["report"], seconds, out, metrics["test"]["samples"], metrics)


def decision_rows(args, stem: str, result: Run) -> list[tuple[str, Run]]:
    """(row stem, run) of a transfer run: the run itself, or under `--decision lines` its
    report as "<stem> lines" (no model file to average: not ensembled) and its network
    report as "<stem>" (the model's own decision, `diagnosis ensemble`-able)."""
    if args.decision == TransferConfig.decision or result.metrics is None:
        return [(stem, result)]
    other = Run(result.report, result.seconds, None, result.test_samples, result.metrics)
    network = replace(result, report=result.metrics["network_report"])
    return [(f"{stem} {args.decision}", other), (stem, network)]


def envelope_run(target: Target, source: Path, out: Path) -> Run:
    """The envelope analysis on the target's test windows: every sample but the healthy
    segments the source is built on (healthy-baseline mode), which set its thresholds."""
    start = time.perf_counter()
    background = background_samples(read_metadata(source), target.real)
    windows = target.windows
    model = envelope_model(
        target.real, window=windows["window_points"], rpm=windows["rpm"], training=windows
    )
    if background.size:
        model = model.with_background(model.dataset(target.real, samples=background))
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out, model)
    samples = read_dataset(target.real, load_signals=False).shape[0]
    test = np.setdiff1d(np.arange(samples), background).tolist()
    return Run(score(out, target, test), time.perf_counter() - start, out, test)


def _with_ensembles(rows: dict, targets: dict[str, Target], work: Path) -> dict:
    """`rows` with, after each run of several seeds that share their test windows (every method
    but finetune without `--label-seed`, whose labelled windows depend on the seed), a row
    "<method> ensemble": the average of the seeds' models (`diagnosis ensemble`) scored on
    those windows."""
    combined = {}
    for (name, stem), runs in rows.items():
        combined[(name, stem)] = runs
        samples = runs[0].test_samples
        if len(runs) < 2 or any(
            other.test_samples != samples or other.run_dir is None for other in runs
        ):
            continue
        out = work / f"run_{targets[name].prefix}_{stem}_ensemble"
        start = time.perf_counter()
        run(
            [tool("diagnosis"), "ensemble", *(r.run_dir for r in runs), "--out", out, "--overwrite"]
        )
        report = score(out, targets[name], samples)
        combined[(name, f"{stem} ensemble")] = [
            Run(report, time.perf_counter() - start, out, samples)
        ]
    return combined


def copy_figures(run_dir: Path, figures: Path, stem: str) -> None:
    from PIL import Image  # matplotlib's dependency

    figures.mkdir(parents=True, exist_ok=True)
    for kind in ("confusion", "embedding"):
        # the run's PNG (dpi 100) with its colours quantized to a 64-entry palette (smaller:
        # docs/performance.md)
        with Image.open(run_dir / f"{kind}.png") as image:
            palette = image.convert("RGB").quantize(64)
        palette.save(figures / f"transfer_{stem}_{kind}.png", optimize=True)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add = parser.add_argument
    add("--cwru", type=Path, metavar="DIR", help="CWRU 12 kHz drive-end .mat files")
    add("--mfpt", type=Path, metavar="DIR", help="MFPT .mat files")
    add("--pu", type=Path, metavar="MANIFEST.csv", help="Paderborn recordings (a manifest)")
    add(
        "--config",
        type=Path,
        default=GENERIC_CONFIG,
        help="generator config of every simulated source (default configs/generic.toml)",
    )
    add(
        "--grades",
        type=Path,
        default=GRADES,
        metavar="FILE.csv",
        help="group table of the CWRU recordings (default: the bundled Smith & Randall grades)",
    )
    add("--work", type=Path, help="work directory (default: a temporary one)")
    add("--samples", type=int, default=2000, help="simulated samples per target (default 2000)")
    add("--methods", default=",".join(UNSUPERVISED))
    add("--finetune", default="1,5,10", help="K values ('' for none)")
    add(
        "--label-recordings",
        default="fewest",
        help="finetune: labels from the fewest recordings or spread (diagnosis transfer)",
    )
    add(
        "--finetune-source-weight",
        type=float,
        default=FINETUNE_SOURCE_WEIGHT,
        help="finetune: weight of the source batches (diagnosis transfer)",
    )
    add(
        "--finetune-steps",
        type=int,
        default=TransferConfig.finetune_steps,
        help="finetune and selftrain: Adam steps of the fine-tuning (diagnosis transfer)",
    )
    add(
        "--label-seed",
        type=int,
        help="finetune: one seed for the labelled windows of every seed's run (default: each "
        "run's seed)",
    )
    add("--model", default=DEFAULTS.model, help=f"default {DEFAULTS.model}")
    add("--input", help="representation (default: the model's, as in diagnosis transfer)")
    add(
        "--window",
        default=str(DEFAULTS.window),
        help=f"window: points, seconds (0.34s) or revolutions (10rev); default {DEFAULTS.window}",
    )
    add("--epochs", type=int, default=DEFAULTS.epochs)
    add("--lr", type=float, default=DEFAULTS.lr)
    add("--lr-schedule", default=DEFAULTS.lr_schedule, help="constant or cosine")
    add("--patience", type=int, default=DEFAULTS.patience)
    add(
        "--band",
        type=lambda text: [float(value) for value in text.split(",")],
        help="LOW,HIGH Hz: band-pass before the envelope of the order input (default: none)",
    )
    add(
        "--input-option",
        action="append",
        default=[],
        dest="input_options",
        type=lambda text: (text.partition("=")[0], json.loads(text.partition("=")[2])),
        metavar="KEY=JSON",
        help="a further parameter of the input representation (diagnosis train --input-option)",
    )
    add(
        "--sources",
        type=Path,
        metavar="DIR",
        help="read each simulated source sim_<target>_<seed>.h5 from DIR (an earlier run's "
        "--work with the same --config, --samples and --set) instead of generating it",
    )
    add(
        "--members",
        type=int,
        default=TransferConfig.members,
        help="models per run, a seed ensemble (diagnosis transfer --members)",
    )
    add(
        "--evidence-false-alarm",
        type=float,
        default=TransferConfig.evidence_false_alarm,
        help="the false-alarm probability of the line check: selftrain's, --decision lines' "
        "(diagnosis transfer)",
    )
    add(
        "--decision",
        choices=DECISIONS,
        default=TransferConfig.decision,
        help="diagnosis transfer --decision; lines: each trained method's rows under both "
        "decisions, from the same runs",
    )
    add(
        "--speed",
        choices=SPEED_MODES,
        default=TransferConfig.speed,
        help="diagnosis transfer --speed: the target windows' shaft speed",
    )
    add("--seeds", default="0", help="comma-separated seeds of the simulated sets and training")
    add("--threads", type=int, default=1)
    add("--figures", type=Path, default=ROOT / "docs" / "figures")
    add("--no-figures", action="store_true")
    add("--set", action="append", default=[], dest="overrides", help="generator override")
    add(
        "--sample-seconds",
        type=float,
        help="the real samples' length, s (diagnosis import --length; default: the importers' "
        "1 s); for windows longer than 1 s, with --set simulation.duration=S",
    )
    add(
        "--healthy-baseline",
        action="store_true",
        help="healthy-baseline mode: generate each source with --background REAL.h5 (the "
        "target's own healthy recordings; targets without any are skipped)",
    )
    add(
        "--background-speed",
        choices=SPEEDS,
        default=SPEEDS[0],
        help="healthy-baseline mode: the samples' speed (datagen generate --background-speed)",
    )
    return parser


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if not (args.cwru or args.mfpt or args.pu):
        parser.error("give at least one target: --cwru DIR, --mfpt DIR or --pu MANIFEST.csv")
    if not args.config.is_file():
        parser.error(f"--config {args.config}: no such file")
    grades = None
    if args.cwru:
        try:
            grades = read_groups(args.grades)
        except (ValueError, FileNotFoundError) as error:
            parser.error(f"--grades: {error}")
    torch.set_num_threads(args.threads)

    temporary = None
    if args.work is None:
        temporary = tempfile.TemporaryDirectory(prefix="bench_transfer_")
        work = Path(temporary.name)
    else:
        work = args.work
        work.mkdir(parents=True, exist_ok=True)
    try:
        return _bench(args, work, grades)
    finally:
        if temporary is not None:
            temporary.cleanup()


def _targets(args, work: Path, grades: GroupTable | None) -> list[Target]:
    """The targets given, imported into `work`; the CWRU grades checked against its file."""
    given = [
        ("CWRU", "cwru", args.cwru, grades, "cwru"),
        ("MFPT", "mfpt", args.mfpt, None, "mfpt"),
        ("Paderborn", "manifest", args.pu, None, "pu"),
    ]
    targets = []
    for name, importer, source, groups, prefix in given:
        if source is None:
            continue
        real = work / f"{prefix}.h5"
        length = [] if args.sample_seconds is None else ["--length", str(args.sample_seconds)]
        if length:  # seconds -> points at the rig's rate, read from a first import
            run([tool("diagnosis"), "import", importer, source, "--out", real, "--overwrite"])
            length[1] = str(round(args.sample_seconds * read_metadata(real).fs))
        run([tool("diagnosis"), "import", importer, source, "--out", real, "--overwrite", *length])
        if groups is not None:
            recording_groups(groups, real)  # an unknown recording stops here, not mid-run
        _, windows = resolve_windows(training_config(args, 0), real)
        targets.append(Target(name, importer, source, real, groups, prefix, windows))
    return targets


def _has_healthy(target: Target) -> bool:
    """Whether the target's file has healthy samples (the healthy-baseline mode needs them)."""
    data = read_dataset(target.real, load_signals=False)
    if HEALTHY in data.label_names and np.any(data.labels == data.label_names.index(HEALTHY)):
        return True
    print(f"{target.name}: no healthy recordings, skipped in the healthy-baseline mode")
    return False


def _condition_groups(target: Target, source: Path, work: Path) -> GroupTable | None:
    """A group table of the manifest's recordings by its `condition` column ("condition 1",
    ...: the operating conditions in order of appearance); in the healthy-baseline mode also
    "background conditions" and "other conditions": whether a healthy recording of that
    condition is in the source's background. None where the manifest has no such column."""
    rows = manifest_table(target.source)  # as `diagnosis import manifest` reads it
    if "condition" not in rows[0] or "recording" not in rows[0]:
        return None
    conditions = list(dict.fromkeys(row["condition"] for row in rows))
    record = baseline_samples(read_dataset(source, load_signals=False).attrs)
    used = set() if record is None else set(record["recordings"])
    background = {row["condition"] for row in rows if row["recording"] in used}
    path = work / f"{target.prefix}_conditions.csv"
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["recording", "group", "condition"])
        for row in rows:
            groups = [f"condition {conditions.index(row['condition']) + 1}"]
            if record is not None:
                side = "background" if row["condition"] in background else "other"
                groups.append(f"{side} conditions")
            writer.writerow([row["recording"], "|".join(groups), row["condition"]])
    return read_groups(path)


def _bench(args, work: Path, grades: GroupTable | None) -> int:
    seeds = [int(seed) for seed in args.seeds.split(",")]
    targets = _targets(args, work, grades)
    jobs = [(m, None) for m in args.methods.split(",") if m]
    jobs += [("finetune", int(k)) for k in args.finetune.split(",") if k]
    sets_options = [part for override in args.overrides for part in ("--set", override)]
    rows = {}  # (target name, stem) -> [Run per seed]
    if args.healthy_baseline:
        targets = [target for target in targets if _has_healthy(target)]
    for seed in seeds:
        figures = not args.no_figures and seed == seeds[0]
        for position, target in enumerate(targets):
            name = f"sim_{target.prefix}_{seed}.h5"
            if args.sources is not None:
                source = args.sources / name
                if not source.is_file():
                    sys.exit(f"--sources {args.sources}: no {name}")
            else:
                source = work / name
                background = (
                    ["--background", target.real, "--background-speed", args.background_speed]
                    if args.healthy_baseline
                    else []
                )
                run(
                    [tool("datagen"), "generate", "--config", args.config, "--match"]
                    + [target.real, "--samples", args.samples, "--seed", seed, "--out", source]
                    + ["--overwrite", *sets_options, *background]
                )
            if target.importer == "manifest" and target.groups is None:
                target = replace(target, groups=_condition_groups(target, source, work))
                targets[position] = target
            for method, k in jobs:
                stem = method if k is None else f"{method}{k}"
                if stem == "none" and ("adabn", None) in jobs:
                    continue  # the adabn run's source-only model is the none model
                out = work / f"run_{target.prefix}_{stem}_{seed}"
                if method == ENVELOPE:  # not trained: one run per target
                    if seed == seeds[0]:
                        rows[target.name, stem] = [envelope_run(target, source, out)]
                    continue
                result = transfer_run(args, target, method, source, out, seed, k)
                if stem == "adabn" and ("none", None) in jobs:
                    report = result.metrics["source_only_report"]
                    none = Run(report, result.seconds, None, result.test_samples)
                    suffix = "" if args.decision == TransferConfig.decision else f" {args.decision}"
                    rows.setdefault((target.name, "none" + suffix), []).append(none)
                for row, scored in decision_rows(args, stem, result):
                    rows.setdefault((target.name, row), []).append(scored)
                if figures:
                    prefix = "" if target.name == "CWRU" else f"{target.prefix}_"
                    copy_figures(out, args.figures, prefix + stem)
    if len(seeds) > 1 and args.members == 1:  # an ensemble of ensembles is refused
        rows = _with_ensembles(rows, {target.name: target for target in targets}, work)
    _print_tables(args, rows, targets)
    print_torch_provenance("bench/transfer.py", args.threads)
    return 0


def _print_tables(args, rows: dict, targets: list[Target]) -> None:
    drawn = "each run's seed" if args.label_seed is None else f"seed {args.label_seed}"
    training = training_config(args, 0)
    print()
    print(
        f"Sim-to-real, % of the target's test windows ({training.model}, input "
        f"{training.input}, {training.epochs} epochs; "
        + "; ".join(f"{t.name}: {window_text(t.windows)}" for t in targets)
        + "; source: "
        f"{args.samples} samples of `datagen generate --config {args.config.name} --match` per "
        f"target and seed; mean over seeds {args.seeds}, min-max in brackets; finetune "
        f"labels: {args.label_recordings} recordings, drawn with {drawn}, source weight "
        f"{args.finetune_source_weight:g}). Healthy recall = 1 - the healthy false-alarm rate; "
        "per recording: one decision per test recording, the mean probability of its windows."
    )
    print()
    head = ["target", "method", "balanced accuracy", *(f"recall {c}" for c in CLASSES)]
    head += ["accuracy", "balanced, per recording", f"recall {HEALTHY}, per recording"]
    head += ["balanced, per seed", "accuracy, per seed", "s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * 2 + "---:|" * (len(head) - 2))
    for (name, stem), runs in rows.items():
        reports = [r.report for r in runs]
        cells = [name, stem, spread(r["balanced_accuracy"] for r in reports)]
        cells += [spread(recall(r, name) for r in reports) for name in CLASSES]
        cells.append(spread(r["accuracy"] for r in reports))
        cells.append(spread(r["recordings"]["balanced_accuracy"] for r in reports))
        cells.append(spread(recall(r["recordings"], HEALTHY) for r in reports))
        cells.append(per_seed(r["balanced_accuracy"] for r in reports))
        cells.append(per_seed(r["accuracy"] for r in reports))
        cells.append(f"{np.mean([r.seconds for r in runs]):.0f}")
        print("| " + " | ".join(cells) + " |")

    for target in targets:
        if target.groups is None:
            continue
        graded = {stem: runs for (name, stem), runs in rows.items() if name == target.name}
        groups = list(next(iter(graded.values()))[0].report["by_group"])
        print()
        print(
            f"{target.name}: accuracy by group of {target.groups.path.name}, % of the test "
            "windows; mean over seeds, min-max in brackets"
        )
        print()
        shown = [name for name in PER_SEED_GROUPS if name in groups]
        head = ["method", *groups, *(f"{name}, per seed" for name in shown)]
        print("| " + " | ".join(head) + " |")
        print("|---|" + "---:|" * (len(head) - 1))
        for stem, runs in graded.items():
            reports = [r.report for r in runs]
            cells = [stem, *(spread(group_accuracy(r, g) for r in reports) for g in groups)]
            cells += [per_seed(group_accuracy(r, name) for r in reports) for name in shown]
            print("| " + " | ".join(cells) + " |")
        first = next(iter(graded.values()))[0].report["by_group"]
        print()
        print(
            "windows per group (first run): "
            + ", ".join(f"{name} {entry['windows']}" for name, entry in first.items())
            + "; finetune rows: the test windows left after its labelled recordings are held out"
        )


if __name__ == "__main__":
    sys.exit(main())
