"""Noise-robustness benchmark: several methods trained on one file, scored on a test file
with added noise.

`benchmark` trains each method with `diagnosis.training.train` (run directory
``OUT/<method>/``; ``envelope``, `diagnosis.envelope`, is not trained: its analytic model for
the test file's bearing and the same windows is written there), then scores it on the test
file as it is ("clean") and at each SNR level:
a copy of the test file whose signals got white Gaussian noise at that SNR per channel
(`datagen.sensor.add_noise`, relative to the power of the stored signal, which may already
hold the generator's own noise). The noise of sample i is drawn from
``default_rng([seed, i])``, the same draw at every level (only its scale changes), and the
same for every method. Each method's run directory also gets ``reports.json``: the
`diagnosis evaluate` report (per-class precision/recall, confusion, by condition) at every
level, a list in level order with its ``snr_db``. It writes ``benchmark.md`` (accuracy
table, methods x levels),
``benchmark.csv`` (method, snr_db, accuracy, macro_f1; snr_db "clean" for the unchanged file)
and ``benchmark.png`` (accuracy vs SNR per method, the clean accuracy dashed), atomically.
"""

from __future__ import annotations

import csv
import tempfile
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from datagen.io import RESERVED_ATTRS, atomic_output, read_dataset, write_dataset
from datagen.sensor import add_noise

from .checkpoint import load_checkpoint, save_checkpoint
from .classical import CLASSICAL
from .config import METHODS, NEURAL_INPUT_OPTIONS, TrainConfig
from .envelope import ENVELOPE, envelope_model
from .estimators import classifier_class
from .fitting import log_to_stderr
from .metrics import DEFAULT_BANDS, dataset_report
from .plots import plot_benchmark
from .reports import write_json
from .training import (
    resolve_device,
    resolve_windows,
    train,
    window_dataset,
)

CLEAN = "clean"
"""The snr_db entry of the unchanged test file."""
BENCHMARK_DEFAULTS = {"input": "raw", "window": 2048, "epochs": 30}
"""`diagnosis benchmark`'s own defaults where `TrainConfig`'s differ: the values it had
before train's became the sim-to-real recipe (issue 12), so that a benchmark command line
scores as before; raw windows are the input every method of a benchmark can read (WDCNN
refuses the order input)."""

BENCHMARK_METHODS = (*METHODS, ENVELOPE)
"""The methods `benchmark` takes: the trained ones and the envelope analysis."""
TABLE_FILE, CSV_FILE, PLOT_FILE = "benchmark.md", "benchmark.csv", "benchmark.png"
"""The results directory's own files (each method also gets its run directory there)."""


def noisy_copy(source: str | Path, target: str | Path, snr_db: float, seed: int) -> Path:
    """Write `source` with white noise at `snr_db` dB per channel added to every sample
    (sample i's noise from ``default_rng([seed, i])``) to `target`; everything else is copied,
    and the root attribute ``added_snr_db`` records the level."""
    data = read_dataset(source)
    noisy = np.stack(
        [
            add_noise(signal.astype(np.float64), np.random.default_rng([seed, i]), snr_db, 0.0)
            for i, signal in enumerate(data.signals)
        ]
    )
    extra = {
        name: value
        for name, value in data.attrs.items()
        if name not in {*RESERVED_ATTRS, "label_names"}
    }
    return write_dataset(
        target,
        noisy,
        fs=data.fs,
        labels=data.labels,
        label_names=data.label_names,
        channels=data.channels,
        conditions=data.conditions,
        config_toml=data.config,
        bearing=data.bearing,
        seed=data.seed,
        extra_attrs={**extra, "added_snr_db": float(snr_db)},
    )


def _check_test_file(test: Path, train_file: Path, methods: Sequence[str], base: TrainConfig):
    """Fail before any training when the test file cannot feed a method."""
    sized, window_record = resolve_windows(base, train_file)  # as train will
    for method in methods:
        if method != ENVELOPE:
            config = replace(_method_config(sized, method), fs=window_record["fs"])
            classifier_class(method).check_input(window_dataset(test, config))


