"""One module per `deepnncar` sub-command.

Each module defines `add_parser(subparsers) -> None`, which adds its sub-parser and sets `func=run` on it, where
`run(args: argparse.Namespace) -> int` returns the exit code. Modules import heavy dependencies (torch above all)
inside `run`, never at import time: `deepnncar up` must not load torch.
"""
