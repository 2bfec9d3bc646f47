"""The ``talos-throw`` command line.

Each subcommand lives in a module of this package that exposes ``register(subparsers)``;
modules import the heavy parts of the project only when their command runs, so
``talos-throw --help`` stays fast and no lower layer is imported needlessly.

Every mistake ends in one line on stderr, ``PROG: error: MESSAGE``, and exit status 2, with
``PROG`` the full command (``talos-throw data report``); Ctrl-C ends in one line and status 130.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import warnings
from collections.abc import Sequence

from benchmarks.cli import bench, codec, data, learn, throw
from benchmarks.cli.checks import did_you_mean, plain

COMMANDS = (throw, learn, data, codec, bench)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block), with "did you mean" for
    a mistyped choice; its subcommands' parsers are of this class too."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")

    def _check_value(self, action: argparse.Action, value) -> None:
        if action.choices is not None and value not in action.choices:
            choices = ", ".join(map(str, action.choices))
            hint = did_you_mean(str(value), action.choices)
            raise argparse.ArgumentError(action, f"invalid choice {value!r}{hint} (choose from {choices})")


def _subparsers(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield sub
                yield from _subparsers(sub)


def build_parser() -> argparse.ArgumentParser:
    """The ``talos-throw`` parser with every command: ``throw``, ``learn``, ``data``, ``codec``, ``bench``."""
    parser = Parser(
        prog="talos-throw",
        description="TALOS ball throwing with Cartesian DMPs: simulate, learn, benchmark.",
    )
    from throwing_env import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.register(subparsers)
    for sub in _subparsers(parser):
        sub.description = plain(sub.description)
        sub.set_defaults(prog=sub.prog)  # the innermost command's name, for its error messages
    return parser


def _close_progress_bars() -> None:
    """Close the live tqdm bars, so a message after them starts on a line of its own."""
    tqdm = sys.modules.get("tqdm.std")
    if tqdm is not None:
        for bar in list(getattr(tqdm.tqdm, "_instances", ())):
            bar.close()


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"talos-throw: warning: {' '.join(str(message).split())}", file=file or sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``talos-throw`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status.

    0 on success; 2 for a usage mistake or a ``ValueError``/``FileNotFoundError`` of the work,
    printed as one line ``talos-throw ...: error: ...`` without a traceback; 130 on Ctrl-C, with
    "rerun the same command to resume" where the command resumes. A closed output pipe ends
    quietly with 0. Warnings are one line each."""
    with warnings.catch_warnings():
        warnings.showwarning = _one_line_warning
        # A command names a -v2 id only when asked to (`--env ...-v2`, `bench gap --version 2`,
        # to reproduce a v2 result): Gymnasium's note that a -v3 exists would read as a mistake.
        warnings.filterwarnings("ignore", r".*The environment throwing/\w+-v2 is out of date")
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    prog, resumable = "talos-throw", False
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        args = build_parser().parse_args(argv)
        args.command_line = shlex.join(["talos-throw", *argv])  # who holds an output folder
        prog, resumable = args.prog, getattr(args, "resumable", False)
        return int(args.handler(args) or 0)
    except KeyboardInterrupt:
        _close_progress_bars()
        hint = "; rerun the same command to resume" if resumable else ""
        print(f"{prog}: interrupted{hint}", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError) as error:
        _close_progress_bars()
        message = " ".join(str(error).split())  # one line, whatever the message
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`talos-throw ... | head -1`): not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0
