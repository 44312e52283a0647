"""The ``datagen`` command line.

COMMANDS lists one function per subcommand; each adds its subparser and sets ``run``, the
handler that takes the parsed arguments and returns the exit status. Input errors
(bad options, config or model values) are reported as one line on stderr with exit status 2;
a failed integration or an unwritable output gives status 1.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator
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
from .io import COMPRESSIONS, DEFAULT_COMPRESSION, write_dataset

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


def _check_directory_exists(path: Path, option: str) -> None:
    if not path.resolve().parent.is_dir():
        raise UsageError(f"{option} {str(path)!r}: directory {str(path.parent)!r} does not exist")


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
    parser.set_defaults(run=_simulate)


def _simulate(args: argparse.Namespace) -> int:
    overrides = args.overrides + [
        f"{key}={getattr(args, name)}"
        for name, key in SHORTCUTS.items()
        if getattr(args, name) is not None
    ]
    outputs = [("--out", args.out)] + ([("--plot", args.plot)] if args.plot else [])
    for option, path in outputs:
        _check_directory_exists(path, option)
    if args.plot and args.plot.resolve() == args.out.resolve():
        raise UsageError(f"--plot and --out name the same file {str(args.out)!r}")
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
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.set_defaults(run=_paper)


def _paper(args: argparse.Namespace) -> int:
    from . import paper  # heavy: simulates and plots many cases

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
        "--resume", action="store_true", help="continue an interrupted run of the same config"
    )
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
    _check_directory_exists(args.out, "--out")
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
    started = time.perf_counter()
    progress = _Progress()
    try:
        if args.scheduler or args.dask:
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


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except UsageError as error:
        return report_error("datagen", error, 2)
    except (SimulationError, OSError) as error:
        return report_error("datagen", error, 1)


if __name__ == "__main__":
    sys.exit(main())
