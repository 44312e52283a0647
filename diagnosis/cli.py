"""The ``diagnosis`` command line: train, evaluate, predict, ensemble, benchmark, envelope,
fetch, import, transfer (docs/diagnosis.md).

Same conventions as ``datagen``: COMMANDS lists one function per subcommand, each adds its
subparser and sets ``run``. Input errors (options, missing or malformed dataset and model
files, a checkpoint of another format version, an input the file cannot provide) are reported
as one line ``diagnosis: error: ...`` on stderr with exit status 2, before any output is
written; an unwritable output gives status 1, Ctrl-C status 130 (one line). Output files
(import, predict, evaluate --report) are replaced only with --overwrite and never when they are
one of the command's inputs; a run directory (train, transfer, envelope, ensemble, benchmark)
is written as one unit, in a hidden folder beside it renamed when the run is complete, under a
lock that refuses a second run into it: an existing one is replaced only with --overwrite, and
never when it holds an input or files the command does not write
(`datagen.cliutil.check_outputs`, `run_directory`). Progress goes to stderr, results to
stdout.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch

from datagen import __version__
from datagen.cliutil import (
    Parser,
    UsageError,
    check_outputs,
    overwrite_option,
    run_command,
    run_directory,
)
from datagen.io import atomic_output

from .benchmark import (
    BENCHMARK_DEFAULTS,
    BENCHMARK_METHODS,
    CSV_FILE,
    PLOT_FILE,
    TABLE_FILE,
    benchmark,
    markdown_table,
)
from .checkpoint import (
    MODEL_FILES,
    SKLEARN_FILE,
    TORCH_FILE,
    ensemble_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from .config import DEFAULT_INPUTS, DEVICES, LR_SCHEDULES, METHODS, TrainConfig
from .data import SPLIT_METHODS, read_metadata
from .decisions import DECISIONS, NETWORK, LineDecision
from .distributed import World
from .envelope import (
    DEMODULATION,
    ENVELOPE,
    ENVELOPE_WINDOW,
    HARMONICS,
    RIG_LINES,
    SPEED_SEARCH,
    EnvelopeClassifier,
    check_false_alarm,
    envelope_model,
    healthy_background,
)
from .estimators import NeuralClassifier
from .evaluation import evaluate
from .fetch import DATASETS, RETRIES, fetch_dataset
from .fitting import log_to_stderr
from .groups import read_groups, recording_groups
from .importcli import add_import, input_errors
from .metadata import OTHER_BEARING, bearing_mismatch, bearing_warning
from .metrics import DEFAULT_BANDS, NETWORK_DECISION, recording_decisions
from .models import MODELS
from .plots import plot_confusion, plot_recordings, recording_plot_names
from .reports import (
    format_report,
    is_scored,
    prediction_rows,
    recording_rows,
    split_warning,
    window_report,
    write_json,
)
from .representations import REPRESENTATIONS, OrderSpectrum
from .resampling import missing_band
from .selftrain import line_evidence
from .speeds import SPEED_MODES, recording_speeds
from .threads import set_threads
from .training import (
    CURVE_FILE,
    METRICS_FILE,
    resolve_device,
    resolve_windows,
    train,
    window_text,
)
from .transfer import (
    CONFUSION_FILE,
    EMBEDDING_FILE,
    EVIDENCE_FALSE_ALARM,
    FINETUNE_LR_FACTOR,
    FINETUNE_SOURCE_WEIGHT,
    FINETUNE_STEPS,
    LABEL_RECORDINGS,
    TRANSFER_METHODS,
    TransferConfig,
    transfer,
)

TRAIN_FILES = (TORCH_FILE, SKLEARN_FILE, METRICS_FILE, CURVE_FILE)
"""What train writes into its run directory (either model file)."""
TRANSFER_FILES = (TORCH_FILE, METRICS_FILE, CONFUSION_FILE, EMBEDDING_FILE)
ENVELOPE_FILES = (EnvelopeClassifier.file_name, METRICS_FILE, CONFUSION_FILE)
DEFAULTS = {field.name: field.default for field in fields(TrainConfig)}
"""The defaults of train and transfer: TrainConfig's (input None: the model's)."""
DEFAULT_SNR = "-10,-5,0,5,10"


class _Parser(Parser):
    """The shared parser (errors raise UsageError), taking values such as ``--snr -10,-5``:
    an argument that starts with '-' and a digit is a value (no option does)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # argparse reads an argument that starts with '-' as an option unless its private
        # _negative_number_matcher matches it, and that takes one number (-5, -.5), not a
        # list (-10,-5). No public setting widens it: the documented way, --snr=-10,-5,
        # would break the command lines in use (docs/diagnosis.md, bench/), so the pattern
        # is replaced here (tests/test_diagnosis_cli.py runs --snr -5,10).
        self._negative_number_matcher = re.compile(r"^-\.?\d")


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def _snr_levels(text: str) -> list[float]:
    try:
        return [float(value) for value in _names(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--snr takes comma-separated numbers (dB), e.g. {DEFAULT_SNR}; got {text!r}"
        ) from None


def _pair(option: str, units: str):
    """An argparse type: two comma-separated numbers LOW,HIGH -> [low, high]."""

    def parse(text: str) -> list[float]:
        try:
            low, high = (float(value) for value in _names(text))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{option} takes two comma-separated numbers LOW,HIGH ({units}); got {text!r}"
            ) from None
        return [low, high]

    return parse


