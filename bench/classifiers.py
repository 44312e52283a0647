"""Diagnosis benchmark on configs/default.toml: accuracy vs added noise at held-out operating
points, and the training time of 5,000 windows x 20 epochs.

    python bench/classifiers.py [--work DIR] [--train-samples N] [--test-samples N]
                                [--snr -10,-5,0,5,10] [--skip-timing]

1. Generates, with `datagen generate --config configs/default.toml`, a training set at
   1500-1800 rpm and 20-110 N and a test set at 1800-1900 rpm and 110-150 N (both held out
   of training), the test set at the top of the config's noise range (30 dB: "clean"), each
   with its own seed.
2. Runs `diagnosis benchmark` on them twice: WDCNN on raw windows (trained with white-noise
   augmentation, `--augment-snr -5,30`) with the random-forest and SVM baselines, and the 1-D
   ResNet on the order-normalized envelope spectrum (on raw windows it takes 2.5 min an epoch
   on two cores). Every method is trained on the training set (random 80/20 split of its
   samples; the neural models keep the epoch of the lowest validation loss) and scored on the
   clean test set and with white noise added at each SNR (per channel, relative to the stored
   signal). Windows: 8192 points at 12.8 kHz (0.64 s, about eight cage revolutions at 1800
   rpm: a ball pit that strikes on half of its revolutions leaves impacts in every window)
   every 4096 points; neural models: 30 epochs, Adam's lr annealed to 0 (`--lr-schedule
   cosine`), no early stop.
3. Times `diagnosis train` of WDCNN (augmented) on 5,000 training windows of 4096 points for
   20 epochs (no early stop, constant lr), as a whole process.

Prints the commands, the markdown table (methods x levels, accuracy), the WDCNN
per-class recall at each level and the timing, with the machine.
"""

import argparse
import json
import math
import os
import platform
import shlex
import sys
import tempfile
from pathlib import Path

from common import cpu_model, run, tool  # bench/common.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "default.toml"
TRAIN_BAND = ("randomize.rpm=[1500,1800]", "randomize.load=[20,110]")
TEST_BAND = ("randomize.rpm=[1800,1900]", "randomize.load=[110,150]", "randomize.snr_db=[30,30]")
MODEL_INPUT = ("--fs", "12800", "--window", "8192", "--hop", "4096")
FIT = ("--epochs", "30", "--patience", "30", "--lr-schedule", "cosine")
TIMED_INPUT = ("--model", "wdcnn", "--input", "raw", "--fs", "12800", "--window", "4096")
AUGMENT = "--augment-snr=-5,30"  # white noise on the raw training windows, dB
RUNS = (  # methods, the neural ones' input and options
    ("wdcnn,rf,svm", "raw", (AUGMENT,)),
    ("resnet1d", "order", ()),
)
TIMED_WINDOWS = 5000
TIMED_EPOCHS = 20
WINDOWS_PER_SAMPLE = 3  # 1 s at 12.8 kHz in the timed run's 4096-point windows
VAL_FRACTION = 0.2


def generate(out: Path, samples: int, seed: int, band) -> None:
    sets = [part for setting in band for part in ("--set", setting)]
    run(
        [tool("datagen"), "generate", "--config", str(CONFIG), "--samples", str(samples)]
        + ["--seed", str(seed), "--out", str(out), "--overwrite", *sets]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, help="directory for the data and runs (default: temp)")
    parser.add_argument("--train-samples", type=int, default=6000)
    parser.add_argument("--test-samples", type=int, default=500)
    parser.add_argument("--snr", default="-10,-5,0,5,10")
    parser.add_argument("--skip-timing", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-diagnosis-") as scratch:
        work = args.work or Path(scratch)
        work.mkdir(parents=True, exist_ok=True)
        train, test = work / "train.h5", work / "test.h5"
        generate(train, args.train_samples, 0, TRAIN_BAND)
        generate(test, args.test_samples, 1, TEST_BAND)
        tables = []
        for methods, representation, options in RUNS:
            results = work / f"benchmark_{representation}"
            run(
                [tool("diagnosis"), "benchmark", "--train", str(train), "--test", str(test)]
                + ["--methods", methods, "--input", representation, "--snr", args.snr]
                + ["--out", str(results), "--overwrite", *FIT, *MODEL_INPUT, *options]
            )
            tables.append((representation, (results / "benchmark.md").read_text()))
        recalls = _recalls(work / "benchmark_raw")
        timing = None
        if not args.skip_timing:
            # 1 % more: the class-stratified split rounds each class's share down
            samples = math.ceil(1.01 * TIMED_WINDOWS / WINDOWS_PER_SAMPLE / (1 - VAL_FRACTION))
            timed = work / "timed.h5"
            generate(timed, samples, 2, TRAIN_BAND)
            seconds = run(
                [tool("diagnosis"), "train", "--data", str(timed), "--out"]
                + [str(work / "timed"), "--overwrite", "--epochs", str(TIMED_EPOCHS)]
                + ["--patience", str(TIMED_EPOCHS), *TIMED_INPUT, AUGMENT]
            )
            metrics = json.loads((work / "timed" / "metrics.json").read_text())
            timing = (metrics, seconds)
    print()
    print(f"Machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print("Command: python bench/classifiers.py " + shlex.join(sys.argv[1:]))
    print()
    print("Accuracy on the held-out operating points (test set), clean and with added noise:")
    for representation, table in tables:
        print(f"\nneural input: {representation}\n{table}")
    print(recalls)
    if timing:
        metrics, seconds = timing
        print(
            f"\nTraining WDCNN, {metrics['split']['train_windows']} windows x {TIMED_EPOCHS} "
            f"epochs (raw 4096 points at 12.8 kHz): {seconds:.0f} s wall, whole process"
        )


def _recalls(results: Path) -> str:
    """WDCNN per-class recall at each level, from the benchmark's per-level reports."""
    path = results / "wdcnn" / "reports.json"
    if not path.is_file():
        return ""
    levels = json.loads(path.read_text())
    lines = ["| level | " + " | ".join(levels[0]["labels"]) + " |"]
    lines.append("|---|" + "---:|" * len(levels[0]["labels"]))
    for level in levels:
        recall = [level["per_class"][name]["recall"] for name in level["labels"]]
        cells = ["-" if value is None else f"{value:.3f}" for value in recall]
        lines.append(f"| {level['snr_db']} | " + " | ".join(cells) + " |")
    return "WDCNN recall per class:\n" + "\n".join(lines)


if __name__ == "__main__":
    main()
