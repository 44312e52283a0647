"""The torch-free part of the ``diagnosis`` command line: ``diagnosis import`` (file conversion,
`diagnosis.importers`) and the input errors every diagnosis command reports.

``diagnosis import`` needs NumPy, SciPy and h5py only: `main` parses and runs it without
loading `diagnosis.cli`, which imports torch as it loads (``diagnosis.__main__`` sends the
import command here); `diagnosis.cli` adds the same subcommand (`add_import`) to its parser.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from datagen import __version__
from datagen.cliutil import (
    Parser,
    UsageError,
    check_outputs,
    compression_option,
    overwrite_option,
    run_command,
)

from . import importers


@contextmanager
def input_errors() -> Iterator[None]:
    """Report ValueErrors (DatasetError and CheckpointError included) and missing input files
    as input errors."""
    try:
        yield
    except (ValueError, FileNotFoundError) as error:
        raise UsageError(_original_message(error)) from None


def _original_message(error: Exception) -> str:
    """The message of `error`; of an error raised in a DataLoader worker (e.g. a damaged
    sample), which torch raises again with the worker's traceback as its message, the
    original message (the traceback's last line, after the exception's name)."""
    text = str(error)
    if text.startswith("Caught ") and "Original Traceback" in text:
        last = text.rstrip().splitlines()[-1]
        return last.split(": ", 1)[-1]
    return text


def add_import(commands) -> None:
    parser = commands.add_parser(
        "import",
        help="convert real measured data (CWRU, MFPT, your own via a CSV manifest) into a "
        "dataset file",
        description="Read the source files (a CWRU or MFPT directory, or the recordings a CSV "
        "manifest lists), convert the signals to m/s^2, cut "
        "them into samples of --length points and write one dataset file; the condition "
        "'recording' keeps each file's id (split with --split by-condition "
        "--split-condition recording --split-bins 0). A bad file is an error naming it, "
        "and nothing is written.",
    )
    sources = parser.add_subparsers(dest="source", required=True)
    cwru = sources.add_parser(
        "cwru",
        help="CWRU Bearing Data Center 12 kHz drive-end .mat files",
        description="Every *.mat file of DIR (12k_Drive_End_<B|IR|OR><mils>[@<clock>]_<hp>_"
        "<no>.mat, normal_<hp>_<no>.mat): the drive-end signal X<nnn>_DE_time at 12 kHz, "
        "labels healthy/inner/outer/ball, conditions rpm, load_hp, fault_size_in, clock, "
        "recording (the file number).",
    )
    cwru.add_argument(
        "--normal-fs",
        type=float,
        default=importers.CWRU_NORMAL_FS,
        help=f"rate of the normal_* files, Hz (default {importers.CWRU_NORMAL_FS:g}: the "
        "public normal baseline is a 48 kHz recording); they are resampled to 12 kHz",
    )
    mfpt = sources.add_parser(
        "mfpt",
        help="MFPT Society bearing fault .mat files",
        description="Every *.mat file under DIR (<InnerRaceFault|OuterRaceFault>_vload_<k>"
        ".mat, subfolders included): bearing.gs at bearing.sr, labels inner/outer, "
        "conditions rpm, load_lbs, recording (1, 2, ... in path order).",
    )
    for sub, run in ((cwru, _import_cwru), (mfpt, _import_mfpt)):
        sub.add_argument("directory", type=Path, metavar="DIR", help="directory of .mat files")
        sub.add_argument("--out", type=Path, required=True, help="dataset file (HDF5)")
        sub.add_argument(
            "--length", type=int, help="points per sample (default: 1 s at the file's rate)"
        )
        overwrite_option(sub)
        compression_option(sub)
        sub.set_defaults(run=run, threads=None)
    _add_import_manifest(sources)
    sources.metavar = "{" + ",".join(sources.choices) + "}"


def _add_import_manifest(sources) -> None:
    """``import manifest``: the user's own recordings listed in a CSV file."""
    manifest = sources.add_parser(
        "manifest",
        help="your own recordings (.mat, .npy, .csv, .wav; .tdms, .uff with the daq extra) "
        "listed in a CSV file",
        description="Every row of FILE.csv is one recording. Columns: path (relative to the "
        "CSV's folder), label (healthy/inner/outer/ball or an alias: normal, inner race, ir, "
        "outer race, or, b, rolling element...; empty or 'unknown' where nobody knows: stored "
        "as the label 'unknown': predict and transfer give verdicts for its recordings, no "
        "score), fs (Hz, the same on every row; may be empty for .wav/.tdms/.uff, which state "
        "their rate), rpm; optional: variable (.mat, v5 or v7.3), column (.csv: header name or "
        "0-based index), channel (0-based, multi-channel .mat/.npy/.wav; .tdms/.uff: the "
        "channel's name or 0-based index), recording (an integer or a text id "
        "such as B_1000, default the row number; the files of rows sharing an id are joined "
        "into one recording), units (m/s^2, the default, or g; WAV integer PCM is first scaled to "
        "[-1, 1]; a .tdms/.uff channel's own unit is used), sensitivity (units per stored value: "
        "required for integer counts) and bearing (a catalogue name, e.g. 6205; or --bearing). "
        "LabVIEW .tdms and UFF type-58 .uff/.unv files need the daq extra "
        f"({importers.INSTALL_DAQ}). Header names in any "
        "case, ',' or ';' between cells, UTF-8 with or without a byte order mark. A bad row "
        "(also a constant signal, or one file listed twice) is an error naming the row and "
        "its file, and nothing is written.",
    )
    manifest.add_argument("manifest", type=Path, metavar="FILE.csv", help="the manifest")
    manifest.add_argument("--out", type=Path, required=True, help="dataset file (HDF5)")
    overwrite_option(manifest)
    manifest.add_argument(
        "--length", type=int, help="points per sample (default: 1 s at the rows' rate)"
    )
    manifest.add_argument(
        "--bearing", metavar="NAME", help="catalogue bearing where no row has a bearing column"
    )
    compression_option(manifest)
    manifest.set_defaults(run=_import_manifest, threads=None)


