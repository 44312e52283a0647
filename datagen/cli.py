"""The ``datagen`` command line.

COMMANDS lists one function per subcommand; each adds its subparser and sets ``run``, the
handler that takes the parsed arguments and returns the exit status. Input errors
(bad options, config or model values) are reported as one line on stderr with exit status 2;
a failed integration or an unwritable output gives status 1; Ctrl-C gives one line and
status 130; a closed stdout pipe (``datagen inspect FILE | head -1``) a quiet status 141.

Outputs (`datagen.cliutil.check_outputs`, shared with ``diagnosis``): an existing output
file is replaced only with --overwrite, an output that is one of the command's inputs (same
path, or the same file through a link) never, and an output path that is a directory is
refused, all before any work; ``compare --out`` writes a run directory as one unit
(`datagen.cliutil.run_directory`).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import __version__
from .baseline import SPEEDS
from .budget import check_budget
from .cliutil import (
    INTERRUPT,
    Interrupted,
    Parser,
    UsageError,
    check_outputs,
    compression_option,
    overwrite_option,
    run_command,
    run_directory,
    stopped_by,
)
from .config import (
    CHANNELS,
    ConfigError,
    build_spec,
    load_config,
    output_channels,
    to_toml,
)
from .faults import FAULTS, SIZE_KEYS, class_defects
from .integrator import SimulationError, simulate
from .io import (
    ResumeError,
    busy_message,
    disk_full,
    lock_holder,
    partial_path,
    partial_progress,
    write_dataset,
)
from .resources import bundled_config_names, config_path

SHORTCUTS = {
    "rpm": "operating.rpm",
    "load": "operating.load",
    "duration": "simulation.duration",
    "fs": "simulation.fs",
}
"""Options that stand for --set of a config key (so they share its validation)."""


@contextmanager
def _input_errors() -> Iterator[None]:
    """Report the config's and the model's ValueErrors (ConfigError included) as input errors."""
    try:
        yield
    except ValueError as error:
        raise UsageError(str(error)) from None


def _config_file(text: str) -> Path:
    """--config: a TOML file, or where none exists the bundled config of that name."""
    try:
        return config_path(text)
    except ConfigError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _config_option(parser: argparse.ArgumentParser, default: str) -> None:
    bundled = ", ".join(bundled_config_names())
    parser.add_argument(
        "--config",
        type=_config_file,
        metavar="TOML",
        help=f"configuration file (docs/config.md), or the name of a bundled one ({bundled}); "
        f"{default}",
    )


def run_conditions(sections: dict[str, dict], fault: str) -> dict[str, tuple[float, str]]:
    """Operating conditions of one run: speed, load and the sizes of the active defects."""
    conditions = {
        "rpm": (sections["operating"]["rpm"], "rpm"),
        "load_n": (sections["operating"]["load"], "N"),
    }
    for kind in class_defects(fault):
        for key in (SIZE_KEYS[kind], "depth"):
            conditions[f"{kind}_{key}"] = (sections[f"defects.{kind}"][key], "m")
    return conditions


def config_attrs(sections: dict[str, dict]) -> dict[str, object]:
    """Every resolved config parameter as 'section.key' -> value."""
    return {
        f"{section}.{key}": value
        for section, table in sections.items()
        for key, value in table.items()
    }


def _add_simulate(commands) -> None:
    parser = commands.add_parser(
        "simulate",
        help="simulate one run and write it as a dataset file",
        description="Simulate one run of the bearing model and write it as an HDF5 dataset "
        "(one sample). Config values: the built-in defaults, replaced by those of the --config "
        "file, then by the --set overrides in order, then by the shortcut options.",
    )
    _config_option(parser, "default: the built-in defaults")
    parser.add_argument(
        "--fault",
        required=True,
        metavar="{" + ",".join(FAULTS) + "}",
        help="defect case (compound = ball + outer race)",
    )
    for name, key in SHORTCUTS.items():
        parser.add_argument(f"--{name}", metavar="VALUE", help=f"shortcut for --set {key}=VALUE")
    _overrides_option(parser)
    parser.add_argument("--out", type=Path, required=True, help="output HDF5 file")
    parser.add_argument("--plot", type=Path, help="also write a PNG overview of the run")
    overwrite_option(parser)
    parser.set_defaults(run=_simulate)


def _simulate(args: argparse.Namespace) -> int:
    overrides = args.overrides + [
        f"{key}={getattr(args, name)}"
        for name, key in SHORTCUTS.items()
        if getattr(args, name) is not None
    ]
    check_outputs(
        [("--out", args.out), ("--plot", args.plot)], [("--config", args.config)], args.overwrite
    )
    source = str(args.config) if args.config is not None else "defaults"
    with _input_errors():
        sections = load_config(args.config, overrides)
        spec = build_spec(sections, args.fault, source)
        channels = output_channels(sections, source)
        check_budget(args.out, spec, 1, len(channels), 1)
        simulation = simulate(spec)
    rows = [CHANNELS.index(name) for name in channels]
    signals = simulation.acceleration[rows]
    write_dataset(
        args.out,
        signals[np.newaxis],
        fs=simulation.fs,
        labels=[FAULTS.index(args.fault)],
        label_names=FAULTS,
        channels=channels,
        conditions={
            name: (np.array([value]), units)
            for name, (value, units) in run_conditions(sections, args.fault).items()
        },
        config_toml=to_toml(sections),
        bearing=spec.geometry,
        seed=None,  # the model is deterministic
        extra_attrs={
            **config_attrs(sections),
            "hertz_constant": simulation.hertz_constant,
            "dt": simulation.dt,
            **{f"freq_{name}": value for name, value in simulation.frequencies.items()},
        },
    )
    written = [str(args.out)]
    if args.plot:
        from .plots import plot_run  # matplotlib only when a plot is asked for

        op = spec.operating
        title = f"{args.fault}: {spec.geometry.name}, {op.rpm:g} rpm, {op.load:g} N"
        plot_run(simulation, args.plot, title=title)
        written.append(str(args.plot))
    rms = ", ".join(
        f"{name} {np.sqrt(np.mean(row**2)):.4g}"
        for name, row in zip(channels, signals, strict=True)
    )
    seconds = signals.shape[1] / simulation.fs
    print(
        f"wrote {' + '.join(written)}: fault {args.fault}, {spec.operating.rpm:g} rpm, "
        f"{spec.operating.load:g} N, fs {simulation.fs:g} Hz, {seconds:g} s, rms {rms} m/s^2"
    )
    return 0


def _add_paper(commands) -> None:
    parser = commands.add_parser(
        "paper",
        help="regenerate the reference paper's figures",
        description="Simulate the reference paper's cases and write its figures.",
    )
    _config_option(parser, "default: the paper's case, paper_er16k")
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output directory (created if needed; its other files are left alone)",
    )
    overwrite_option(parser)
    parser.set_defaults(run=_paper)


def _paper(args: argparse.Namespace) -> int:
    from . import paper  # heavy: simulates and plots many cases

    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {str(args.out)!r} is a file, not a directory")
    if args.out.is_dir():  # refuse the figures of an earlier run without --overwrite
        check_outputs(
            [("--out", args.out / name) for name in paper.OUTPUT_FILES],
            [("--config", args.config)],
            args.overwrite,
        )
    with _input_errors():
        written = paper.generate(args.out, args.config)
    for path in written:
        print(path)
    return 0


def _overrides_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a config value (TOML syntax; bare words are strings); repeatable",
    )


def _add_generate(commands) -> None:
    parser = commands.add_parser(
        "generate",
        help="generate a labelled, randomized dataset",
        description="Generate a labelled dataset of randomized samples (docs/schema.md). "
        "Sample i depends only on the config, the seed and i. --match REAL.h5 fills in the "
        "bearing, sampling rate, speed range, channels and classes of a real dataset file "
        "(docs/config.md).",
    )
    _config_option(parser, "default: the built-in defaults (those of default)")
    parser.add_argument("--out", type=Path, required=True, help="output HDF5 file")
    parser.add_argument("--samples", type=int, help="shortcut for --set dataset.samples=N")
    parser.add_argument("--seed", type=int, help="shortcut for --set dataset.seed=S")
    parser.add_argument("--workers", type=int, help="threads (default: all cores)")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the partial file of an interrupted run of the same config, seed and "
        "sample count (another run's: an error saying what differs)",
    )
    overwrite_option(parser)
    compression_option(parser)
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler, e.g. tcp://host:8786")
    where.add_argument(
        "--dask", choices=["local"], help="run on a local Dask cluster (one worker per core)"
    )
    parser.add_argument(
        "--match",
        type=Path,
        metavar="REAL.h5",
        help="take the bearing, fs, speed range (+/- 2 %%), channels and classes of this real "
        "dataset file (diagnosis import); the --config file < --match < --set",
    )
    parser.add_argument(
        "--background",
        type=Path,
        metavar="REAL.h5",
        help="healthy-baseline mode: build every sample on a real healthy segment of this "
        "dataset file (its healthy class; same fs and bearing as the simulation): healthy "
        "samples are the segments, faulty ones add the simulated bearing (docs/config.md)",
    )
    parser.add_argument(
        "--background-recordings",
        metavar="IDS",
        help="comma-separated healthy recording ids of --background to use (default: the "
        "first half of them; a single recording is split in time); the rest is held out",
    )
    parser.add_argument(
        "--background-path",
        choices=["estimated", "drawn"],
        default="estimated",
        help="transmission path of the simulated bearing in healthy-baseline mode: an AR fit "
        "to the healthy segments (default) or the config's drawn resonances",
    )
    parser.add_argument(
        "--background-speed",
        choices=SPEEDS,
        default=SPEEDS[0],
        help="shaft speed of the samples in healthy-baseline mode: the segment's own "
        "(default) or drawn from the config's range, each real segment's shaft lines moved to "
        "it",
    )
    _overrides_option(parser)
    parser.set_defaults(run=_generate)


class _Progress:
    """The writers' progress(done, total): keeps `start`, the count the run starts from (> 0
    where it resumes), and `started`, when writing started (time.perf_counter), and shows a
    tqdm bar (samples/s and ETA) when stderr is a terminal."""

    def __init__(self):
        self.start = None
        self.started = None
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if INTERRUPT.is_set():  # a Ctrl-C that Python dropped (`_interrupts`): stop here
            raise KeyboardInterrupt
        if self.start is None:
            self.start, self.started = done, time.perf_counter()
            if sys.stderr.isatty():
                from tqdm import tqdm

                self.bar = tqdm(total=total, initial=done, unit="sample", dynamic_ncols=True)
        elif self.bar is not None:
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _generate(args: argparse.Namespace) -> int:
    from .dataset import generate_dataset

    inputs = [("--config", args.config), ("--match", args.match), ("--background", args.background)]
    partial = partial_path(args.out)
    if (pid := lock_holder(partial)) is not None:  # neither --resume nor --overwrite helps
        raise UsageError(f"--out {str(args.out)!r}: {busy_message(partial, pid)}")
    check_outputs([("--out", args.out)], inputs, args.overwrite)
    if partial.exists() and not args.resume and not args.overwrite:
        raise UsageError(
            f"--out {str(args.out)!r}: an interrupted run left {partial}; continue it with "
            "--resume, or pass --overwrite to start afresh"
        )
    recordings = None
    if args.background_recordings is not None:
        recordings = [part.strip() for part in args.background_recordings.split(",")]
        recordings = [part for part in recordings if part]
        if not recordings:
            raise UsageError("--background-recordings: expected comma-separated recording ids")
    if args.resume and partial.exists() and partial_progress(partial) is None:
        print(
            f"datagen: {partial} is unreadable (killed mid-write): starting afresh", file=sys.stderr
        )
    progress = _Progress()
    try:
        spec = generate_dataset(
            args.out,
            args.config,
            args.overrides,
            samples=args.samples,
            seed=args.seed,
            match=args.match,
            background=args.background,
            background_recordings=recordings,
            background_path=args.background_path,
            background_speed=args.background_speed,
            workers=args.workers,
            resume=args.resume,
            dask=args.scheduler or args.dask,
            progress=progress,
            compression=args.compression,
            log=print,
        )
    except ResumeError as error:
        raise UsageError(
            f"--resume: {error}; repeat the command that started it, or drop --resume and pass "
            "--overwrite to start afresh"
        ) from None
    except ValueError as error:  # the config's, --match's and --background's
        raise UsageError(str(error)) from None
    except (OSError, RuntimeError) as error:  # h5py reports a full disk as a RuntimeError
        if not disk_full(error):
            raise
        kept = partial_progress(partial)
        held = "" if kept is None else f" ({kept[0]} of {kept[1]} samples)"
        raise OSError(
            f"--out {str(args.out)!r}: no space left on the disk; the partial file {partial}"
            f"{held} is kept: free disk space, then continue with the same command and --resume"
        ) from None
    except KeyboardInterrupt:
        kept = partial_progress(partial)
        if args.scheduler or args.dask or kept is None:
            raise
        raise Interrupted(
            f"{stopped_by()}: {kept[0]} of {kept[1]} samples kept in {partial}; continue with "
            "the same command and --resume"
        ) from None
    finally:
        progress.close()
    elapsed = time.perf_counter() - progress.started
    dataset = spec.sections["dataset"]
    n_samples, seed = dataset["samples"], dataset["seed"]
    resumed = f", resumed after {progress.start}" if progress.start else ""
    print(
        f"wrote {args.out}: {n_samples} samples x {len(spec.channels)} channels x "
        f"{spec.length} points at {spec.fs:g} Hz, classes {', '.join(spec.classes)}, seed {seed}"
        f"{resumed}, {elapsed:.1f} s ({(n_samples - progress.start) / elapsed:.1f} samples/s)"
    )
    return 0


def _add_inspect(commands) -> None:
    parser = commands.add_parser(
        "inspect",
        help="summarize a dataset file",
        description="Print counts per class, condition ranges, fs, length and size of a "
        "dataset. --verify instead reads every chunk, checks its checksum and that every "
        "signal value is finite, and prints OK or names the first damaged sample (exit 2).",
    )
    parser.add_argument("file", type=Path, help="HDF5 dataset file")
    parser.add_argument(
        "--verify", action="store_true", help="read and check every chunk (all the signals)"
    )
    parser.set_defaults(run=_inspect)


def _inspect(args: argparse.Namespace) -> int:
    from .io import DatasetError, summarize, verify

    try:
        print(verify(args.file) if args.verify else summarize(args.file))
    except DatasetError as error:
        raise UsageError(str(error)) from None
    return 0


def _add_compare(commands) -> None:
    parser = commands.add_parser(
        "compare",
        help="compare a simulated dataset with a real one, class by class",
        description="Set a simulated dataset file beside a real one, class by class, on the "
        "signature features of their windows (squared envelope spectrum at the characteristic "
        "orders, kurtosis, crest factor, octave power shares, spectral shape): which features "
        "of the simulated class lie outside the real range, and one energy distance per class "
        "with a bootstrap interval over the real recordings (docs/compare.md). Prints the "
        "table; --out also writes compare.json, compare.txt and compare_<class>.png.",
    )
    parser.add_argument("sim", type=Path, metavar="SIM.h5", help="simulated dataset file")
    parser.add_argument("real", type=Path, metavar="REAL.h5", help="real dataset file")
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write the report into this run directory, as one unit when it is complete",
    )
    overwrite_option(parser, directory=True)
    parser.set_defaults(run=_compare)


def _compare(args: argparse.Namespace) -> int:
    from . import compare
    from .io import DatasetError

    inputs = [("SIM.h5", args.sim), ("REAL.h5", args.real)]
    names = []
    try:
        with contextlib.ExitStack() as stack:
            if args.out is not None:  # refused before the work where it would lose a file
                written = compare.output_names(compare.common_classes(args.sim, args.real))
                run = run_directory(args.out, written, inputs, args.overwrite, "compare")
                folder = stack.enter_context(run)
            report, orders, spectra = compare.compare(args.sim, args.real)
            print(compare.report_text(report), end="")
            if args.out is not None:
                names = [
                    path.name for path in compare.write_report(report, orders, spectra, folder)
                ]
    except (DatasetError, compare.CompareError) as error:
        raise UsageError(str(error)) from None
    for name in names:
        print(f"wrote {args.out / name}")
    return 0


COMMANDS = (_add_simulate, _add_generate, _add_inspect, _add_paper, _add_compare)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="datagen",
        description="Simulate ball-bearing vibration with localized defects (bearingsim).",
    )
    parser.add_argument("--version", action="version", version=f"bearingsim {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for add_command in COMMANDS:
        add_command(commands)
    commands.metavar = "{" + ",".join(commands.choices) + "}"  # names them in "required" errors
    return parser


def main(argv: list[str] | None = None) -> int:
    def command() -> int:
        args = build_parser().parse_args(argv)
        return args.run(args)

    return run_command("datagen", command, (SimulationError, OSError))


if __name__ == "__main__":
    sys.exit(main())
