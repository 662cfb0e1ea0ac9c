"""Benchmark the lockstep simulator: simulated seconds per wall second (x real time) for cv and lec on a track.

Usage: python scripts/bench_lockstep.py [--strategy cv,lec] [--track track1] [--speed 0.45] [--seconds 60]
       [--repeat 3] [--opencv-threads N] [--set KEY=VALUE ...]

Prints simulated seconds per wall second and per CPU second of the process (less sensitive to a loaded machine).
Run it side by side with an older checkout (e.g. PYTHONPATH=OLD_SRC python scripts/bench_lockstep.py) in one shell
command, alternating, so both see the same machine load; compare the ratios, not the absolute figures.
"""

from __future__ import annotations

import argparse
import time

import cv2

from deepnncar.build import build_cycle, build_world, load_lec
from deepnncar.commands.common import parse_set
from deepnncar.config import Config, load_config
from deepnncar.errors import UserError
from deepnncar.lab.evaluation import RunSpec, run_config
from deepnncar.lab.lockstep import build_lockstep


def one(
    base: Config, strategy: str, track: str, speed: float, seconds: float, lec: object | None
) -> tuple[float, float, int]:
    cfg = run_config(base, RunSpec(strategy, speed, track, 1))
    world = build_world(cfg)
    world.render()  # texture build and camera maps are start-up, not lockstep speed
    lockstep = build_lockstep(cfg, world, build_cycle(cfg, lec=lec))
    t0, c0 = time.perf_counter(), time.process_time()
    result = lockstep.run(None, seconds, keep_records=True)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return seconds / wall, seconds / cpu, len(result.records)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--strategy", default="cv,lec")
    ap.add_argument("--track", default="track1")
    ap.add_argument("--speed", type=float, default=0.45)
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--opencv-threads",
        type=int,
        default=None,
        help="OpenCV's worker threads (default: OpenCV's own choice); 1 counts the work alone, without the workers' "
        "waiting, the steadiest CPU figure on a loaded machine",
    )
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config key, dotted")
    args = ap.parse_args()
    try:
        cfg = load_config(overrides=parse_set(args.set))
    except UserError as e:
        ap.error(str(e))
    if args.opencv_threads is not None:
        cv2.setNumThreads(args.opencv_threads)
    lec = load_lec(cfg)
    for strategy in args.strategy.split(","):
        ratios, cpu_ratios = [], []
        for _ in range(args.repeat):
            ratio, cpu_ratio, cycles = one(cfg, strategy, args.track, args.speed, args.seconds, lec)
            ratios.append(ratio)
            cpu_ratios.append(cpu_ratio)
        ratios.sort()
        cpu_ratios.sort()
        mid = len(ratios) // 2
        print(
            f"{strategy:4s} {args.track} {args.speed:.2f} m/s: {ratios[mid]:6.1f} x real time "
            f"(median of {args.repeat}, min {ratios[0]:.1f}, max {ratios[-1]:.1f}); "
            f"per CPU second {cpu_ratios[mid]:6.1f} x; {cycles} cycles/run"
        )


if __name__ == "__main__":
    main()