_snr_range = _pair("--augment-snr", "dB")
_band = _pair("--band", "Hz")


def _input_option(text: str) -> tuple[str, object]:
    """KEY=VALUE of --input-option, VALUE as JSON where it parses, else the text."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


class _Options(argparse.Action):
    """Repeated KEY=VALUE options (`_input_option`) gathered into one dict (None: none)."""

    def __call__(self, parser, namespace, values, option_string=None):
        key, value = values
        setattr(namespace, self.dest, {**(getattr(namespace, self.dest) or {}), key: value})


def _method_list(text: str) -> list[str]:
    methods = _names(text)
    unknown = [method for method in methods if method not in BENCHMARK_METHODS]
    if unknown or not methods:
        raise argparse.ArgumentTypeError(
            f"unknown method(s) {', '.join(unknown) or repr(text)}; allowed: "
            f"{', '.join(BENCHMARK_METHODS)}"
        )
    return methods


def _threads_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads",
        type=int,
        help="torch intra-op CPU threads (default: the cores this process may use, less one per "
        "--workers process); the trained weights depend on it; 1 is often fastest for small "
        "models on a busy machine",
    )


def _training_options(parser: argparse.ArgumentParser, defaults: dict = DEFAULTS) -> None:
    """The options of TrainConfig shared by train, transfer and benchmark (all but --model),
    their defaults from `defaults` (TrainConfig field name -> value)."""
    d = argparse.Namespace(**defaults)
    model_inputs = ", ".join(f"{name} {DEFAULT_INPUTS[name]}" for name in MODELS)
    add = parser.add_argument
    add(
        "--input",
        choices=REPRESENTATIONS,
        default=d.input,
        help=f"representation the neural models read (default: {d.input or model_inputs}); "
        "the classical classifiers compute their features from raw windows",
    )
    add("--epochs", type=int, default=d.epochs, help=f"at most N epochs (default {d.epochs})")
    add("--batch-size", type=int, default=d.batch_size, help=f"default {d.batch_size}")
    add("--lr", type=float, default=d.lr, help=f"Adam learning rate (default {d.lr:g})")
    add(
        "--lr-schedule",
        choices=LR_SCHEDULES,
        default=d.lr_schedule,
        help=f"constant, or cosine: annealed to 0 over --epochs (default {d.lr_schedule})",
    )
    add(
        "--patience",
        type=int,
        default=d.patience,
        help=f"stop after N epochs without a lower validation loss (default {d.patience})",
    )
    add("--split", choices=SPLIT_METHODS, default=d.split, help=f"validation split ({d.split})")
    add(
        "--split-condition",
        default=d.split_condition,
        metavar="NAME",
        help=f"condition whose bands by-condition holds out (default {d.split_condition})",
    )
    add(
        "--split-bins",
        type=int,
        default=d.split_bins,
        metavar="N",
        help=f"equal-width bands of the condition (default {d.split_bins}; 0: one group per "
        "distinct value, e.g. a recording id)",
    )
    add(
        "--val-fraction",
        type=float,
        default=d.val_fraction,
        help=f"share held out for validation (default {d.val_fraction})",
    )
    add("--seed", type=int, default=d.seed, help=f"split, weights, shuffling (default {d.seed})")
    add("--device", choices=DEVICES, default=d.device, help=f"default {d.device}")
    add(
        "--fs",
        type=float,
        help="the model's sampling rate, Hz: signals are resampled to it (default: the "
        "training file's)",
    )
    add(
        "--window",
        default=d.window,
        help="window length: points at the model's rate (4096), seconds (0.34s) or shaft "
        f"revolutions at the training file's median rpm (10rev) (default {d.window})",
    )
    add("--hop", help="between window starts, in the same forms (default: the window)")
    add("--channels", type=_names, help="comma-separated channel names (default: all)")
    add("--workers", type=int, default=d.workers, help="DataLoader worker processes (default 0)")
    add(
        "--band",
        type=_band,
        metavar="LOW,HIGH",
        help="envelope / order input: band-pass LOW..HIGH Hz before the envelope (default: the "
        "whole band)",
    )
    add(
        "--max-order",
        type=float,
        help=f"order input: highest order of its axis (default {OrderSpectrum.max_order:g}; "
        "an order is a multiple of the shaft speed)",
    )
    add(
        "--order-bins",
        type=int,
        help=f"order input: bins from order 0 to --max-order (default {OrderSpectrum.n_bins})",
    )
    add(
        "--input-option",
        type=_input_option,
        action=_Options,
        dest="input_options",
        metavar="KEY=VALUE",
        help="a further parameter of the input representation, VALUE read as JSON where it "
        "parses (e.g. whiten=false, speed_search=null, demodulation=full for --input ses); "
        "repeatable",
    )
    add(
        "--augment-snr",
        type=_snr_range,
        metavar="LOW,HIGH",
        help="add white noise to every training window (raw input) at an SNR drawn from "
        "LOW..HIGH dB, anew every epoch (default: off)",
    )
    _threads_option(parser)


def _config(kind, args: argparse.Namespace, **given):
    """A `kind` config dataclass (TrainConfig, TransferConfig) of the parsed options named as
    its fields, the fields in `given` set from there instead."""
    names = [field.name for field in fields(kind) if field.name not in given]
    return kind(**{name: getattr(args, name) for name in names}, **given)


def _train_config(args: argparse.Namespace, model: str) -> TrainConfig:
    return _config(TrainConfig, args, model=model)


def _add_train(commands) -> None:
    parser = commands.add_parser(
        "train",
        help="train a classifier on a dataset file",
        description="Split the file's samples into training and validation, train, stop early "
        "on the validation loss and write the run directory: model.pt (or model.skops for "
        "rf/svm), metrics.json and training_curve.png. Under torchrun: distributed data "
        "parallel, rank 0 writes.",
    )
    parser.add_argument("--data", type=Path, required=True, help="training dataset (HDF5)")
    parser.add_argument("--out", type=Path, required=True, help="run directory")
    overwrite_option(parser, directory=True)
    parser.add_argument(
        "--model", choices=METHODS, default=DEFAULTS["model"], help=f"default {DEFAULTS['model']}"
    )
    _training_options(parser)
    parser.set_defaults(run=_train)


def _train(args: argparse.Namespace) -> int:
    rank0 = World.from_env().rank == 0  # under torchrun only rank 0 writes
    inputs = [("--data", args.data)]
    with (
        run_directory(args.out, TRAIN_FILES, inputs, args.overwrite, "train", rank0) as folder,
        input_errors(),
    ):
        train(args.data, folder, _train_config(args, args.model))
    if rank0:
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _model_inputs(option: str, path: Path) -> list[tuple[str, Path]]:
    """(option, file) of the model files a --model or member path (a run directory or a
    model file) stands for: the inputs an output must not replace."""
    files = [path / name for name in MODEL_FILES] if path.is_dir() else [path]
    return [(option, file) for file in files]


def _model_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model", type=Path, required=True, help="run directory (or its model file)"
    )
    parser.add_argument("--data", type=Path, required=True, help="dataset file (HDF5)")
    parser.add_argument("--batch-size", type=int, default=256, help="windows per forward pass")
    parser.add_argument("--device", choices=DEVICES, default="cpu", help="default cpu")
    _other_bearing_option(parser)
    _threads_option(parser)


def _other_bearing_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        OTHER_BEARING,
        action="store_true",
        help="score a neural model on a file of another bearing than its training file's, "
        "with a warning (default: refused, its fault lines lie at other orders)",
    )


def _loaded_model(args: argparse.Namespace):
    """(trained model, device) of --model and --device; warns on stderr where --data lacks
    a band of the model's input (`missing_band`). A neural model of another bearing than
    --data's is refused unless --other-bearing (`bearing_warning`); a classical model's
    features are taken at the file's own fault orders, and the envelope checks its own."""
    if args.batch_size < 1:
        raise UsageError(f"--batch-size must be >= 1, got {args.batch_size}")
    with input_errors():
        device = resolve_device(args.device)
        trained = load_checkpoint(args.model)
        meta, fs = read_metadata(args.data), trained.input_config["fs"]
        warnings = [missing_band(args.data, meta.fs, fs)]
        if isinstance(trained, NeuralClassifier) and "bearing" in trained.meta:
            mismatch = bearing_mismatch(trained.path, trained.meta["bearing"], fs, args.data, meta)
            warnings.append(bearing_warning(mismatch, args.other_bearing))
    for warning in warnings:
        if warning is not None:
            print(warning, file=sys.stderr)
    return trained, device


