"""Sim-to-real transfer on the CWRU 12 kHz drive-end data and the MFPT data, every method.

    python bench/transfer.py [--cwru DIR] [--mfpt DIR] [--work DIR] [--samples N]
        [--methods none,adabn,coral,mmd,dann] [--finetune 1,5,10] [--model resnet1d]
        [--input order] [--window 4096] [--epochs 8] [--seed 0] [--threads 1]
        [--figures docs/figures] [--set KEY=VALUE ...]

1. imports the real sets (`diagnosis import cwru DIR`, `diagnosis import mfpt DIR`);
2. generates the simulated source sets matched to them (`datagen generate --config
   configs/cwru_6205.toml --match cwru.h5`, `datagen generate --config configs/mfpt_nice.toml
   --match mfpt.h5`; `--set` options go to the CWRU one);
3. runs `diagnosis transfer` (the Python API, `diagnosis.transfer.transfer`) for every method
   on CWRU (finetune with K = 1, 5, 10 labelled windows per class) and `none` on MFPT; no real
   label is read for training except the finetune's K per class;
4. scores each adapted model per window on the target's test windows and groups them by the
   conditions `diagnosis import` stores per sample: all recordings, the ball recordings
   (B007/B014/B021), the OR014@6 recordings (outer, `fault_size_in` 0.014, `clock` 6), the
   0 hp files and the 1-3 hp files (`load_hp`), and every class's recall;
5. copies each run's confusion matrix and embedding plot into `--figures` as
   `transfer_<method>_confusion.png` / `transfer_<method>_embedding.png` (finetune:
   `transfer_finetune<K>_...`; MFPT: `transfer_mfpt_none_...`).

Big files (imports, simulated sets, run directories) go to `--work` (default: a temporary
directory, removed at the end); nothing generated is written into the repository except the
figures. Prints a markdown table, the machine and the command. A benchmark, not a test.
"""

import argparse
import os
import platform
import shlex
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from common import cpu_model, run, tool  # bench/common.py, beside this script

from datagen.io import read_dataset
from diagnosis.checkpoint import load_checkpoint
from diagnosis.data import WindowDataset
from diagnosis.evaluation import predict_proba
from diagnosis.training import TrainConfig
from diagnosis.transfer import TransferConfig, transfer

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


CWRU_GROUPS = {
    "all": lambda c, y: np.ones(y.size, bool),
    "ball": lambda c, y: y == "ball",
    "OR014@6": lambda c, y: (
        (y == "outer") & np.isclose(c["fault_size_in"], 0.014) & np.isclose(c["clock"], 6.0)
    ),
    "0 hp": lambda c, y: c["load_hp"] == 0,
    "1-3 hp": lambda c, y: c["load_hp"] > 0,
}
MFPT_GROUPS = {"all": lambda c, y: np.ones(y.size, bool)}


def percent(pair) -> str:
    correct, total = pair
    return "-" if total == 0 else f"{100 * correct / total:.1f}"


def transfer_run(args, method, source, target, out, k=None, window=None) -> dict:
    training = TrainConfig(
        model=args.model,
        input=args.input,
        window=window or args.window,
        epochs=args.epochs,
        seed=args.seed,
        lr=args.lr,
    )
    config = TransferConfig(method=method, training=training, target_labels=k)
    start = time.perf_counter()
    metrics = transfer(source, target, out, config)
    metrics["seconds"] = time.perf_counter() - start
    return metrics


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
    parser.add_argument("--model", default="resnet1d")
    parser.add_argument("--input", default="order")
    parser.add_argument("--window", type=int, default=4096, help="CWRU window, points")
    parser.add_argument(
        "--mfpt-window", type=int, default=16384, help="MFPT window at 48828 Hz, points"
    )
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--seed", type=int, default=0)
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
    cwru, sim_cwru = work / "cwru.h5", work / "sim_cwru.h5"
    sets = [(args.cwru, "cwru", cwru, args.config, sim_cwru, args.samples, args.overrides)]
    if not args.no_mfpt:
        sets.append(
            (
                args.mfpt,
                "mfpt",
                work / "mfpt.h5",
                MFPT_CONFIG,
                work / "sim_mfpt.h5",
                args.mfpt_samples,
                [],
            )
        )
    for directory, kind, real, config, sim, samples, overrides in sets:
        run([tool("diagnosis"), "import", kind, directory, "--out", real])
        sets_options = [part for o in overrides for part in ("--set", o)]
        run(
            [
                tool("datagen"),
                "generate",
                "--config",
                config,
                "--match",
                real,
                "--samples",
                samples,
                "--seed",
                args.seed,
                "--out",
                sim,
                *sets_options,
            ]
        )

    rows = []
    jobs = [(m, None) for m in args.methods.split(",") if m]
    jobs += [("finetune", int(k)) for k in args.finetune.split(",") if k]
    for method, k in jobs:
        stem = method if k is None else f"{method}{k}"
        out = work / f"run_{stem}"
        metrics = transfer_run(args, method, sim_cwru, cwru, out, k)
        scores = score(out, cwru, metrics["test"]["samples"], CWRU_GROUPS)
        rows.append(("CWRU", stem, scores, metrics))
        if not args.no_figures:
            copy_figures(out, args.figures, stem)
    if not args.no_mfpt:
        out = work / "run_mfpt_none"
        metrics = transfer_run(
            args, "none", work / "sim_mfpt.h5", work / "mfpt.h5", out, window=args.mfpt_window
        )
        scores = score(out, work / "mfpt.h5", metrics["test"]["samples"], MFPT_GROUPS)
        rows.append(("MFPT", "none", scores, metrics))
        if not args.no_figures:
            copy_figures(out, args.figures, "mfpt_none")

    classes = ["healthy", "inner", "outer", "ball"]
    print()
    print(
        f"Sim-to-real accuracy, % of windows ({args.model}, input {args.input}, window "
        f"{args.window} (MFPT {args.mfpt_window}), {args.epochs} epochs, seed {args.seed}; "
        f"source: {args.samples} simulated CWRU samples, {args.mfpt_samples} MFPT)"
    )
    print()
    head = ["target", "method", *CWRU_GROUPS, *(f"recall {c}" for c in classes), "s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * 2 + "---:|" * (len(head) - 2))
    for target, stem, scores, metrics in rows:
        cells = [target, stem]
        cells += [percent(scores.groups.get(g, (0, 0))) for g in CWRU_GROUPS]
        cells += [percent(scores.recall.get(c, (0, 0))) for c in classes]
        cells.append(f"{metrics['seconds']:.0f}")
        print("| " + " | ".join(cells) + " |")
    print()
    print(
        "windows per group (CWRU): "
        + ", ".join(f"{g} {rows[0][2].groups[g][1]}" for g in CWRU_GROUPS)
        + "; finetune rows: the test windows left after its labelled recordings are held out"
    )
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"torch {torch.__version__}, {args.threads} torch thread(s)"
    )
    print("command: " + shlex.join(["python", "bench/transfer.py", *sys.argv[1:]]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
