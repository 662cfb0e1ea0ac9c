"""The simulated world's render time per frame, in one process (wall and CPU, p50 and the fastest): what the world
actor's stamp at the render's start added to every frame->actuation figure. `python render_time.py` from a tree."""

from __future__ import annotations

import statistics
import time

from deepnncar.build import build_world
from deepnncar.config import load_config
from deepnncar.lab.evaluation import RunSpec, run_config


def main() -> None:
    cfg = load_config(None)
    run_cfg = run_config(cfg, RunSpec("dw", cfg.run.speed_mps, cfg.run.track, 1))
    world = build_world(run_cfg)
    world.apply_pwm(15.0, run_cfg.actuation.speed_to_duty(cfg.run.speed_mps))
    wall, cpu = [], []
    for _ in range(150):
        world.step(1 / 30)
        t0, c0 = time.perf_counter(), time.process_time()
        world.render()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    wall, cpu = wall[20:], cpu[20:]  # warm
    print(
        f"render wall p50 {1000 * statistics.median(wall):.2f} ms, fastest {1000 * min(wall):.2f} ms; "
        f"CPU p50 {1000 * statistics.median(cpu):.2f} ms ({len(wall)} frames)"
    )


if __name__ == "__main__":
    main()
