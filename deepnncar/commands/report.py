"""`deepnncar report`: run the paper's experiments in the lockstep simulator; write DIR/report.md, figures and
DIR/results.json, with the paper's numbers beside ours."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from deepnncar.commands.common import (
    add_config_options,
    config_from_args,
    float_list,
    int_list,
    name_list,
    positive_int,
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("report", help="the paper's experiments as a report with figures")
    p.add_argument("--out", type=Path, required=True, help="output folder (report.md, *.png, results.json)")
    p.add_argument("--quick", action="store_true", help="a CI-sized version: 1 lap, 3 speeds, track1 (minutes)")
    p.add_argument(
        "--track",
        nargs="+",
        action="extend",
        default=[],
        metavar="NAME",
        help="extra tracks (names or paths) besides track1 and track3",
    )
    p.add_argument("--tracks", type=name_list(), help="tracks to run instead of track1,track3 (comma-separated)")
    p.add_argument(
        "--strategy",
        type=name_list(("cv", "lec", "fw", "dw", "simplex")),
        help="strategies to run, comma-separated (default: all whose inputs exist)",
    )
    p.add_argument("--jobs", type=positive_int, default=2, help="worker processes for the runs (default 2)")
    p.add_argument(
        "--seeds",
        type=int_list,
        help="world seeds, one run each per strategy x speed x track "
        "(default: run.seed alone); tables and figures give mean and min-max over them",
    )
    p.add_argument("--speed", type=float_list, help="set speeds in m/s (default: the paper's 0.25-0.65)")
    p.add_argument("--laps", type=positive_int, help="laps per run (default 10; --quick 1)")
    p.add_argument(
        "--cache",
        type=Path,
        help="folder of finished runs: reused when config, code, LEC and Q-table "
        "match, so a sweep can be extended or resumed",
    )
    p.add_argument(
        "--cached-only",
        action="store_true",
        help="run nothing: build from the --cache runs alone (a partial sweep; cells with fewer seeds say n=k)",
    )
    p.add_argument("--ld-frames", type=positive_int, help="frames for the lane-detection section (default 3000)")
    p.add_argument(
        "--up-report",
        type=Path,
        nargs="+",
        action="extend",
        default=[],
        metavar="FILE",
        help="`deepnncar up --report` JSON files: the T_R section",
    )
    p.add_argument("--forecast", type=Path, help="forecast vs actual temperature (CSV/JSONL: actual_c, predicted_c)")
    p.add_argument("--monitor-log", type=Path, help="resource monitor JSON-lines log: temperature and offload state")
    p.add_argument(
        "--offload-runs",
        type=Path,
        help="per-cycle rows (CSV/JSONL: offloaded, speed_mps, pipeline_time_ms) onboard vs offloaded",
    )
    add_config_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from deepnncar.config import resolve_track
    from deepnncar.errors import UserError
    from deepnncar.report import build_report, make_plan
    from deepnncar.report.build import ALL_STRATEGIES
    from deepnncar.sim.track import load_track

    cfg = config_from_args(args, {})
    for track in [*args.track, *(args.tracks or ())]:
        load_track(resolve_track(track))  # a bad track fails now, not after an hour of runs
    for path in [*args.up_report, args.forecast, args.monitor_log, args.offload_runs]:
        if path is not None and not path.is_file():
            raise UserError(str(path), "no such file")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(str(args.out), f"cannot create: {exc.strerror}") from None
    sizes = {
        k: v
        for k, v in (
            ("seeds", tuple(args.seeds or ())),
            ("speeds", tuple(args.speed or ())),
            ("laps", args.laps),
            ("ld_frames", args.ld_frames),
            ("cache", args.cache),
            ("cached_only", args.cached_only),
            ("tracks", tuple(args.tracks or ())),
        )
        if v
    }
    if args.cached_only and args.cache is None:
        raise UserError("--cached-only", "needs --cache DIR")
    for speed in args.speed or ():
        if not 0 < speed <= 1.0:
            raise UserError("--speed", f"{speed} m/s is outside (0, 1]")
    plan = make_plan(
        args.out,
        quick=args.quick,
        extra_tracks=args.track,
        jobs=args.jobs,
        **sizes,
        strategies=tuple(args.strategy) if args.strategy else ALL_STRATEGIES,
        up_reports=tuple(args.up_report),
        forecast=args.forecast,
        monitor_log=args.monitor_log,
        offload_runs=args.offload_runs,
        command="deepnncar " + shlex.join(sys.argv[1:]),
    )
    build_report(cfg, plan)
    return 0
