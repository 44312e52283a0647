"""The ``datagen`` command line.

COMMANDS lists one function per subcommand; each adds its subparser and sets ``run``, the
handler that takes the parsed arguments and returns the exit status. Input errors
(bad options, config or model values) are reported as one line on stderr with exit status 2;
a failed integration or an unwritable output gives status 1; Ctrl-C gives one line and
status 130; a closed stdout pipe (``datagen inspect FILE | head -1``) a quiet status 141.

Outputs (`check_outputs`, shared with ``diagnosis``): an existing output file is replaced only
with --overwrite, an output that is one of the command's inputs (same path, or the same file
through a link) never, and an output path that is a directory is refused, all before any work.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import __version__
from .config import (
    CHANNELS,
    FAULT_DEFECTS,
    FAULTS,
    build_setup,
    load_config,
    parse_override,
    to_toml,
)
from .integrator import SimulationError
from .io import (
    COMPRESSIONS,
    DEFAULT_COMPRESSION,
    ResumeError,
    partial_path,
    partial_progress,
    write_dataset,
)

SHORTCUTS = {
    "rpm": "operating.rpm",
    "load": "operating.load",
    "duration": "simulation.duration",
    "fs": "simulation.fs",
}
"""Options that stand for --set of a config key (so they share its validation)."""
DEFECT_SIZE_KEYS = ("width", "diameter", "depth")  # defect-section keys recorded as conditions, m


class UsageError(Exception):
    """Bad command-line input: reported on one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    # Raise instead of printing usage and exiting, so every input error gets the same one-line
    # report from main().
    def error(self, message):
        raise UsageError(message)


@contextmanager
def _input_errors() -> Iterator[None]:
    """Report the config's and the model's ValueErrors (ConfigError included) as input errors."""
    try:
        yield
    except ValueError as error:
        raise UsageError(str(error)) from None


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with what was kept (its message): reported on one line, exit status 130."""


def _check_directory_exists(path: Path, option: str) -> None:
    if not path.resolve().parent.is_dir():
        raise UsageError(f"{option} {str(path)!r}: directory {str(path.parent)!r} does not exist")


Paths = Iterable[tuple[str, Path | None]]
"""(option, path) pairs; a None path (an option not given) is skipped."""


def overwrite_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing output file (never one of the command's inputs)",
    )


def _same_file(a: Path, b: Path) -> bool:
    """Whether `a` and `b` name one file: the same path after resolving symbolic links, or
    one inode (a hard link)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist
        return a.resolve() == b.resolve()


def check_outputs(outputs: Paths, inputs: Paths, overwrite: bool) -> None:
    """Refuse, before any work, output files that would lose a file: one whose directory does
    not exist or that is a directory, one that is one of `inputs` (even with `overwrite`),
    two outputs naming one file, and an existing one unless `overwrite`."""
    outputs = [(option, path) for option, path in outputs if path is not None]
    inputs = [(option, path) for option, path in inputs if path is not None]
    for number, (option, path) in enumerate(outputs):
        _check_directory_exists(path, option)
        if path.is_dir():
            raise UsageError(f"{option} {str(path)!r} is a directory; expected a file name")
        for other, source in inputs:
            if _same_file(path, source):
                raise UsageError(
                    f"{option} {str(path)!r} is the input {other} {str(source)!r}: name another "
                    "file (--overwrite never replaces an input)"
                )
        for other, earlier in outputs[:number]:
            if _same_file(path, earlier):
                raise UsageError(f"{option} and {other} name the same file {str(path)!r}")
        if os.path.lexists(path) and not overwrite:
            raise UsageError(f"{option} {str(path)!r} exists; pass --overwrite to replace it")


