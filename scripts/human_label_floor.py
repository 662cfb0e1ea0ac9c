"""How far the modelled person's stick (deepnncar.sim.human) is from the ideal steering on the car's current state.

Drives each track with the person for --frames frames (as `deepnncar collect --driver human` does) and prints the
MSE, in duty %^2, between their stick and the pure-pursuit steering (same aim point) on the current ground truth: the
part of the label the person's delay, lag, wobble and dead zone add (docs/lec.md, "The shipped model").

Usage: python scripts/human_label_floor.py [--frames 1800] [--seed 5]
"""

from __future__ import annotations

import argparse

import numpy as np

from deepnncar.paths import tracks_dir
from deepnncar.sim.expert import ExpertParams, PurePursuitExpert
from deepnncar.sim.human import HumanDriver, HumanParams
from deepnncar.sim.params import SimParams
from deepnncar.sim.track import load_track
from deepnncar.sim.world import World
from deepnncar.units import throttle_mps_to_duty


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=1800)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    dt = 1.0 / 30.0
    sim = SimParams()
    for name in ("track1", "track2"):
        track = load_track(tracks_dir() / f"{name}.yaml")
        world = World(track, sim, seed=0)
        hp = HumanParams()
        human = HumanDriver(track, hp, ExpertParams(), (0.25, 0.65), (10.0, 20.0), np.random.default_rng(args.seed))
        aim = PurePursuitExpert(track, ExpertParams(lookahead_m=hp.lookahead_m, lookahead_gain_s=hp.lookahead_gain_s))
        stick, ideal = [], []
        for _ in range(args.frames):
            truth = world.truth()
            stick.append(human.steering_duty(truth, dt))
            ideal.append(aim.steering_duty(truth))
            speed = human.speed_mps(truth.time_s, dt)
            world.apply_pwm(stick[-1], throttle_mps_to_duty(speed, sim.vehicle.throttle_curve))
            world.step(dt)
        s, i = np.array(stick)[60:], np.array(ideal)[60:]  # skip the first 2 s (start from rest)
        print(
            f"{name}: {len(s)} frames, MSE(stick, ideal on the current state) {np.mean((s - i) ** 2):.3f} duty%^2, "
            f"label variance {s.var():.3f}"
        )


if __name__ == "__main__":
    main()
