"""The ``pantilt`` command line.

Each subcommand lives in its own module here and exposes ``register(subparsers)``; the module is imported
only to build the parser, and its heavy imports (numpy, the SDK) happen inside the handler, so
``pantilt --help`` and ``--version`` start fast. Handlers return the exit status. Bad arguments exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence
from typing import Any

from pantilt import __version__
from pantilt.errors import InputError, PantiltError

# Subcommand modules, in the order --help lists them. A module missing here is simply not offered.
SUBCOMMANDS = ("rig", "jog", "solve", "scan", "emulate", "sim", "play", "tour", "mavlink")


class UsageError(InputError):
    """A command-line argument that is not acceptable; the CLI exits with status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, taking every negative number as a value: its own rule knows ``-5`` and ``-.5`` but not ``-1e3``
    or ``-inf``, and would read ``--pan-rate -1e3`` as a missing value and an unknown option (the range check then
    names what is wrong with the number). Subcommands' parsers are of this class too (``add_subparsers`` makes
    them with ``type(self)``)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER


_NEGATIVE_NUMBER = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$|^-(?:inf|infinity|nan)$", re.IGNORECASE)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pantilt",
        description="Aim a camera on a Dynamixel pan-tilt rig, or dry-run it on emulated servos.",
    )
    parser.add_argument("--version", action="version", version=f"pantilt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"pantilt.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"pantilt.cli.{name}":
                raise  # a real import error inside the module must not be hidden
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:
        # Ctrl-C before a command had its signal guard (building the parser, importing, connecting): no traceback;
        # 130 is the shell's status for SIGINT.
        print("pantilt: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except UsageError as exc:
        parser.exit(2, f"pantilt {args.command}: error: {exc}\n")
    except InputError as exc:
        print(f"pantilt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except PantiltError as exc:
        print(f"pantilt {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # The reader went away (`pantilt status --json | head -c 20`): not an error of ours. Point stdout at
        # devnull so the interpreter's final flush does not raise again.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
