"""Command line of the diagnosis toolkit (subcommands arrive with the diagnosis issues)."""

import sys


def main(argv=None) -> int:
    print(
        "diagnosis: no subcommands yet (train/evaluate/benchmark/predict are planned)",
        file=sys.stderr,
    )
    return 2
