"""`deepnncar collect`: record LEC training data in the simulator, driven by a modelled person or the expert."""

from __future__ import annotations

import argparse
from pathlib import Path

from deepnncar.commands.common import add_config_options, config_from_args, name_list, positive_int


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "collect",
        help="record a driving dataset in the simulator (human-like or expert driver)",
        description="Record frames + labels into DIR (docs/dataset.md). DIR must be new, empty, or an existing "
        "dataset of this format, which is appended to; any other non-empty folder is refused.",
    )
    p.add_argument(
        "--driver",
        choices=("human", "expert"),
        default="human",
        help="who drives: a person at the desk client (reaction delay, stick noise, uneven speed; the "
        "label is their stick) or the pure-pursuit expert on ground truth (default human)",
    )
    p.add_argument(
        "--track",
        type=name_list(),
        default=["track1", "track2"],
        help="track names or paths, e.g. track1,track2; frames are split evenly between them",
    )
    p.add_argument("--frames", type=positive_int, required=True, help="frames to record (30 per simulated second)")
    p.add_argument(
        "--speeds",
        type=float,
        nargs=2,
        default=(0.25, 0.65),
        metavar=("LOW", "HIGH"),
        help="set-speed range in m/s (default 0.25 0.65)",
    )
    p.add_argument("--out", type=Path, required=True, help="dataset folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_config_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from deepnncar.config import resolve_track
    from deepnncar.errors import UserError
    from deepnncar.lec.collect import collect

    cfg = config_from_args(args, {})
    if cfg.hal != "sim":
        raise UserError("--hal", "collect drives the simulated car only (record on the car with the desk client)")
    tracks = [resolve_track(t) for t in args.track]
    from deepnncar.speed import estimator_from

    collect(
        tracks,
        args.frames,
        args.out,
        seed=cfg.run.seed,
        speeds=tuple(args.speeds),
        progress=not args.no_progress,
        sim_params=cfg.sim,
        actuation=cfg.actuation,
        make_speed_estimator=lambda: estimator_from(cfg.opto),
        driver=args.driver,
    )
    return 0