def _envelope(test: Path, train_file: Path, base: TrainConfig):
    """The envelope analysis's analytic model of `test` on the windows `base` sizes against
    `train_file`, as the trained methods read them."""
    sized, record = resolve_windows(base, train_file)
    given = {"window": base.window, "hop": base.hop}
    return envelope_model(
        test,
        window=sized.window,
        hop=sized.hop,
        rpm=record["rpm"],
        channels=base.channels,
        fs=record["fs"],
        training=given,
    )


def _method_config(base: TrainConfig, method: str) -> TrainConfig:
    """`base` for `method`: the classical models read raw windows, without noise augmentation and
    without the neural inputs' options (band, order axis)."""
    if method in CLASSICAL:
        return replace(base, model=method, input="raw", **dict.fromkeys(NEURAL_INPUT_OPTIONS))
    return replace(base, model=method)


def benchmark(
    train_file: str | Path,
    test_file: str | Path,
    methods: Sequence[str],
    snr_levels: Sequence[float],
    out: str | Path,
    base: TrainConfig,
    log=log_to_stderr,
) -> list[dict]:
    """Train every method of `methods` on `train_file` with `base`'s hyper-parameters (its
    `input` for the neural models, raw windows for the classical models) and score it on `test_file`
    clean and at each of `snr_levels` dB (module docstring). Returns the rows of
    ``benchmark.csv`` as dicts."""
    train_file, test_file, out = Path(train_file), Path(test_file), Path(out)
    unknown = [method for method in methods if method not in BENCHMARK_METHODS]
    if unknown or not methods:
        raise ValueError(f"methods {list(methods)}: allowed {', '.join(BENCHMARK_METHODS)}")
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods {list(methods)}: each method once")
    if not snr_levels:
        raise ValueError("snr: give at least one level, dB")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} is a file, not a directory")
    device = resolve_device(base.device)
    _check_test_file(test_file, train_file, methods, base)
    envelope = _envelope(test_file, train_file, base) if ENVELOPE in methods else None
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix=".noisy-", dir=out) as scratch:
        levels = [(CLEAN, test_file)] + [
            (float(snr), noisy_copy(test_file, Path(scratch) / f"snr{k}.h5", snr, base.seed))
            for k, snr in enumerate(snr_levels)
        ]
        for method in methods:
            if method == ENVELOPE:
                (out / method).mkdir(exist_ok=True)
                save_checkpoint(out / method, envelope)
                trained = envelope
            else:
                train(train_file, out / method, _method_config(base, method), log)
                trained = load_checkpoint(out / method)
            reports = []
            for level, path in levels:
                dataset = trained.dataset(path)
                proba = trained.predict_proba(dataset, device=device)
                report = dataset_report(dataset, proba, trained.label_names, DEFAULT_BANDS)
                reports.append({"snr_db": level, **report})
                rows.append(
                    {
                        "method": method,
                        "snr_db": level,
                        "accuracy": report["accuracy"],
                        "macro_f1": report["macro_f1"],
                    }
                )
                log(
                    f"{method} on {test_file.name} ({_level_name(level)}): accuracy "
                    f"{report['accuracy']:.4f}"
                )
            write_json(out / method / "reports.json", reports)
    _write_csv(rows, out / CSV_FILE)
    with atomic_output(out / TABLE_FILE) as temporary:
        temporary.write_text(markdown_table(rows) + "\n")
    plot_benchmark(rows, out / PLOT_FILE, CLEAN, title=f"trained on {train_file.name}")
    return rows


def _level_name(level) -> str:
    return CLEAN if level == CLEAN else f"{level:g} dB"


def markdown_table(rows: list[dict]) -> str:
    """Accuracy per method (rows) and level (columns: clean, then the SNRs in order)."""
    methods = list(dict.fromkeys(row["method"] for row in rows))
    levels = list(dict.fromkeys(row["snr_db"] for row in rows))
    accuracy = {(row["method"], row["snr_db"]): row["accuracy"] for row in rows}
    lines = [
        "| method | " + " | ".join(_level_name(level) for level in levels) + " |",
        "|---|" + "---:|" * len(levels),
    ]
    for method in methods:
        cells = [f"{accuracy[method, level]:.3f}" for level in levels]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _write_csv(rows: list[dict], path: Path) -> None:
    with atomic_output(path) as temporary, open(temporary, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
