"""The `deepnncar` command line. Bad input is one line on stderr and exit code 2, never a traceback."""

from __future__ import annotations

import argparse
import os
import sys
from typing import NoReturn

from deepnncar import __version__
from deepnncar.errors import EXIT_USER_ERROR, UserError

COMMAND_MODULES = (
    "up",
    "eval",
    "collect",
    "train",
    "explore",
    "train_forecaster",
    "report",
    "ld_accuracy",
    "bench",
    "fog",
    "keys",
    "client",
    "calibrate",
    "replay",
    "camera_compare",
)


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the sub-command and the problem), exit code 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: {message}", file=sys.stderr)
        sys.exit(EXIT_USER_ERROR)


def command_module(command: str) -> str | None:
    """The module of a sub-command (`train-forecaster` -> `train_forecaster`), None if there is none."""
    name = command.replace("-", "_")
    return name if name in COMMAND_MODULES else None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole command line, or only `command`'s sub-parser when it names one: `deepnncar up` then imports no
    other command's module (the start-up's first phase, docs/results.md, issue 13)."""
    import importlib

    parser = OneLineParser(prog="deepnncar", description=__doc__)
    parser.add_argument("--version", action="version", version=f"deepnncar {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    only = None if command is None else command_module(command)
    for name in COMMAND_MODULES if only is None else (only,):
        importlib.import_module(f"deepnncar.commands.{name}").add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args_in = sys.argv[1:] if argv is None else argv
    if args_in[:1] == ["up"] and "numpy" not in sys.modules:
        # The supervisor does no linear algebra. With OpenBLAS held to one thread, importing numpy (the parser does)
        # starts no thread, so `up` is single-threaded until its bus opens and can fork the zygote from itself,
        # sharing its libraries with every actor (deepnncar/runtime/process_start.py). The actors had it anyway.
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    args = build_parser(args_in[0] if args_in else None).parse_args(argv)
    try:
        return int(args.func(args))
    except UserError as exc:
        print(f"deepnncar {args.command}: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"deepnncar {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
