"""What the ``datagen`` and ``diagnosis`` command lines share: their parser, their checks of
output paths and the way a command's errors end it.

- `Parser`: an `argparse.ArgumentParser` whose errors raise `UsageError`, so that every input
  error gets the same one-line report;
- `check_outputs`, `check_run_directory`: refuse, before any work, outputs that would lose a
  file (an existing output file or run directory is replaced only with --overwrite, an output
  that is one of the command's inputs, same path or the same file through a link, or a run
  directory holding one, never, and an output path that is a directory is refused);
- `run_directory`: a run directory written as one unit, under a lock;
- `overwrite_option`, `compression_option`: the options of the commands that write files;
- `run_command`: runs a command and turns its errors into one line on stderr and the exit
  status: input errors 2, the command's failures 1, Ctrl-C 130, SIGTERM 143, a closed stdout
  pipe a quiet 141.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .io import (
    COMPRESSIONS,
    DEFAULT_COMPRESSION,
    NAME_MAX,
    OutputBusyError,
    atomic_directory,
)


class UsageError(Exception):
    """Bad command-line input: reported on one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An `argparse.ArgumentParser` that raises `UsageError` instead of printing the usage and
    exiting, so that every input error gets the same one-line report from `run_command`."""

    def error(self, message):
        raise UsageError(message)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with what was kept (its message): reported on one line, exit status 130."""


def _check_directory_exists(path: Path, option: str) -> None:
    """Refuse, before any work, an output the command could not create: its directory
    missing or not writable, or its name too long (the companions it writes first, partial
    and temporary files, always fit: `datagen.io.hidden_name`)."""
    directory = path.resolve().parent
    if not directory.is_dir():
        raise UsageError(f"{option} {str(path)!r}: directory {str(path.parent)!r} does not exist")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {str(path)!r}: directory {str(directory)!r} is not writable")
    if len(os.fsencode(path.name)) > NAME_MAX:
        raise UsageError(
            f"{option}: the file name is {len(os.fsencode(path.name))} bytes long; at most "
            f"{NAME_MAX} are allowed"
        )


Paths = Iterable[tuple[str, Path | None]]
"""(option, path) pairs; a None path (an option not given) is skipped."""


def overwrite_option(parser: argparse.ArgumentParser, directory: bool = False) -> None:
    """Add ``--overwrite`` (replace an existing output file, or with `directory` the run
    directory) to `parser`."""
    what = (
        "an existing run directory, once this run is complete (never one holding an input or "
        "files the command does not write)"
        if directory
        else "an existing output file (never one of the command's inputs)"
    )
    parser.add_argument("--overwrite", action="store_true", help=f"replace {what}")


def compression_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--compression`` (of the signals of a dataset file written) to `parser`."""
    parser.add_argument(
        "--compression",
        choices=COMPRESSIONS,
        default=DEFAULT_COMPRESSION,
        help=f"signal compression (default {DEFAULT_COMPRESSION}, read by every HDF5 tool); "
        "lzf writes faster but only h5py reads it (docs/schema.md)",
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
    two outputs naming one file, and an existing one unless `overwrite`.

    Parameters
    ----------
    outputs, inputs
        (option, path) pairs of the command's output files and input files.
    overwrite
        Whether an existing output file may be replaced (--overwrite).

    Raises
    ------
    UsageError
        Naming the option and the path refused.
    """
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


def check_run_directory(
    out: Path,
    written: list[str],
    inputs: Paths,
    overwrite: bool,
    command: str,
    option: str = "--out",
) -> None:
    """Refuse a run directory `out` that would lose a file: a file or a symbolic link, the
    current directory or one above it, one that holds one of `inputs`, an existing one that
    is not empty unless `overwrite`, and one that holds anything but what `command` writes
    (even with `overwrite`: it replaces the whole directory).

    Parameters
    ----------
    out
        The run directory (--out).
    written
        The names of the files or directories `command` writes in `out`.
    inputs
        (option, path) pairs of the command's inputs.
    overwrite
        Whether an existing run directory may be replaced (--overwrite).
    command
        The command's name, for the messages.
    option
        The option that names `out`, for the messages.

    Raises
    ------
    UsageError
        Naming the option and the path refused.
    """
    if out.is_symlink():
        raise UsageError(f"{option} {str(out)!r} is a symbolic link; name the directory itself")
    if out.resolve() in (Path.cwd(), *Path.cwd().parents):
        raise UsageError(f"{option} {str(out)!r} is the current directory or one above it")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {str(out)!r} is a file, not a run directory")
    for given, source in inputs:
        if source is not None and (
            _same_file(source, out) or out.resolve() in source.resolve().parents
        ):
            raise UsageError(
                f"{option} {str(out)!r} holds the input {given} {str(source)!r}, and a run "
                "replaces its whole directory; choose another run directory"
            )
    entries = sorted(entry.name for entry in out.iterdir()) if out.is_dir() else []
    if entries and not overwrite:
        raise UsageError(f"{option} {str(out)!r} exists; pass --overwrite to replace it")
    foreign = [name for name in entries if name not in written]
    if foreign:
        raise UsageError(
            f"{option} {str(out)!r} holds {', '.join(foreign)}, which {command} does not write: "
            "not replaced (--overwrite replaces a run directory as a whole); move them, or "
            f"choose another {option}"
        )


DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
"""The errors of a write that found no space (the disk, or the user's quota)."""


@contextmanager
def run_directory(
    out: Path,
    written: list[str],
    inputs: Paths,
    overwrite: bool,
    command: str,
    writes: bool = True,
    option: str = "--out",
) -> Iterator[Path]:
    """The folder a command writes its run directory `out` in, published as one unit when
    the block succeeds (`datagen.io.atomic_directory`), after `check_run_directory` (its
    arguments): before anything is created, and again under the run's lock (a run that
    ended meanwhile may have written `out`).

    A second run into `out` meanwhile, Ctrl-C and a full disk each end the command with one
    line (UsageError naming the process; `Interrupted`; an OSError naming the disk space),
    `out` left as it was; `option` names `out` in the messages. `writes` False (torchrun's
    processes but rank 0): the checks only, and the folder yielded is `out`, which the block
    must not write.
    """
    check_run_directory(out, written, inputs, overwrite, command, option)
    if not writes:
        yield out
        return
    kept = f"this run's files discarded, {out} left as it was"
    try:
        with atomic_directory(out) as folder:
            check_run_directory(out, written, inputs, overwrite, command, option)
            yield folder
    except OutputBusyError as error:
        raise UsageError(f"{option} {str(out)!r}: {error}") from None
    except KeyboardInterrupt:
        raise Interrupted(f"{stopped_by()}: {kept}") from None
    except OSError as error:
        if error.errno not in DISK_FULL:
            raise
        raise OSError(
            f"{out}: out of disk space in {out.resolve().parent} ({error.strerror}): {kept}; "
            "free some space and run again"
        ) from None


def report_error(prog: str, error: Exception, status: int) -> int:
    """Print `error` as one line `<prog>: error: ...` on stderr; return the exit `status`."""
    message = " ".join(str(error).splitlines())
    print(f"{prog}: error: {message}", file=sys.stderr)
    return status


INTERRUPT = threading.Event()
"""Set by Ctrl-C or SIGTERM while a command runs (`_interrupts`); long loops check it between
steps."""
_STOPPED_BY = [signal.SIGINT]
"""The signal that set INTERRUPT last."""


def stopped_by() -> str:
    """How the command was stopped, for its last line: 'interrupted' (Ctrl-C) or
    'terminated (SIGTERM)'."""
    return "terminated (SIGTERM)" if _STOPPED_BY[0] == signal.SIGTERM else "interrupted"


@contextmanager
def _interrupts() -> Iterator[None]:
    """Ctrl-C raises KeyboardInterrupt as usual and also sets INTERRUPT: Python drops a
    KeyboardInterrupt raised while a weakref callback or __del__ runs (printing "Exception
    ignored in ..." and carrying on), and the flag lets the next checkpoint stop instead.
    Those dropped reports are silenced: the command's own line says it was interrupted.
    SIGTERM (kill, a batch system's time limit) is taken the same way, so that it too ends
    with the line saying what was kept, and status 143 (`run_command`)."""
    INTERRUPT.clear()
    _STOPPED_BY[0] = signal.SIGINT
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):  # signals are the main thread's; an ignored SIGINT stays ignored
        yield
        return

    def on_signal(signum, frame):
        _STOPPED_BY[0] = signum
        INTERRUPT.set()
        signal.default_int_handler(signum, frame)

    def unraisable(report):
        if not issubclass(report.exc_type, KeyboardInterrupt):
            hook(report)

    hook = sys.unraisablehook
    terminate = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGINT, on_signal)
    if terminate is signal.SIG_DFL:  # a handler set by the caller stays
        signal.signal(signal.SIGTERM, on_signal)
    sys.unraisablehook = unraisable
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, terminate)
        sys.unraisablehook = hook


def run_command(prog: str, command: Callable[[], int], failures: tuple[type, ...]) -> int:
    """The exit status of `command`, each error reported on one line.

    Parameters
    ----------
    prog
        The command line's name, the prefix of its error lines.
    command
        The command line's parse-and-run, returning the exit status.
    failures
        The exception types that are the command's failures (status 1).

    Returns
    -------
    int
        The command's status, or UsageError (and OutputBusyError) 2, `failures` 1, Ctrl-C
        130 and SIGTERM 143 (an `Interrupted` says what was kept); a reader that closed
        stdout (``| head``) ends the command quietly with 141 (128 + SIGPIPE).
    """
    try:
        with _interrupts():
            status = command()
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return status
    except (UsageError, OutputBusyError) as error:
        return report_error(prog, error, 2)
    except BrokenPipeError:
        # nothing more can be shown; the interpreter's own flush at exit must not complain
        with contextlib.suppress(OSError, ValueError):  # (a stdout without a descriptor)
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt as interrupt:
        print(f"{prog}: {str(interrupt) or stopped_by()}", file=sys.stderr)
        return 128 + _STOPPED_BY[0]
    except failures as error:
        return report_error(prog, error, 1)
