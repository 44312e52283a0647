"""``diagnosis`` and ``python -m diagnosis``: diagnosis.cli's command line, which needs the
diagnosis extra (torch, scikit-learn, ...). diagnosis.cli imports torch as it loads, so the
check for the extra lives here, outside it: without the extra every command says so in one
line, exit status 2. ``diagnosis import`` (file conversion) runs without the extra:
`diagnosis.importcli`, which imports no torch."""

from __future__ import annotations

import sys

from datagen.__main__ import guarded

EXTRA_MODULES = frozenset({"torch", "sklearn", "skops", "pooch", "requests"})
"""Top-level modules of the packages of pyproject.toml's diagnosis extra."""
INSTALL_EXTRA = 'pip install "bearingsim[diagnosis]"'
IMPORT = "import"
"""The command that runs without the extra (`diagnosis.importcli`)."""


def main(argv: list[str] | None = None) -> int:
    """Run ``diagnosis.cli.main(argv)`` (``diagnosis import``: `diagnosis.importcli.main`,
    without torch); a missing module of the diagnosis extra, at import or while the command
    runs, gives one line naming the extra and exit status 2, a Ctrl-C while it imports one
    line and status 130 (`datagen.__main__.guarded`)."""
    arguments = sys.argv[1:] if argv is None else argv
    command = next((text for text in arguments if not text.startswith("-")), "this command")

    def load():
        if command == IMPORT:
            from .importcli import main as run_cli
        else:
            from .cli import main as run_cli
        return run_cli

    try:
        return guarded("diagnosis", load, argv)
    except ModuleNotFoundError as error:
        if (error.name or "").partition(".")[0] not in EXTRA_MODULES:
            raise
        print(f"diagnosis: {command} needs the diagnosis extra: {INSTALL_EXTRA}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
