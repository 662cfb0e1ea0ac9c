"""How far the modelled person's stick (deepnncar.sim.human) is from the ideal steering on the car's current state.

Drives each track with the person for --frames frames (as `deepnncar collect --driver human` does) and prints the
MSE, in duty %^2, between their stick and the pure-pursuit steering (same aim point) on the current ground truth: the
part of the label the person's delay, lag, wobble and dead zone add (docs/lec.md, "The shipped model").

Also prints the lag (s) at which the stick best matches the ideal steering (the cross-correlation's peak: how late the
labels are) and the rms lateral offset the person drove, with and without their anticipation (HumanParams).

Usage: python scripts/human_label_floor.py [--frames 1800] [--seed 5] [--no-anticipation] [--out J]
"""

from __future__ import annotations

import argparse
import json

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
    ap.add_argument("--no-anticipation", action="store_true", help="the person steers for the stale view as seen")
    ap.add_argument("--out", help="write the figures as JSON here")
    args = ap.parse_args()
    report = {}
    dt = 1.0 / 30.0
    sim = SimParams()
    for name in ("track1", "track2"):
        track = load_track(tracks_dir() / f"{name}.yaml")
        world = World(track, sim, seed=0)
        hp = HumanParams(anticipation=not args.no_anticipation)
        human = HumanDriver(track, hp, ExpertParams(), (0.25, 0.65), (10.0, 20.0), np.random.default_rng(args.seed))
        aim = PurePursuitExpert(track, ExpertParams(lookahead_m=hp.lookahead_m, lookahead_gain_s=hp.lookahead_gain_s))
        stick, ideal, offset = [], [], []
        for _ in range(args.frames):
            truth = world.truth()
            stick.append(human.steering_duty(truth, dt))
            ideal.append(aim.steering_duty(truth))
            offset.append(truth.lateral_offset_m)
            speed = human.speed_mps(truth.time_s, dt)
            world.apply_pwm(stick[-1], throttle_mps_to_duty(speed, sim.vehicle.throttle_curve))
            world.step(dt)
        s, i = np.array(stick)[60:], np.array(ideal)[60:]  # skip the first 2 s (start from rest)
        lags = range(0, 31)  # frames: the stick compared with the ideal k frames earlier
        mse = [float(np.mean((s[k:] - i[: len(i) - k]) ** 2)) for k in lags]
        best = int(np.argmin(mse))
        row = {
            "frames": len(s),
            "mse_now_duty2": mse[0],
            "label_variance_duty2": float(s.var()),
            "best_lag_s": best * dt,
            "mse_at_best_lag_duty2": mse[best],
            "rms_offset_m": float(np.sqrt(np.mean(np.array(offset)[60:] ** 2))),
            "out_of_track": world.truth().out_of_track,
        }
        report[name] = row
        print(
            f"{name}: {len(s)} frames, MSE(stick, ideal on the current state) {mse[0]:.3f} duty%^2, "
            f"label variance {row['label_variance_duty2']:.3f}; best match {row['best_lag_s']:.2f} s late "
            f"(MSE {mse[best]:.3f}); rms offset {row['rms_offset_m']:.3f} m, {row['out_of_track']} out-of-track"
        )
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"anticipation": not args.no_anticipation, "seed": args.seed, "tracks": report}, fh, indent=1)


if __name__ == "__main__":
    main()
