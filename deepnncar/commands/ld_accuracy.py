"""`deepnncar ld-accuracy`: the lane detector's precision/recall against ground truth, beside the paper's table."""

from __future__ import annotations

import argparse
from pathlib import Path

from deepnncar.commands.common import add_config_options, config_from_args, name_list, positive_int, write_json_atomic


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("ld-accuracy", help="score the lane detector against the simulator's ground truth")
    p.add_argument(
        "--track",
        type=name_list(),
        default=["track1", "track2", "track3"],
        help="track names or paths, comma-separated (frames are split evenly)",
    )
    p.add_argument("--frames", type=positive_int, default=3000, help="frames in total (paper: 3000 images)")
    p.add_argument("--out", type=Path, help="also write the full figures as JSON here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_options(p)
    p.set_defaults(func=run)


def _acc(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f} %"


def run(args: argparse.Namespace) -> int:
    from deepnncar.commands.common import check_writable_file
    from deepnncar.config import resolve_track
    from deepnncar.lab.ld_accuracy import format_table, lane_detection_accuracy

    cfg = config_from_args(args, {})
    tracks = [resolve_track(t) for t in args.track]
    if args.out is not None:
        check_writable_file(args.out)
    result = lane_detection_accuracy(cfg, tracks, args.frames, seed=cfg.run.seed, progress=not args.quiet)
    for scheme in result["schemes"]:
        print(format_table(result, scheme))
        print()
    for name, per in result["per_track"].items():
        accs = ", ".join(f"{k} {_acc(v['accuracy'])}" for k, v in per["schemes"].items())
        print(f"{name}: {per['frames']} frames, accuracy {accs}")
    if args.out is not None:
        write_json_atomic(args.out, result)
        print(f"wrote {args.out}")
    return 0
