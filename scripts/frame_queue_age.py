"""The frame age the paper's car's camera path gives each controller set, from the measured pipeline times.

Replays each column of data/real-car/pipeline.csv (T_R per cycle, measured on the real DeepNNCar,
scope-lab-vu/deep-nn-car) through the paper's car's camera path (deepnncar/sim/latency.py capture_queue_frame_ages)
and prints the age of the frame each cycle starts on, plus the exposure and USB transfer (--base-s,
docs/simulator.md "Latency"). --capture-path actors: the authors' Autonomous.py (a camera thread, a one-slot queue,
the buffer actor holding one frame); direct: the pipeline's loop reads the camera itself (their single-process
driving server; docs/simulator.md "Fifth pass"). --buffers: the driver buffers as the model counts them (4, or 5
with OpenCV 3's copy-and-requeue). Both default to the configured world's and apply to the --lockstep runs too.
The data-collection mode (Webcam.py) read the camera in a loop faster than the camera, so its frames were only
--base-s old.

With --lockstep SECONDS it also runs each strategy that long in the lockstep simulator on the world as configured
(configs/default.yaml, track 1, --speed) and prints the ages its frames were charged (World.last_frame_age_s).

Usage: python scripts/frame_queue_age.py [--buffers N] [--capture-path actors|direct] [--base-s 0.05]
       [--no-buffer-actor] [--out J] [--lockstep 20 --speed 0.45 --strategies cv,lec,fw,dw,simplex]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from deepnncar.config import load_config
from deepnncar.paths import project_root
from deepnncar.sim.latency import capture_queue_frame_ages, load_pipeline_times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--buffers", type=int, help="sim.world.capture_buffers (default: the configured world's)")
    ap.add_argument("--base-s", type=float, default=0.05, help="exposure (half of ~30 ms) + USB transfer (~33 ms)")
    ap.add_argument("--capture-path", choices=("actors", "direct"), help="sim.world.capture_path (default: configured)")
    ap.add_argument("--no-buffer-actor", action="store_true", help="the pipeline takes the queued frame at its tick")
    ap.add_argument("--out", type=Path, help="also write the figures as JSON here")
    ap.add_argument("--lockstep", type=float, default=0.0, help="also run each strategy this long (simulated s)")
    ap.add_argument("--speed", type=float, default=0.45, help="set speed of the --lockstep runs (m/s)")
    ap.add_argument("--strategies", default="cv,lec,fw,dw,simplex", help="strategies of the --lockstep runs")
    a = ap.parse_args()
    world = load_config().sim.world
    a.buffers = world.capture_buffers if a.buffers is None else a.buffers
    a.capture_path = world.capture_path if a.capture_path is None else a.capture_path
    if a.buffers < 2:
        ap.error("--buffers: at least 2")
    columns = load_pipeline_times(project_root() / "data" / "real-car" / "pipeline.csv")
    out = {
        "buffers": a.buffers,
        "capture_path": a.capture_path,
        "base_s": a.base_s,
        "buffer_actor": not a.no_buffer_actor,
        "columns": {},
    }
    print(f"{'column':10s} {'T_R mean':>9s} {'age mean':>9s} {'p10':>6s} {'p50':>6s} {'p90':>6s} {'p99':>6s}  (s)")
    for name, t_r_ms in columns.items():
        ages = capture_queue_frame_ages(
            t_r_ms / 1000.0, a.buffers, buffer_actor=not a.no_buffer_actor, camera_thread=a.capture_path == "actors"
        )
        ages = ages[20:] + a.base_s
        q = np.percentile(ages, [10, 50, 90, 99])
        out["columns"][name] = {
            "t_r_mean_s": round(float(t_r_ms.mean()) / 1000.0, 4),
            "age_mean_s": round(float(ages.mean()), 4),
            **{f"age_p{p}_s": round(float(v), 4) for p, v in zip((10, 50, 90, 99), q, strict=True)},
        }
        print(f"{name:10s} {t_r_ms.mean() / 1000:9.3f} {ages.mean():9.3f} " + " ".join(f"{v:6.3f}" for v in q))
    if a.lockstep:
        out["lockstep"] = {"seconds": a.lockstep, "speed_mps": a.speed, "strategies": {}}
        for strategy in a.strategies.split(","):
            world_keys = {"sim.world.capture_buffers": a.buffers, "sim.world.capture_path": a.capture_path}
            ages = lockstep_ages(strategy, a.speed, a.lockstep, world_keys)[20:]
            q = np.percentile(ages, [10, 50, 90, 99])
            out["lockstep"]["strategies"][strategy] = {
                "cycles": len(ages),
                "age_mean_s": round(float(ages.mean()), 4),
                **{f"age_p{p}_s": round(float(v), 4) for p, v in zip((10, 50, 90, 99), q, strict=True)},
            }
            print(f"lockstep {strategy:8s} {'':9s} {ages.mean():9.3f} " + " ".join(f"{v:6.3f}" for v in q))
    if a.out:
        a.out.write_text(json.dumps(out, indent=2) + "\n")


def lockstep_ages(strategy: str, speed: float, seconds: float, world_keys: dict[str, object]) -> np.ndarray:
    """The frame age of each cycle of one lockstep run on the configured world (after its first 20 cycles)."""
    from deepnncar.build import build_cycle, build_world
    from deepnncar.config import load_config
    from deepnncar.lab.lockstep import build_lockstep

    cfg = load_config(overrides={"run.strategy": strategy, "run.speed_mps": speed, "run.track": "track1", **world_keys})
    world = build_world(cfg)
    ages: list[float] = []

    def on_cycle(_record: object) -> None:
        assert world.last_frame_age_s is not None
        ages.append(world.last_frame_age_s)

    build_lockstep(cfg, world, build_cycle(cfg)).run(None, seconds, on_cycle, keep_records=False)
    return np.asarray(ages)


if __name__ == "__main__":
    main()