def _add_evaluate(commands) -> None:
    parser = commands.add_parser(
        "evaluate",
        help="score a trained model on a labelled dataset file",
        description="Balanced accuracy, per-class recall, healthy false-alarm rate, accuracy, "
        "macro-F1, per-class precision/recall/F1, confusion matrix, accuracy by speed, load "
        "and SNR band and, with --groups, by group of recordings; then the summary and "
        "confusion matrix per recording (the mean probability of its windows; each sample of "
        "a file without the condition 'recording'); classes matched by name. "
        "Prints a summary; --report also writes the JSON and the confusion matrix as PNG "
        "(same name, .png).",
    )
    _model_options(parser)
    parser.add_argument("--report", type=Path, help="JSON report; its .png: confusion matrix")
    overwrite_option(parser)
    _groups_option(parser)
    parser.add_argument(
        "--bands",
        type=int,
        default=DEFAULT_BANDS,
        help=f"bands per condition in by_condition (default {DEFAULT_BANDS})",
    )
    parser.set_defaults(run=_evaluate)


def _evaluate(args: argparse.Namespace) -> int:
    if args.report is not None:
        if args.report.suffix.lower() == ".png":
            raise UsageError(f"--report {str(args.report)!r}: the JSON report's name ends .json")
        check_outputs(
            [("--report", args.report), ("--report's image", args.report.with_suffix(".png"))],
            [
                *_model_inputs("--model", args.model),
                ("--data", args.data),
                ("--groups", args.groups),
            ],
            args.overwrite,
        )
    with input_errors():
        groups = None if args.groups is None else read_groups(args.groups)
    trained, device = _loaded_model(args)
    with input_errors():
        report = evaluate(
            trained,
            args.data,
            bands=args.bands,
            groups=groups,
            batch_size=args.batch_size,
            device=device,
        )
    print(format_report(report))
    if args.report is not None:
        image = args.report.with_suffix(".png")
        plot_confusion(report, image, title=f"{trained.name} on {args.data.name}")
        write_json(args.report, report)
        print(f"wrote {args.report} and {image}", file=sys.stderr)
    return 0