def _import_done(args: argparse.Namespace, write, inputs) -> int:
    check_outputs([("--out", args.out)], inputs, args.overwrite)
    if args.length is not None and args.length < 1:
        raise UsageError(f"--length must be >= 1, got {args.length}")
    with input_errors():
        path = write()
    print(importers.summary_line(path), file=sys.stderr)
    return 0


def _mat_inputs(directory: Path) -> list[tuple[str, Path]]:
    """The .mat files under `directory` (subfolders included): a cwru or mfpt import's inputs."""
    return (
        [("DIR", path) for path in sorted(directory.rglob("*.mat"))] if directory.is_dir() else []
    )


def _import_cwru(args: argparse.Namespace) -> int:
    return _import_done(
        args,
        lambda: importers.import_cwru(
            args.directory,
            args.out,
            length=args.length,
            normal_fs=args.normal_fs,
            compression=args.compression,
        ),
        _mat_inputs(args.directory),
    )


def _import_mfpt(args: argparse.Namespace) -> int:
    return _import_done(
        args,
        lambda: importers.import_mfpt(
            args.directory, args.out, length=args.length, compression=args.compression
        ),
        _mat_inputs(args.directory),
    )


def _import_manifest(args: argparse.Namespace) -> int:
    with input_errors():  # every file it lists is an input too
        listed = importers.manifest_files(args.manifest)
    return _import_done(
        args,
        lambda: importers.import_manifest(
            args.manifest,
            args.out,
            length=args.length,
            bearing_name=args.bearing,
            compression=args.compression,
        ),
        [("FILE.csv", args.manifest), *((f"FILE.csv row {n}", path) for n, path in listed)],
    )


def main(argv: list[str] | None = None) -> int:
    """``diagnosis import ...`` (`argv`: the arguments, ``import`` first), as `diagnosis.cli`
    runs it, without torch."""

    def command() -> int:
        parser = Parser(prog="diagnosis")
        parser.add_argument("--version", action="version", version=f"bearingsim {__version__}")
        add_import(parser.add_subparsers(dest="command", required=True))
        args = parser.parse_args(argv)
        return args.run(args)

    return run_command("diagnosis", command, (OSError,))
