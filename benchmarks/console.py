"""The ``talos-throw`` console script: :func:`benchmarks.cli.main`, imported under its Ctrl-C rule.

Importing the command line takes about half a second (numpy, the agents' registry); a Ctrl-C in
that time ends, as one in a command does, in one line and status 130 instead of a traceback."""

from __future__ import annotations

import sys


def main() -> int:
    """Import and run the command line; 130 with one line on stderr for a Ctrl-C while importing."""
    try:
        from benchmarks.cli import main as cli_main
    except KeyboardInterrupt:
        print("talos-throw: interrupted", file=sys.stderr)
        return 130
    return cli_main()