def _groups_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--groups",
        type=Path,
        metavar="FILE.csv",
        help="report accuracy, balanced accuracy and recall per group of recordings: a CSV "
        "with columns recording (the id of condition 'recording', or the source file name) "
        "and group (several separated by '|'); recordings it does not name are 'ungrouped'",
    )


def _add_predict(commands) -> None:
    parser = commands.add_parser(
        "predict",
        help="per-window predictions and class probabilities",
        description="One row per window: sample index, window start (points at the model's "
        "rate), the file's label, the predicted label and one probability per model class; "
        "with --per-recording one row per recording instead: its id, windows, label, the "
        "class of the highest mean probability and the mean probabilities. Printed as a "
        "table, or written as CSV with --out; --plots draws each recording's evidence.",
    )
    _model_options(parser)
    parser.add_argument("--out", type=Path, help="CSV file (default: print a table)")
    parser.add_argument(
        "--per-recording",
        action="store_true",
        help="one row per recording (condition 'recording'; without it, per sample): the mean "
        "probabilities of its windows",
    )
    parser.add_argument(
        "--plots",
        type=Path,
        metavar="DIR",
        help="with --per-recording: one PNG per recording in DIR (created if missing): its "
        "squared envelope spectrum in orders with BPFO, BPFI, 2xBSF and their sidebands "
        "marked, the verdict, the model's mean probabilities and the envelope's line "
        "statistics (the file needs the condition rpm)",
    )
    _decision_options(parser, NETWORK)
    overwrite_option(parser)
    parser.set_defaults(run=_predict)


def _speed_option(parser: argparse.ArgumentParser, whose: str) -> None:
    """--speed (transfer, envelope): `whose` shaft speed it sets, e.g. "the target windows'"."""
    parser.add_argument(
        "--speed",
        choices=SPEED_MODES,
        default=SPEED_MODES[0],
        help=f"{whose} shaft speed: stated (the file's rpm; the default) or recording (each "
        "recording's, estimated once from its whole length)",
    )


def _decision_options(parser: argparse.ArgumentParser, default: str) -> None:
    """--decision and --evidence-false-alarm (predict, transfer)."""
    parser.add_argument(
        "--decision",
        choices=DECISIONS,
        default=default,
        help="how a class is called: network (the highest probability; per recording, the "
        "highest mean probability) or lines (the network's call where the squared envelope "
        "spectrum shows its lines, else its second choice where it does or that is healthy, "
        "else healthy; per recording the same on its mean probabilities and the lines "
        f"present in more than half its windows); default {default}",
    )
    parser.add_argument(
        "--evidence-false-alarm",
        type=float,
        default=EVIDENCE_FALSE_ALARM,
        help="false-alarm probability per window of the envelope line check (selftrain's "
        f"pseudo-labels, --decision lines; default {EVIDENCE_FALSE_ALARM:g})",
    )


