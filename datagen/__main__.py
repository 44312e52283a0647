"""``datagen`` and ``python -m datagen``: datagen.cli's command line, imported inside a guard.

The command lines import numpy, h5py and numba (diagnosis: torch) as they load, for a second
or more before their own Ctrl-C handling (`datagen.cliutil.run_command`) is in place; the
guard turns a Ctrl-C in that time into one line and status 130 instead of a traceback of the
import machinery. This module imports nothing heavy; ``diagnosis``' entry point shares it.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable

CommandLine = Callable[[list[str] | None], int]


def guarded(prog: str, load: Callable[[], CommandLine], argv: list[str] | None) -> int:
    """``load()(argv)``: the command line `load` imports, run on `argv`; a Ctrl-C while it
    imports ends with one line on stderr and status 130 (128 + SIGINT, as `run_command`)."""
    try:
        command_line = load()
    except KeyboardInterrupt:
        print(f"{prog}: interrupted while starting", file=sys.stderr)
        return 128 + signal.SIGINT
    return command_line(argv)


def main(argv: list[str] | None = None) -> int:
    """The ``datagen`` command line (`datagen.cli.main`) on `argv` (None: sys.argv[1:])."""

    def load() -> CommandLine:
        from .cli import main as command_line

        return command_line

    return guarded("datagen", load, argv)


if __name__ == "__main__":
    sys.exit(main())