def check_run_directory(out: Path, written: Iterable[str], inputs: Paths) -> None:
    """Refuse a run directory `out` that is a file, or whose files the command writes
    (`written`: names relative to `out`, files or directories) include one of `inputs`. An
    existing run directory is fine: the command replaces the files it writes there."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {str(out)!r} is a file, not a run directory")
    for name in written:
        target = out / name
        for option, source in inputs:
            if source is not None and (
                _same_file(source, target) or target.resolve() in source.resolve().parents
            ):
                raise UsageError(
                    f"--out {str(out)!r}: writing {str(target)!r} would replace the input "
                    f"{option} {str(source)!r}; choose another run directory"
                )


def _config_option(parser: argparse.ArgumentParser, default: str) -> None:
    parser.add_argument(
        "--config",
        type=Path,
        metavar="TOML",
        help=f"configuration file (docs/config.md); {default}",
    )


def run_conditions(sections: dict[str, dict], fault: str) -> dict[str, tuple[float, str]]:
    """Operating conditions of one run: speed, load and the sizes of the active defects."""
    conditions = {
        "rpm": (sections["operating"]["rpm"], "rpm"),
        "load_n": (sections["operating"]["load"], "N"),
    }
    for kind in FAULT_DEFECTS[fault]:
        for key, value in sections[f"defects.{kind}"].items():
            if key in DEFECT_SIZE_KEYS:
                conditions[f"{kind}_{key}"] = (value, "m")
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
        setup = build_setup(sections, args.fault, source)
        simulation = setup.run()
    rows = [CHANNELS.index(name) for name in setup.channels]
    signals = simulation.acceleration[rows]
    write_dataset(
        args.out,
        signals[np.newaxis],
        fs=simulation.fs,
        labels=[FAULTS.index(setup.fault)],
        label_names=FAULTS,
        channels=setup.channels,
        conditions={
            name: (np.array([value]), units)
            for name, (value, units) in run_conditions(sections, setup.fault).items()
        },
        config_toml=to_toml(sections),
        bearing=setup.geometry,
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

        op = setup.operating
        title = f"{setup.fault}: {setup.geometry.name}, {op.rpm:g} rpm, {op.load:g} N"
        plot_run(simulation, args.plot, title=title)
        written.append(str(args.plot))
    rms = ", ".join(
        f"{name} {np.sqrt(np.mean(row**2)):.4g}"
        for name, row in zip(setup.channels, signals, strict=True)
    )
    seconds = signals.shape[1] / simulation.fs
    print(
        f"wrote {' + '.join(written)}: fault {setup.fault}, {setup.operating.rpm:g} rpm, "
        f"{setup.operating.load:g} N, fs {simulation.fs:g} Hz, {seconds:g} s, rms {rms} m/s^2"
    )
    return 0


def _add_paper(commands) -> None:
    parser = commands.add_parser(
        "paper",
        help="regenerate the reference paper's figures",
        description="Simulate the reference paper's cases and write its figures.",
    )
    _config_option(parser, "default: the paper's case (configs/paper_er16k.toml)")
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


def _compression_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--compression",
        choices=COMPRESSIONS,
        default=DEFAULT_COMPRESSION,
        help=f"signal compression (default {DEFAULT_COMPRESSION}, read by every HDF5 tool); "
        "lzf writes faster but only h5py reads it (docs/schema.md)",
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
    _config_option(parser, "default: the built-in defaults (configs/default.toml)")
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
    _compression_option(parser)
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
    _overrides_option(parser)
    parser.set_defaults(run=_generate)


def _baseline(args: argparse.Namespace, spec):
    """The healthy baseline of --background for `spec` (its fs, bearing, channels, length)."""
    from .baseline import load_healthy_baseline

    if not args.background.is_file():
        raise UsageError(f"--background {args.background}: no such file")
    wanted = None
    if args.background_recordings is not None:
        wanted = [part.strip() for part in args.background_recordings.split(",") if part.strip()]
        if not wanted:
            raise UsageError("--background-recordings: expected comma-separated recording ids")
    return load_healthy_baseline(
        args.background,
        spec.fs,
        spec.nominal.geometry,
        spec.channels,
        spec.length,
        wanted,
        args.background_path,
    )


class _Progress:
    """The writers' progress(done, total): keeps `start`, the count the run starts from (> 0
    where it resumes), and shows a tqdm bar (samples/s and ETA) when stderr is a terminal."""

    def __init__(self):
        self.start = None
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if INTERRUPT.is_set():  # a Ctrl-C that Python dropped (`_interrupts`): stop here
            raise KeyboardInterrupt
        if self.start is None:
            self.start = done
            if sys.stderr.isatty():
                from tqdm import tqdm

                self.bar = tqdm(total=total, initial=done, unit="sample", dynamic_ncols=True)
        elif self.bar is not None:
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _generate(args: argparse.Namespace) -> int:
    from .dataset import default_workers, write_on_dask, write_range
    from .generator import dataset_spec, with_baseline
    from .match import as_overrides, describe, matched

    overrides = list(args.overrides)
    if args.samples is not None:
        overrides.append(f"dataset.samples={args.samples}")
    if args.seed is not None:
        overrides.append(f"dataset.seed={args.seed}")
    workers = args.workers if args.workers is not None else default_workers()
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    inputs = [("--config", args.config), ("--match", args.match), ("--background", args.background)]
    check_outputs([("--out", args.out)], inputs, args.overwrite)
    partial = partial_path(args.out)
    on_dask = bool(args.scheduler or args.dask)
    if args.resume and on_dask:
        raise UsageError("--resume continues a local run; it cannot be combined with Dask")
    if partial.exists() and not args.resume and not args.overwrite:
        raise UsageError(
            f"--out {str(args.out)!r}: an interrupted run left {partial}; continue it with "
            "--resume, or pass --overwrite to start afresh"
        )
    source = str(args.config) if args.config is not None else "defaults"
    if args.match is not None:
        source += f" with --match {args.match}"
    with _input_errors():
        # precedence: the --config file < --match < --set
        match = matched(args.match, load_config(args.config)) if args.match else {}
        spec = dataset_spec(load_config(args.config, as_overrides(match) + overrides), source)
        if args.background is not None:
            spec = with_baseline(spec, _baseline(args, spec))
        elif args.background_recordings is not None:
            raise UsageError("--background-recordings needs --background REAL.h5")
    if match:
        replaced = ["{}.{}".format(*parse_override(text)[:2]) for text in args.overrides]
        print(describe(args.match, match, replaced))
    dataset = spec.sections["dataset"]
    n_samples, seed = dataset["samples"], dataset["seed"]
    if args.resume and partial.exists() and partial_progress(partial) is None:
        print(
            f"datagen: {partial} is unreadable (killed mid-write): starting afresh", file=sys.stderr
        )
    started = time.perf_counter()
    progress = _Progress()
    try:
        if on_dask:
            from dask.distributed import Client

            if args.scheduler:
                client = Client(args.scheduler)
            else:  # a local cluster of the client's own, closed with it
                client = Client(n_workers=workers, threads_per_worker=1, dashboard_address=":0")
            with client:
                write_on_dask(
                    spec, args.out, seed, client, progress=progress, compression=args.compression
                )
        else:
            write_range(
                spec,
                args.out,
                seed,
                0,
                n_samples,
                workers=workers,
                resume=args.resume,
                progress=progress,
                compression=args.compression,
            )
    except ResumeError as error:
        raise UsageError(
            f"--resume: {error}; repeat the command that started it, or drop --resume and pass "
            "--overwrite to start afresh"
        ) from None
    except KeyboardInterrupt:
        kept = partial_progress(partial)
        if on_dask or kept is None:
            raise
        raise Interrupted(
            f"interrupted: {kept[0]} of {kept[1]} samples kept in {partial}; continue with the "
            "same command and --resume"
        ) from None
    finally:
        progress.close()
    elapsed = time.perf_counter() - started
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


COMMANDS = (_add_simulate, _add_generate, _add_inspect, _add_paper)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="datagen",
        description="Simulate ball-bearing vibration with localized defects (bearingsim).",
    )
    parser.add_argument("--version", action="version", version=f"bearingsim {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for add_command in COMMANDS:
        add_command(commands)
    commands.metavar = "{" + ",".join(commands.choices) + "}"  # names them in "required" errors
    return parser


def report_error(prog: str, error: Exception, status: int) -> int:
    """Print `error` as one line `<prog>: error: ...` on stderr; return the exit `status`."""
    message = " ".join(str(error).splitlines())
    print(f"{prog}: error: {message}", file=sys.stderr)
    return status


INTERRUPT = threading.Event()
"""Set by Ctrl-C while a command runs (`_interrupts`); long loops check it between steps."""


@contextmanager
def _interrupts() -> Iterator[None]:
    """Ctrl-C raises KeyboardInterrupt as usual and also sets INTERRUPT: Python drops a
    KeyboardInterrupt raised while a weakref callback or __del__ runs (printing "Exception
    ignored in ..." and carrying on), and the flag lets the next checkpoint stop instead.
    Those dropped reports are silenced: the command's own line says it was interrupted."""
    INTERRUPT.clear()
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):  # signals are the main thread's; an ignored SIGINT stays ignored
        yield
        return

    def on_sigint(signum, frame):
        INTERRUPT.set()
        signal.default_int_handler(signum, frame)

    def unraisable(report):
        if not issubclass(report.exc_type, KeyboardInterrupt):
            hook(report)

    hook = sys.unraisablehook
    signal.signal(signal.SIGINT, on_sigint)
    sys.unraisablehook = unraisable
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.unraisablehook = hook


def run_command(prog: str, command: Callable[[], int], failures: tuple[type, ...]) -> int:
    """The exit status of `command` (a CLI's parse-and-run), each error reported on one line:
    UsageError 2, `failures` 1, Ctrl-C 130 (an `Interrupted` says what was kept); a reader
    that closed stdout (``| head``) ends the command quietly with 141 (128 + SIGPIPE)."""
    try:
        with _interrupts():
            status = command()
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return status
    except UsageError as error:
        return report_error(prog, error, 2)
    except BrokenPipeError:
        # nothing more can be shown; the interpreter's own flush at exit must not complain
        with contextlib.suppress(OSError, ValueError):  # (a stdout without a descriptor)
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt as interrupt:
        print(f"{prog}: {str(interrupt) or 'interrupted'}", file=sys.stderr)
        return 130
    except failures as error:
        return report_error(prog, error, 1)


def main(argv: list[str] | None = None) -> int:
    def command() -> int:
        args = build_parser().parse_args(argv)
        return args.run(args)

    return run_command("datagen", command, (SimulationError, OSError))


if __name__ == "__main__":
    sys.exit(main())