def _predict(args: argparse.Namespace) -> int:
    inputs = [*_model_inputs("--model", args.model), ("--data", args.data)]
    check_outputs([("--out", args.out)], inputs, args.overwrite)
    if args.plots is not None and not args.per_recording:
        raise UsageError("--plots draws recordings: give --per-recording too")
    trained, device = _loaded_model(args)
    with input_errors():
        dataset = trained.dataset(args.data)
        decision = _predict_decision(args, trained, dataset)
        proba = trained.predict_proba(dataset, batch_size=args.batch_size, device=device)
        if args.per_recording:
            decisions = recording_decisions(dataset, proba)  # a non-finite id: an input error
    labels = trained.label_names
    if args.per_recording:
        if decisions.split:
            print(split_warning(decisions.split), file=sys.stderr)
        verdicts = decision.recordings(decisions, labels)
        header, rows = recording_rows(decisions, dataset.label_names, labels, verdicts)
        written = f"{len(rows)} {header[0]}s of {len(dataset)} windows"
        if args.plots is not None:
            _plot_recordings(args, inputs, dataset, decisions, labels, verdicts)
    else:
        predicted = decision.windows(proba, labels)
        header, rows = prediction_rows(dataset, proba, labels, predicted)
        written = f"{len(rows)} windows"
    if args.out is None:
        _print_table(header, rows)
        return 0
    with atomic_output(args.out) as temporary, open(temporary, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows(rows)
    print(f"wrote {args.out}: {written}", file=sys.stderr)
    return 0


def _predict_decision(args: argparse.Namespace, trained, dataset):
    """predict's decision: the network's, or with --decision lines the line evidence of the
    model's windows of --data (revolutions counted at its median speed, as `diagnosis
    envelope` counts them) at --evidence-false-alarm."""
    check_false_alarm(args.evidence_false_alarm, "--evidence-false-alarm")
    if args.decision == NETWORK:
        return NETWORK_DECISION
    present, _ = line_evidence(dataset, None, args.evidence_false_alarm, log_to_stderr)
    return LineDecision(present)


def _plot_recordings(args, inputs, dataset, decisions, model_labels, verdicts) -> None:
    """predict --plots: one picture per recording, the folder written as one unit."""
    names = recording_plot_names(decisions, dataset.label_names)
    with (
        run_directory(
            args.plots, names, inputs, args.overwrite, "predict", option="--plots"
        ) as folder,
        input_errors(),
    ):
        paths = [folder / name for name in names]
        plot_recordings(dataset, decisions, model_labels, paths, verdicts)
    print(f"wrote {len(names)} pictures into {args.plots}", file=sys.stderr)


def _print_table(header: list[str], rows: list[list]) -> None:
    """Rows as a right-aligned table under `header` (floats to 4 decimals)."""
    cells = [[f"{v:.4f}" if isinstance(v, float) else str(v) for v in row] for row in rows]
    widths = [max(len(text) for text in column) for column in zip(header, *cells, strict=True)]
    for line in [header, *cells]:
        print("  ".join(f"{text:>{w}}" for text, w in zip(line, widths, strict=True)))


def _add_ensemble(commands) -> None:
    parser = commands.add_parser(
        "ensemble",
        help="average trained neural models into one model",
        description="Combine run directories (or model files) of neural models with the same "
        "classes and input (e.g. the same command at several --seed values) into OUT/model.pt, "
        "whose class probabilities are the mean of theirs; evaluate, predict and the "
        "embedding read it like any model.",
    )
    parser.add_argument("models", type=Path, nargs="+", metavar="RUN", help="2 or more models")
    parser.add_argument("--out", type=Path, required=True, help="run directory to write")
    overwrite_option(parser, directory=True)
    parser.set_defaults(run=_ensemble, threads=None)


def _ensemble(args: argparse.Namespace) -> int:
    members = [file for path in args.models for file in _model_inputs("RUN", path)]
    with run_directory(args.out, [TORCH_FILE], members, args.overwrite, "ensemble") as folder:
        with input_errors():
            ensemble = ensemble_checkpoint([load_checkpoint(path) for path in args.models])
        name = save_checkpoint(folder, ensemble).name
    names = ", ".join(member["name"] for member in ensemble.meta["model"]["config"]["members"])
    print(
        f"wrote {args.out / name}: the average of {len(args.models)} models ({names})",
        file=sys.stderr,
    )
    return 0


def _add_benchmark(commands) -> None:
    parser = commands.add_parser(
        "benchmark",
        help="train several methods and score them under added noise",
        description="Train each method on --train, score it on --test clean and with white "
        "noise added at each --snr level; write benchmark.md, benchmark.csv and "
        "benchmark.png into --out (and each method's run directory OUT/<method>/).",
    )
    parser.add_argument("--train", type=Path, required=True, help="training dataset (HDF5)")
    parser.add_argument("--test", type=Path, required=True, help="test dataset (HDF5)")
    parser.add_argument(
        "--methods",
        type=_method_list,
        required=True,
        help=f"comma-separated, from {', '.join(BENCHMARK_METHODS)} (envelope: not trained)",
    )
    parser.add_argument(
        "--snr",
        type=_snr_levels,
        default=_snr_levels(DEFAULT_SNR),
        help=f"added-noise levels, dB (default {DEFAULT_SNR})",
    )
    parser.add_argument("--out", type=Path, required=True, help="results directory")
    overwrite_option(parser, directory=True)
    _training_options(parser, {**DEFAULTS, **BENCHMARK_DEFAULTS})
    parser.set_defaults(run=_benchmark)


def _benchmark(args: argparse.Namespace) -> int:
    # the shared hyper-parameters, valid for a neural model when there is one (--input)
    trained = [name for name in args.methods if name != ENVELOPE] or [DEFAULTS["model"]]
    model = next((name for name in trained if name in MODELS), trained[0])
    written = [TABLE_FILE, CSV_FILE, PLOT_FILE, *args.methods]  # a run directory per method
    inputs = [("--train", args.train), ("--test", args.test)]
    with (
        run_directory(args.out, written, inputs, args.overwrite, "benchmark") as folder,
        input_errors(),
    ):
        rows = benchmark(
            args.train, args.test, args.methods, args.snr, folder, _train_config(args, model)
        )
    print(markdown_table(rows))
    return 0


def _add_fetch(commands) -> None:
    parser = commands.add_parser(
        "fetch",
        help="download a public real data set (CWRU, MFPT, Paderborn) for import",
        description="Download the files of a public data set into --dir, each checked against "
        "the sha256 of the registry bundled with bearingsim: a file that differs (downloaded "
        "or already there) is an error and never used. Rerun after an interruption: verified "
        "files are kept, a partial download never carries a file's name. pu: the Paderborn "
        "6203 subset, converted into 12 .npy recordings and a manifest.csv. The last line "
        "(stdout) is the 'diagnosis import' command that reads the directory.",
    )
    parser.add_argument("dataset", choices=DATASETS, help="the data set")
    parser.add_argument("--dir", type=Path, required=True, help="directory to fill (created)")
    parser.add_argument(
        "--base-url",
        metavar="URL",
        help="a mirror holding the same files under the same names (default: the source)",
    )
    parser.add_argument(
        "--retries",
        type=int,
        default=RETRIES,
        help=f"further tries of a failed download (default {RETRIES})",
    )
    parser.set_defaults(run=_fetch, threads=None)


def _fetch(args: argparse.Namespace) -> int:
    if args.retries < 0:
        raise UsageError(f"--retries must be >= 0, got {args.retries}")
    with input_errors():
        command = fetch_dataset(
            args.dataset, args.dir, base_url=args.base_url, retries=args.retries
        )
    print(command)
    return 0


def _add_transfer(commands) -> None:
    parser = commands.add_parser(
        "transfer",
        help="train on a simulated source file, adapt to and score on a real target file",
        description="Train on the labelled --source (split and early stopping as in train), "
        "adapt by --method (none, adabn, coral, mmd, dann, selftrain: unlabelled target "
        "windows, transductive; finetune: --target-labels K labelled target windows per class from "
        "whole recordings held out of the test set) and score on the --target, classes "
        "matched by name (with --groups, also per group of recordings). Writes model.pt, "
        "metrics.json, confusion.png and embedding.png into --out. A target with unlabelled "
        "recordings (label 'unknown') gets no score: the verdict and mean probabilities of "
        "each recording are printed as predict --per-recording prints them, metrics.json's "
        "report says scored: false, and no confusion.png is written.",
    )
    _groups_option(parser)
    parser.add_argument("--source", type=Path, required=True, help="labelled source (HDF5)")
    parser.add_argument("--target", type=Path, required=True, help="target dataset (HDF5)")
    parser.add_argument(
        "--method",
        choices=TRANSFER_METHODS,
        default=TransferConfig.method,
        help=f"default {TransferConfig.method} (the best measured: docs/experiments.md)",
    )
    parser.add_argument("--out", type=Path, required=True, help="run directory")
    overwrite_option(parser, directory=True)
    parser.add_argument(
        "--model", choices=MODELS, default=DEFAULTS["model"], help=f"default {DEFAULTS['model']}"
    )
    parser.add_argument(
        "--target-labels",
        type=int,
        metavar="K",
        help="finetune: labelled target windows per class (e.g. 1, 5, 10)",
    )
    parser.add_argument(
        "--adapt-weight",
        type=float,
        default=TransferConfig.adapt_weight,
        help="weight of the coral / mmd / dann loss next to the cross-entropy (default 1)",
    )
    parser.add_argument(
        "--finetune-lr",
        type=float,
        help=f"finetune: Adam learning rate (default {FINETUNE_LR_FACTOR:g} x --lr)",
    )
    parser.add_argument(
        "--finetune-steps",
        type=int,
        default=FINETUNE_STEPS,
        help=f"finetune and selftrain: Adam steps of the fine-tuning (default {FINETUNE_STEPS})",
    )
    parser.add_argument(
        "--finetune-source-weight",
        type=float,
        default=FINETUNE_SOURCE_WEIGHT,
        help="finetune: weight of the source windows' cross-entropy next to the labelled "
        f"target windows' (default {FINETUNE_SOURCE_WEIGHT:g}; 0: target labels only)",
    )
    parser.add_argument(
        "--label-recordings",
        choices=LABEL_RECORDINGS,
        default=TransferConfig.label_recordings,
        help="finetune: a class's labelled windows from the fewest recordings that hold them, "
        "or spread over up to K recordings, one window each in turn (default fewest)",
    )
    parser.add_argument(
        "--label-seed",
        type=int,
        help="finetune: seed of the labelled windows' draw (default: --seed); runs at several "
        "--seed values with one --label-seed share their labels and test windows",
    )
    _decision_options(parser, TransferConfig.decision)
    parser.add_argument(
        "--members",
        type=int,
        default=TransferConfig.members,
        help="models trained and adapted at seeds --seed, --seed + 1, ..., averaged into one "
        f"(a seed ensemble; default {TransferConfig.members})",
    )
    _speed_option(parser, "the target windows'")
    _other_bearing_option(parser)
    _training_options(parser)
    parser.set_defaults(run=_transfer)


def _transfer(args: argparse.Namespace) -> int:
    inputs = [("--source", args.source), ("--target", args.target), ("--groups", args.groups)]
    with (
        run_directory(args.out, TRANSFER_FILES, inputs, args.overwrite, "transfer") as folder,
        input_errors(),
    ):
        config = _config(TransferConfig, args, training=_train_config(args, args.model))
        groups = None if args.groups is None else read_groups(args.groups)
        metrics = transfer(
            args.source,
            args.target,
            folder,
            config,
            groups=groups,
            other_bearing=args.other_bearing,
        )
    _print_report(metrics["report"])
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _print_report(report: dict) -> None:
    """`format_report`, or of unlabelled windows (`window_report`) the verdict per recording
    as the table of predict --per-recording."""
    if is_scored(report):
        print(format_report(report))
    else:
        verdicts = report["recordings"]
        _print_table(list(verdicts[0]), [list(row.values()) for row in verdicts])


def _add_envelope(commands) -> None:
    parser = commands.add_parser(
        "envelope",
        help="the textbook envelope analysis: no training, a stated false-alarm probability",
        description="Score every window of --data by the squared envelope spectrum's lines at "
        "BPFO, BPFI (with shaft sidebands), BSF and 2xBSF (with cage sidebands) against the "
        "local floor, with thresholds for the false-alarm probability --false-alarm: from a "
        "noise model, or from the healthy windows of --background (the windows used are kept "
        "out of the scored ones). Writes model.json, metrics.json (the report per window and "
        "per recording) and confusion.png into --out; prints the report. An unlabelled file "
        "(label 'unknown') gets the verdict per recording, no score and no confusion.png, as in "
        "transfer.",
    )
    parser.add_argument("--data", type=Path, required=True, help="dataset file (HDF5)")
    parser.add_argument("--out", type=Path, required=True, help="run directory")
    overwrite_option(parser, directory=True)
    parser.add_argument(
        "--false-alarm",
        type=float,
        default=0.01,
        help="probability that a healthy window is called faulty (default 0.01)",
    )
    parser.add_argument(
        "--background",
        type=Path,
        metavar="REAL.h5",
        help="set the thresholds from the healthy windows of this file (its samples labelled "
        "healthy; the same file as --data: the healthy-baseline mode's choice of recordings)",
    )
    parser.add_argument(
        "--background-recordings",
        type=_names,
        metavar="IDS",
        help="comma-separated healthy recording ids of --background to use (default: all, or "
        "half of them where it is --data)",
    )
    parser.add_argument(
        "--window",
        default=ENVELOPE_WINDOW,
        help=f"as in train (default {ENVELOPE_WINDOW}: lines resolved from the shaft harmonics "
        "and the rig's comb; docs/diagnosis/envelope.md)",
    )
    parser.add_argument("--hop", help="between window starts (default: the window)")
    parser.add_argument("--channels", type=_names, help="comma-separated channel names")
    parser.add_argument(
        "--demodulation",
        type=_names,
        default=list(DEMODULATION[:1]),
        help="comma-separated squared envelope spectra whose lines are searched, of "
        f"{', '.join(DEMODULATION)} (both pre-whitened: the kurtogram's band, the whole band); "
        "several: the largest statistic, the false-alarm probability split between them "
        f"(default {DEMODULATION[0]})",
    )
    parser.add_argument(
        "--rig-lines",
        choices=RIG_LINES,
        default=RIG_LINES[0],
        help="drop (the default): clear the fault lines of the rig's own combs, the lines most "
        "of --data's recordings show at an order no fault family explains (read without "
        "labels); keep: search every fault line",
    )
    parser.add_argument(
        "--harmonics",
        type=int,
        default=HARMONICS,
        help=f"harmonics of each fault line (default {HARMONICS})",
    )
    parser.add_argument(
        "--speed-search",
        type=float,
        default=SPEED_SEARCH,
        help="half-width of the shaft-speed search, a fraction of the stated speed (default "
        f"{SPEED_SEARCH:g}; 0: every window at its stated speed)",
    )
    _speed_option(parser, "the windows' (the centre of their search)")
    parser.add_argument(
        "--bands", type=int, default=DEFAULT_BANDS, help="bands per condition in by_condition"
    )
    _groups_option(parser)
    parser.set_defaults(run=_envelope, threads=None)


def _envelope(args: argparse.Namespace) -> int:
    inputs = [("--data", args.data), ("--background", args.background), ("--groups", args.groups)]
    if args.background_recordings is not None and args.background is None:
        raise UsageError("--background-recordings needs --background")
    args.demodulation = list(dict.fromkeys(args.demodulation))
    if not args.demodulation or not set(args.demodulation) <= set(DEMODULATION):
        raise UsageError(
            f"--demodulation {','.join(args.demodulation)!r}: one or more of "
            f"{', '.join(DEMODULATION)} expected"
        )
    with run_directory(args.out, ENVELOPE_FILES, inputs, args.overwrite, "envelope") as folder:
        with input_errors():
            meta = read_metadata(args.data)  # once: every step below reads this file's
            groups = (
                None
                if args.groups is None
                else recording_groups(read_groups(args.groups), args.data, meta)
            )
            config, windows = resolve_windows(
                TrainConfig(window=args.window, hop=args.hop), args.data, meta
            )
            given = {
                "window": args.window,
                "hop": args.hop,
                "false_alarm": args.false_alarm,
                "speed_search": args.speed_search,
                "rig_lines": args.rig_lines,
                "demodulation": args.demodulation,
            }
            model = envelope_model(
                args.data,
                window=config.window,
                hop=config.hop,
                rpm=windows["rpm"],
                channels=args.channels,
                false_alarm=args.false_alarm,
                harmonics=args.harmonics,
                speed_search=args.speed_search or None,
                demodulation=tuple(args.demodulation),
                training={
                    **given,
                    "background": None if args.background is None else args.background.name,
                },
                meta=meta,
            )
            if args.speed == "recording":
                meta = recording_speeds(args.data, meta, log_to_stderr)
            # the front end once over every window: the rig's comb and the scores read it
            whole = model.dataset(args.data, meta=meta)
            heights = model.channel_heights(whole)
            if args.rig_lines == "drop":
                model = model.without_rig_lines(whole, heights)
            scored = None
            if args.background is not None:
                used, same = healthy_background(
                    args.background, args.data, args.background_recordings
                )
                model = model.with_background(model.dataset(args.background, samples=used))
                if same:
                    scored = np.setdiff1d(np.arange(meta.shape[0]), used)
            dataset = model.dataset(args.data, samples=scored, meta=meta)
            rows = np.isin(whole.samples, dataset.samples)  # the same windows, in order
            proba = model.proba_of(model.statistics_of(heights[rows]))
            report = window_report(dataset, proba, model.label_names, args.bands, groups)
        metrics = {
            "model": ENVELOPE,
            "windows": windows,
            "false_alarm": args.false_alarm,
            "threshold": model.config["threshold"],
            "thresholds": model.model,
            "rig_lines": model.config.get("rig_lines"),
            "test": {"samples": np.unique(dataset.samples).tolist(), "windows": len(dataset)},
            "report": report,
        }
        if args.speed != SPEED_MODES[0]:
            metrics["speed"] = args.speed
        write_json(folder / METRICS_FILE, metrics)
        if is_scored(report):
            plot_confusion(report, folder / CONFUSION_FILE, title=f"{ENVELOPE} on {args.data.name}")
        name = save_checkpoint(folder, model).name
    _print_report(report)
    print(
        f"wrote {args.out / name}: thresholds {model.config['threshold']['method']} for a "
        f"false-alarm probability {args.false_alarm:g} per window, {window_text(windows)}",
        file=sys.stderr,
    )
    return 0


COMMANDS = (
    _add_train,
    _add_evaluate,
    _add_predict,
    _add_ensemble,
    _add_benchmark,
    _add_envelope,
    _add_fetch,
    add_import,
    _add_transfer,
)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="diagnosis",
        description="Train, evaluate and benchmark bearing-fault classifiers on bearingsim "
        "dataset files (docs/diagnosis.md).",
    )
    parser.add_argument("--version", action="version", version=f"bearingsim {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for add_command in COMMANDS:
        add_command(commands)
    commands.metavar = "{" + ",".join(commands.choices) + "}"
    return parser


def main(argv: list[str] | None = None) -> int:
    def command() -> int:
        args = build_parser().parse_args(argv)
        if args.threads is not None and args.threads < 1:
            raise UsageError(f"--threads must be >= 1, got {args.threads}")
        caller_threads = torch.get_num_threads()  # restored: main() leaves no global state
        try:
            set_threads(args.threads, getattr(args, "workers", 0))
            return args.run(args)
        finally:
            torch.set_num_threads(caller_threads)

    return run_command("diagnosis", command, (OSError,))


if __name__ == "__main__":
    sys.exit(main())
