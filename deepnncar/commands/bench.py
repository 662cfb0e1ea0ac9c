"""`deepnncar bench --out FILE.json`: the runtime's figures in one run, with a table on the terminal."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from deepnncar.commands.common import (
    add_config_options,
    check_writable_file,
    config_from_args,
    name_list,
    positive_float,
    positive_int,
    strategy_choices,
    write_json_atomic,
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bench", help="benchmark the runtime (CPU per cycle, T_R, hops, memory, start-up, a one-process peer)"
    )
    p.add_argument("--out", type=Path, required=True, help="JSON file for the figures")
    p.add_argument("--strategy", type=name_list(strategy_choices()), default=["cv", "lec", "fw", "dw"])
    p.add_argument("--duration", type=positive_float, default=20.0, help="seconds of `up` per strategy")
    p.add_argument("--speed", type=positive_float, default=0.35, help="set speed, m/s")
    p.add_argument("--frames", type=positive_int, default=300, help="frames for the in-process timing")
    p.add_argument("--hops", type=positive_int, default=2000, help="messages of each kind for the hop timing")
    p.add_argument(
        "--start",
        type=name_list(("zygote", "spawn")),
        default=["zygote", "spawn"],
        help="process starts to compare, run alternately (runtime.process_start; the first is the headline)",
    )
    add_config_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from deepnncar.lab.bench import format_bench, run_bench

    cfg = config_from_args(args, {})
    check_writable_file(args.out)

    def progress(line: str) -> None:
        print(f"bench: {line}", file=sys.stderr, flush=True)

    result = run_bench(
        cfg, args.strategy, args.duration, args.speed, args.frames, args.hops, progress, tuple(args.start)
    )
    write_json_atomic(args.out, result)
    print(format_bench(result))
    print(f"wrote {args.out}")
    return 0
