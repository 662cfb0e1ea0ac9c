"""Benchmark the simulator: frames/s and per-frame ms (p50/p99) of World.render() and of World.step(1/30), and the
mean CPU ms of each (time.process_time: steadier than the wall clock on a loaded machine).

Usage: python scripts/bench_render.py [--track configs/tracks/track1.yaml] [--frames 600] [--save /tmp/frame.png]
       [--set render.clip_order=after_blur ...]   (SimParams keys, e.g. docs/simulator.md "Sixth pass")
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pydantic import ValidationError

from deepnncar.commands.common import parse_set
from deepnncar.config import format_validation_error, set_key
from deepnncar.errors import UserError
from deepnncar.paths import tracks_dir
from deepnncar.sim.expert import PurePursuitExpert
from deepnncar.sim.params import SimParams
from deepnncar.sim.track import load_track
from deepnncar.sim.world import World


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--track", type=Path, default=tracks_dir() / "track1.yaml")
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--save", type=Path, default=None, help="write the last frame here (PNG)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a SimParams key, dotted")
    args = ap.parse_args()
    try:
        raw: dict[str, Any] = {}
        for key, value in parse_set(args.set).items():
            set_key(raw, key, value)
        params = SimParams.model_validate(raw)
    except ValidationError as e:
        ap.error(f"--set: {format_validation_error(e)}")
    except UserError as e:
        ap.error(str(e))

    t0 = time.perf_counter()
    world = World(load_track(args.track), params, seed=0)
    world.render()
    print(f"world + texture build: {(time.perf_counter() - t0) * 1e3:.0f} ms")
    expert = PurePursuitExpert(world.track)
    render_s, step_s, render_cpu, step_cpu = [], [], [], []
    frame = None
    for _ in range(args.frames):
        world.apply_pwm(expert.steering_duty(world.truth()), 15.60)
        a, a_cpu = time.perf_counter(), time.process_time()
        world.step(1 / 30)
        b, b_cpu = time.perf_counter(), time.process_time()
        frame = world.render()
        c, c_cpu = time.perf_counter(), time.process_time()
        step_s.append(b - a)
        render_s.append(c - b)
        step_cpu.append(b_cpu - a_cpu)
        render_cpu.append(c_cpu - b_cpu)
    for name, xs, cpu in (("render", render_s, render_cpu), ("step(1/30)", step_s, step_cpu)):
        ms = np.array(xs) * 1e3
        p50, p99 = np.percentile(ms, 50), np.percentile(ms, 99)
        print(
            f"{name:11s} {1e3 / ms.mean():8.0f} /s  p50 {p50:.3f} ms  p99 {p99:.3f} ms"
            f"  cpu mean {np.mean(cpu) * 1e3:.3f} ms"
        )
    t = world.truth()
    print(f"drove {t.distance_m:.1f} m, {t.laps} laps, {t.out_of_track} out-of-track, {t.interventions} interventions")
    if args.save is not None and frame is not None:
        cv2.imwrite(str(args.save), frame)
        print(f"saved {args.save}")


if __name__ == "__main__":
    main()
