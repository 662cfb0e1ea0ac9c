"""`deepnncar replay RUN --web [HOST:]PORT`: play a `deepnncar up --record` run on the dashboard (docs/web.md)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from deepnncar.commands.common import add_config_options, config_from_args, positive_float

if TYPE_CHECKING:
    from deepnncar.web.params import WebParams
    from deepnncar.web.replay import ReplaySource

FLAGS = {"track": "run.track"}
POLL_S = 0.02


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("replay", help="play a recorded run (`up --record`) on the web dashboard")
    p.add_argument("run_log", type=Path, metavar="RUN", help="the file `deepnncar up --record` wrote")
    p.add_argument(
        "--web",
        nargs="?",
        const="",
        metavar="[HOST:]PORT",
        help="serve the dashboard (default 127.0.0.1:8887); without it, print what the log holds",
    )
    p.add_argument("--track", help="the run's simulated track, for the map (default: the config's run.track)")
    p.add_argument("--duration", type=positive_float, help="stop serving after S seconds (default: until Ctrl-C)")
    add_config_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import asyncio

    from deepnncar.web.dashboard import track_geometry
    from deepnncar.web.params import page_url, prepare
    from deepnncar.web.replay import ReplaySource

    cfg = config_from_args(args, FLAGS)
    static = {
        "strategy": "(recorded)",
        "hal": "sim",
        "track": cfg.run.track,
        "mode": "autonomous",
        "set_speed_mps": None,
    }
    if args.web is None:
        from deepnncar.web.replay import index_run_log

        entries = index_run_log(args.run_log)
        counts = {k: sum(e.kind == k for e in entries) for k in ("sample", "trace", "truth")}
        print(
            f"{args.run_log}: {entries[-1].t:.1f} s, {counts['sample']} frames, {counts['trace']} cycles, "
            f"{counts['truth']} truths; add --web to watch it"
        )
        return 0
    params = prepare(cfg.web, args.web)
    source = ReplaySource(
        args.run_log, cfg.actuation, cfg.lane_detection, static, track_geometry(cfg.run.track), params.jpeg_quality
    )
    banner = f"replaying {args.run_log} ({source.duration_s:.1f} s) on {page_url(params)}"
    try:
        asyncio.run(_serve(source, params, args.duration, banner))
    finally:
        source.close()
    return 0


async def _serve(source: ReplaySource, params: WebParams, duration_s: float | None, banner: str) -> None:
    import asyncio
    import logging
    import time

    from deepnncar.actors.base import make_logger
    from deepnncar.web.server import make_app, start_site

    log: logging.Logger = make_logger("replay")
    runner = await start_site(make_app(source, params, log), params)
    print(banner, flush=True)  # once the page is served
    t0 = time.monotonic()
    try:
        while duration_s is None or time.monotonic() - t0 < duration_s:
            source.advance(time.monotonic())
            await asyncio.sleep(POLL_S)
    finally:
        await runner.cleanup()
