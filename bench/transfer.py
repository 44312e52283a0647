"""Sim-to-real transfer on the CWRU 12 kHz drive-end data and the MFPT data, every method.

    python bench/transfer.py [--cwru DIR] [--mfpt DIR] [--work DIR] [--samples N]
        [--methods none,adabn,coral,mmd,dann] [--finetune 1,5,10] [--model resnet1d]
        [--input order] [--window 4096] [--epochs 8] [--patience 5]
        [--lr-schedule constant|cosine] [--band LOW,HIGH] [--seeds 0,1,2] [--threads 1]
        [--label-recordings fewest|spread] [--finetune-source-weight W] [--label-seed S]
        [--figures docs/figures] [--set KEY=VALUE ...]

1. imports the real sets (`diagnosis import cwru DIR`, `diagnosis import mfpt DIR`);
2. for each of `--seeds`, generates the simulated source sets matched to them with that seed
   (`datagen generate --config configs/cwru_6205.toml --match cwru.h5 --seed S`, `datagen
   generate --config configs/mfpt_nice.toml --match mfpt.h5 --seed S`; `--set` options go to
   the CWRU one) and trains with that seed: the spread between seeds is the run-to-run
   uncertainty of every figure (about +/- 5 points on CWRU);
3. runs `diagnosis transfer` (the Python API, `diagnosis.transfer.transfer`) for every method
   on CWRU (finetune with K = 1, 5, 10 labelled windows per class) and `none` on MFPT; no real
   label is read for training except the finetune's K per class;
4. scores each adapted model per window on the target's test windows and groups them by the
   conditions `diagnosis import` stores per sample: all recordings; the 25 recordings where
   envelope analysis shows the labelled fault ("visible": healthy, every inner-race file,
   every outer-race file but OR014@6; the issue's measurement); the ball recordings, also by
   pit size (B007, B014, B021); the OR014@6 recordings (outer, `fault_size_in` 0.014,
   `clock` 6); the 0 hp files and the 1-3 hp files (`load_hp`); and every class's recall;
   each cell is the mean over the seeds, the `all` column also each seed's value; with two
   or more seeds, a row "<method> ensemble" scores the average of the seeds' models
   (`diagnosis ensemble`; for finetune only with `--label-seed`, which gives every seed's
   run the same labelled and test windows);
5. copies the first seed's confusion matrix and embedding plot of each run into `--figures` as
   `transfer_<method>_confusion.png` / `transfer_<method>_embedding.png` (finetune:
   `transfer_finetune<K>_...`; MFPT: `transfer_mfpt_none_...`).

Big files (imports, simulated sets, run directories) go to `--work` (default: a temporary
directory, removed at the end); nothing generated is written into the repository except the
figures. Prints a markdown table, the machine and the command. A benchmark, not a test.
"""

import argparse
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from common import print_torch_provenance, run, tool  # bench/common.py, beside this script

from datagen.io import read_dataset
from diagnosis.checkpoint import load_checkpoint
from diagnosis.data import WindowDataset
from diagnosis.evaluation import predict_proba
from diagnosis.training import TrainConfig
from diagnosis.transfer import FINETUNE_SOURCE_WEIGHT, TransferConfig, transfer

ROOT = Path(__file__).resolve().parents[1]
CWRU_CONFIG = ROOT / "configs" / "cwru_6205.toml"
MFPT_CONFIG = ROOT / "configs" / "mfpt_nice.toml"
UNSUPERVISED = ("none", "adabn", "coral", "mmd", "dann")


@dataclass
class Scores:
    """Accuracy per window of a run on its target test windows, grouped."""

    groups: dict  # group name -> (correct, windows)
    recall: dict  # class name -> (correct, windows)


def score(run_dir: Path, target: Path, test_samples: list[int], groups: dict) -> Scores:
    """Per-window predictions of the run's model on `test_samples` of `target`, grouped by
    `groups` (name -> function(conditions of the windows, labels names) -> bool mask)."""
    trained = load_checkpoint(run_dir)
    dataset = WindowDataset(target, samples=np.asarray(test_samples), **trained.input_config)
    proba = predict_proba(trained, dataset)
    predicted = np.array(trained.label_names)[proba.argmax(axis=1)]
    truth = np.array(dataset.label_names)[dataset.labels]
    correct = predicted == truth
    conditions = {
        name: values[0][dataset.samples]
        for name, values in read_dataset(target, load_signals=False).conditions.items()
    }
    grouped = {}
    for name, select in groups.items():
        mask = select(conditions, truth)
        grouped[name] = (int(correct[mask].sum()), int(mask.sum()))
    recall = {
        name: (int(correct[truth == name].sum()), int((truth == name).sum()))
        for name in dict.fromkeys(truth)
    }
    return Scores(grouped, recall)


def _or014_at_6(c, y):
    return (y == "outer") & np.isclose(c["fault_size_in"], 0.014) & np.isclose(c["clock"], 6.0)


