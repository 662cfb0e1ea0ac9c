"""Why a controller fails (or does not) in the simulated world: one lockstep run, cycle by cycle.

For each (strategy, set speed) on one seed it prints and writes as JSON:
- out-of-track (overall and by ground-truth segment), stall interventions, mean speed;
- how late the commanded steering is: the lag (s) at which it best matches the pure-pursuit steering on the car's
  current ground truth (the peak of their cross-match; a controller that steers for where the car was shows a
  large lag), and the MSE at lag 0;
- the share of cycles at full lock (|steering| >= 0.95 of its range) and the mean speed, by ground-truth segment;
- for CV: what the lane detector answered on each ground-truth segment (straight / left / right / out);
- each out-of-track event: where (arc length, curvature, segment) and the last second before it, every 5th cycle:
  lateral offset, commanded and pure-pursuit steering.

Usage: python scripts/diagnose_world.py --strategy cv,lec --speed 0.45,0.65 [--laps 3] [--seed 0] [--track T]
       [--set KEY=VALUE ...] [--out J]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from typing import Any

import numpy as np

from deepnncar.build import load_lec
from deepnncar.commands.common import parse_set
from deepnncar.config import load_config, resolve_track
from deepnncar.lab.evaluation import RunSpec, evaluate
from deepnncar.sim.expert import ExpertParams, PurePursuitExpert
from deepnncar.sim.track import load_track


def lag_match(command: np.ndarray, ideal: np.ndarray, dt: float, max_lag_s: float = 1.0) -> tuple[float, float]:
    """(lag in s, MSE there) at which command[t] best matches ideal[t - lag]."""
    lags = range(round(max_lag_s / dt) + 1)
    mse = [float(np.mean((command[k:] - ideal[: len(ideal) - k]) ** 2)) for k in lags]
    best = int(np.argmin(mse))
    return best * dt, mse[best]


def diagnose(cfg: Any, strategy: str, speed: float, laps: int, lec: Any, track_name: str = "track1") -> dict[str, Any]:
    row, result = evaluate(cfg, RunSpec(strategy, speed, track_name, laps), lec=lec if strategy == "lec" else None)
    track = load_track(resolve_track(track_name))
    expert = PurePursuitExpert(track, ExpertParams(vehicle=cfg.sim.vehicle))
    recs = [r for r in result.records if not r.command.stop]
    command = np.array([r.command.steering_duty for r in recs])
    ideal = np.array([expert.steering_duty(r.truth) for r in recs])
    times = np.array([r.t_s for r in recs])
    dt = float(np.median(np.diff(times))) if len(times) > 1 else 0.1
    lag_s, lag_mse = lag_match(command, ideal, dt)
    lo, hi = cfg.actuation.steering_duty_range
    full = np.abs(command - (lo + hi) / 2.0) >= 0.95 * (hi - lo) / 2.0
    by_seg: dict[str, dict[str, Any]] = defaultdict(lambda: {"cycles": 0, "full_lock": 0, "speed": 0.0})
    answers: dict[str, Counter[str]] = defaultdict(Counter)
    for r in result.records:
        seg = str(r.truth.segment)
        if r.outputs.cv is not None:
            answers[seg][r.outputs.cv.segment] += 1
    for r, f in zip(recs, full, strict=True):
        seg = by_seg[str(r.truth.segment)]
        seg["cycles"] += 1
        seg["full_lock"] += int(f)
        seg["speed"] += r.truth.speed_mps
    events = []
    everything = result.records
    for i in range(1, len(everything)):
        r = everything[i]
        if r.truth.out_of_track > everything[i - 1].truth.out_of_track:
            before = everything[max(0, i - 30) : i : 5]
            events.append(
                {
                    "s_m": round(r.truth.s, 2),
                    "curvature": round(track.curvature_at(r.truth.s), 2),
                    "segment": str(r.truth.segment),
                    "offset_m": [round(w.truth.lateral_offset_m, 3) for w in before],
                    "command_duty": [round(w.command.steering_duty, 2) for w in before],
                    "ideal_duty": [round(expert.steering_duty(w.truth), 2) for w in before],
                }
            )
    return {
        "strategy": strategy,
        "events": events,
        "speed": speed,
        "laps": row["laps"],
        "out_of_track": row["out_of_track"],
        "out_of_track_by_segment": row["out_of_track_by_segment"],
        "interventions": row["interventions"],
        "mean_speed_mps": row["mean_speed_mps"],
        "steering_lag_s": lag_s,
        "steering_mse_at_lag_duty2": lag_mse,
        "steering_mse_now_duty2": float(np.mean((command - ideal) ** 2)),
        "rms_offset_m": float(np.sqrt(np.mean([r.truth.lateral_offset_m**2 for r in recs]))),
        "stop_cycles": sum(1 for r in result.records if r.command.stop),
        "cycles": len(result.records),
        "by_segment": {
            k: {
                "cycles": v["cycles"],
                "full_lock_share": v["full_lock"] / v["cycles"],
                "mean_speed": v["speed"] / v["cycles"],
            }
            for k, v in by_seg.items()
            if v["cycles"]
        },
        "cv_answers_by_segment": {k: dict(v) for k, v in answers.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--strategy", default="cv,lec")
    ap.add_argument("--speed", default="0.45")
    ap.add_argument("--laps", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--track", default="track1", help="track name in configs/tracks/ or a path")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out")
    args = ap.parse_args()
    overrides = {**parse_set(args.set), "run.seed": args.seed}
    cfg = load_config(overrides=overrides)
    strategies = args.strategy.split(",")
    lec = load_lec(cfg) if "lec" in strategies else None
    rows = []
    for strategy in strategies:
        for speed in (float(v) for v in args.speed.split(",")):
            d = diagnose(cfg, strategy, speed, args.laps, lec, args.track)
            rows.append(d)
            segs = ", ".join(
                f"{k} lock {v['full_lock_share']:.0%} v {v['mean_speed']:.2f}"
                for k, v in sorted(d["by_segment"].items())
            )
            print(
                f"{strategy} {speed:.2f}: oot {d['out_of_track']} {d['out_of_track_by_segment']}"
                f" int {d['interventions']} v {d['mean_speed_mps']:.2f}; lag {d['steering_lag_s']:.2f} s (MSE now"
                f" {d['steering_mse_now_duty2']:.2f}, at lag {d['steering_mse_at_lag_duty2']:.2f});"
                f" rms off {d['rms_offset_m']:.3f} m; {segs}"
            )
            if strategy == "cv":
                print(
                    f"  LD answers by segment: {d['cv_answers_by_segment']};"
                    f" STOP cycles {d['stop_cycles']}/{d['cycles']}"
                )
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"laps": args.laps, "seed": args.seed, "overrides": overrides, "runs": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