def _ball_of_size(inches: float):
    return lambda c, y: (y == "ball") & np.isclose(c["fault_size_in"], inches)


CWRU_GROUPS = {
    "all": lambda c, y: np.ones(y.size, bool),
    "visible": lambda c, y: (y != "ball") & ~_or014_at_6(c, y),
    "ball": lambda c, y: y == "ball",
    "B007": _ball_of_size(0.007),
    "B014": _ball_of_size(0.014),
    "B021": _ball_of_size(0.021),
    "OR014@6": _or014_at_6,
    "0 hp": lambda c, y: c["load_hp"] == 0,
    "1-3 hp": lambda c, y: c["load_hp"] > 0,
}
MFPT_GROUPS = {"all": lambda c, y: np.ones(y.size, bool)}


def percent(pairs) -> str:
    """Mean over the seeds of the accuracy (correct, windows) of each, in %."""
    shares = [100 * correct / total for correct, total in pairs if total]
    return f"{np.mean(shares):.1f}" if shares else "-"


def transfer_run(args, method, source, target, out, seed, k=None, window=None) -> dict:
    training = TrainConfig(
        model=args.model,
        input=args.input,
        window=window or args.window,
        epochs=args.epochs,
        patience=args.patience,
        seed=seed,
        lr=args.lr,
        lr_schedule=args.lr_schedule,
        band=args.band,
    )
    config = TransferConfig(
        method=method,
        training=training,
        target_labels=k,
        label_recordings=args.label_recordings,
        finetune_source_weight=args.finetune_source_weight,
        label_seed=args.label_seed if method == "finetune" else None,
    )
    start = time.perf_counter()
    metrics = transfer(source, target, out, config)
    metrics["seconds"] = time.perf_counter() - start
    return metrics


def _with_ensembles(rows: dict, work: Path, targets: dict) -> dict:
    """`rows` with, after each run of several seeds that share their test windows (every method
    but finetune without `--label-seed`, whose labelled windows depend on the seed), a row
    "<method> ensemble": the average of the seeds' models (`diagnosis ensemble`) scored on
    those windows."""
    combined = {}
    for (target, stem), runs in rows.items():
        combined[(target, stem)] = runs
        samples = [metrics["test"]["samples"] for _, metrics, _ in runs]
        if any(other != samples[0] for other in samples):
            continue
        out = work / f"run_{target.lower()}_{stem}_ensemble"
        start = time.perf_counter()
        run([tool("diagnosis"), "ensemble", *(run_dir for *_, run_dir in runs), "--out", out])
        real, groups = targets[target]
        scores = score(out, real, samples[0], groups)
        metrics = {"seconds": time.perf_counter() - start}
        combined[(target, f"{stem} ensemble")] = [(scores, metrics, out)]
    return combined


def copy_figures(run_dir: Path, figures: Path, stem: str) -> None:
    from PIL import Image  # matplotlib's dependency

    figures.mkdir(parents=True, exist_ok=True)
    for kind in ("confusion", "embedding"):
        # the run's PNG (dpi 100) with its colours quantized to a 64-entry palette: ~4x smaller
        with Image.open(run_dir / f"{kind}.png") as image:
            palette = image.convert("RGB").quantize(64)
        palette.save(figures / f"transfer_{stem}_{kind}.png", optimize=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cwru", type=Path, default=ROOT.parent / "shared/realdata/cwru")
    parser.add_argument("--mfpt", type=Path, default=ROOT.parent / "shared/realdata/mfpt")
    parser.add_argument("--work", type=Path, help="work directory (default: a temporary one)")
    parser.add_argument("--samples", type=int, default=2000, help="simulated CWRU samples")
    parser.add_argument("--mfpt-samples", type=int, default=400, help="simulated MFPT samples")
    parser.add_argument("--methods", default=",".join(UNSUPERVISED))
    parser.add_argument("--finetune", default="1,5,10", help="K values ('' for none)")
    parser.add_argument(
        "--label-recordings",
        default="fewest",
        help="finetune: labels from the fewest recordings or spread (diagnosis transfer)",
    )
    parser.add_argument(
        "--finetune-source-weight",
        type=float,
        default=FINETUNE_SOURCE_WEIGHT,
        help="finetune: weight of the source batches (diagnosis transfer)",
    )
    parser.add_argument(
        "--label-seed",
        type=int,
        help="finetune: one seed for the labelled windows of every seed's run (default: each "
        "run's seed)",
    )
    parser.add_argument("--model", default="resnet1d")
    parser.add_argument("--input", default="order")
    parser.add_argument("--window", type=int, default=4096, help="CWRU window, points")
    parser.add_argument(
        "--mfpt-window", type=int, default=16384, help="MFPT window at 48828 Hz, points"
    )
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--lr-schedule", default="constant", help="constant or cosine")
    parser.add_argument("--patience", type=int, default=5)
    parser.add_argument(
        "--band",
        type=lambda text: [float(value) for value in text.split(",")],
        help="LOW,HIGH Hz: band-pass before the envelope of the order input (default: none)",
    )
    parser.add_argument(
        "--seeds", default="0", help="comma-separated seeds of the simulated sets and training"
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--no-mfpt", action="store_true")
    parser.add_argument("--config", type=Path, default=CWRU_CONFIG)
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    temporary = None
    if args.work is None:
        temporary = tempfile.TemporaryDirectory(prefix="bench_transfer_")
        work = Path(temporary.name)
    else:
        work = args.work
        work.mkdir(parents=True, exist_ok=True)
    try:
        return _bench(args, work)
    finally:
        if temporary is not None:
            temporary.cleanup()


def _bench(args, work: Path) -> int:
    seeds = [int(seed) for seed in args.seeds.split(",")]
    cwru, mfpt = work / "cwru.h5", work / "mfpt.h5"
    real_sets = [(args.cwru, "cwru", cwru, args.config, args.samples, args.overrides)]
    if not args.no_mfpt:
        real_sets.append((args.mfpt, "mfpt", mfpt, MFPT_CONFIG, args.mfpt_samples, []))
    for directory, kind, real, *_ in real_sets:
        run([tool("diagnosis"), "import", kind, directory, "--out", real])

    jobs = [(m, None) for m in args.methods.split(",") if m]
    jobs += [("finetune", int(k)) for k in args.finetune.split(",") if k]
    rows = {}  # (target, stem) -> [(scores, metrics) per seed]
    for seed in seeds:
        for _, kind, real, config, samples, overrides in real_sets:
            sets_options = [part for o in overrides for part in ("--set", o)]
            run(
                [tool("datagen"), "generate", "--config", config, "--match", real]
                + ["--samples", samples, "--seed", seed]
                + ["--out", work / f"sim_{kind}_{seed}.h5", *sets_options]
            )
        figures = not args.no_figures and seed == seeds[0]
        for method, k in jobs:
            stem = method if k is None else f"{method}{k}"
            out = work / f"run_{stem}_{seed}"
            metrics = transfer_run(args, method, work / f"sim_cwru_{seed}.h5", cwru, out, seed, k)
            scores = score(out, cwru, metrics["test"]["samples"], CWRU_GROUPS)
            rows.setdefault(("CWRU", stem), []).append((scores, metrics, out))
            if figures:
                copy_figures(out, args.figures, stem)
        if not args.no_mfpt:
            out = work / f"run_mfpt_none_{seed}"
            source = work / f"sim_mfpt_{seed}.h5"
            metrics = transfer_run(args, "none", source, mfpt, out, seed, window=args.mfpt_window)
            scores = score(out, mfpt, metrics["test"]["samples"], MFPT_GROUPS)
            rows.setdefault(("MFPT", "none"), []).append((scores, metrics, out))
            if figures:
                copy_figures(out, args.figures, "mfpt_none")
    if len(seeds) > 1:
        rows = _with_ensembles(
            rows, work, {"CWRU": (cwru, CWRU_GROUPS), "MFPT": (mfpt, MFPT_GROUPS)}
        )

    classes = ["healthy", "inner", "outer", "ball"]
    drawn = "each run's seed" if args.label_seed is None else f"seed {args.label_seed}"
    print()
    print(
        f"Sim-to-real accuracy, % of windows ({args.model}, input {args.input}, window "
        f"{args.window} (MFPT {args.mfpt_window}), {args.epochs} epochs; source: "
        f"{args.samples} simulated CWRU samples, {args.mfpt_samples} MFPT; mean over seeds "
        f"{args.seeds}; finetune labels: {args.label_recordings} recordings, drawn with "
        f"{drawn}, source weight {args.finetune_source_weight:g})"
    )
    print()
    head = ["target", "method", *CWRU_GROUPS, *(f"recall {c}" for c in classes)]
    head += ["all, per seed", "s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * 2 + "---:|" * (len(head) - 2))
    for (target, stem), runs in rows.items():
        cells = [target, stem]
        cells += [percent([s.groups.get(g, (0, 0)) for s, *_ in runs]) for g in CWRU_GROUPS]
        cells += [percent([s.recall.get(c, (0, 0)) for s, *_ in runs]) for c in classes]
        cells.append(" / ".join(percent([s.groups["all"]]) for s, *_ in runs))
        cells.append(f"{np.mean([m['seconds'] for _, m, _ in runs]):.0f}")
        print("| " + " | ".join(cells) + " |")
    print()
    first = next(iter(rows.values()))[0][0]
    print(
        "windows per group (CWRU): "
        + ", ".join(f"{g} {first.groups[g][1]}" for g in CWRU_GROUPS)
        + "; finetune rows: the test windows left after its labelled recordings are held out"
    )
    print_torch_provenance("bench/transfer.py", args.threads)
    return 0


if __name__ == "__main__":
    sys.exit(main())
