"""Why DW (or FW) left the track: per out-of-track event, who steered, who was right, how fast, what the reward saw.

Reads the runs of a `deepnncar report --cache DIR` sweep (the same config, laps and seeds; nothing is re-run unless
--run-missing) and, for each event, the last --before cycles that were not STOPs (deepnncar.report.failures):
- who led (mean W_L >= 0.5: the LEC) and who was nearer the steering of a pure-pursuit driver on the frame's ground
  truth (θ_L or θ_C; mean |error|, duty %), the blend's own error, the W_L that would have tracked pure pursuit best
  (hindsight), and whether the blend under-steered;
- the segment, the ν DW applied (duty % and the reward's m/s) against its ceiling, the car's speed;
- t̂ in those cycles (paper eq. 'reward', r = ν(1 − t̂)) against the share of all the runs' cycles with the same lane
  count: if they look alike, the reward cannot see the failure coming.

Usage: python scripts/diagnose_dw.py --cache DIR --out J [--strategy dw] [--tracks track1] [--speeds 0.55,0.65]
       [--seeds 0,1,2] [--laps 10] [--before 5] [--set KEY=VALUE ...] [--run-missing]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from deepnncar.commands.common import float_list, int_list, parse_set, positive_int
from deepnncar.config import load_config
from deepnncar.errors import EXIT_USER_ERROR, UserError
from deepnncar.lab.evaluation import RunSpec
from deepnncar.report.failures import (
    pooled_lane_shares,
    reading_from_config,
    run_events,
    steering_errors,
    summarise_events,
    warning_rates,
)
from deepnncar.report.runs import RunCache, run_all


def cell_line(name: str, s: dict[str, Any]) -> str:
    err = s["mean_err"]
    return (
        f"{name}: {s['events']} events; led by {s['led_by']}; nearer pure pursuit {s['nearer_pure_pursuit']}; "
        f"led by the farther {s['led_by_the_farther']}; W_L before {s['mean_w_lec_before']} "
        f"(hindsight {s['mean_hindsight_w_lec']}); |err| lec {err['lec']} cv {err['cv']} blend {err['blend']}; "
        f"under-steer {s['under_steer']}; segments {s['segment']}; ν {s['mean_nu_mps_before']} m/s "
        f"(at ceiling {s['at_ceiling']}), speed {s['mean_speed_mps_before']}; lanes in windows "
        f"{_shares(s['lanes_in_windows_share'])} vs all cycles {_shares(s['lanes_all_cycles_share'])}"
    )


def _shares(d: dict[str, float]) -> str:
    return "{" + ", ".join(f"{k}: {v:.0%}" for k, v in sorted(d.items())) + "}"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cache", type=Path, required=True, help="the run cache of a `deepnncar report --cache` sweep")
    p.add_argument("--out", type=Path, required=True, help="JSON: every event and the summaries")
    p.add_argument("--strategy", default="dw", choices=("dw", "fw", "simplex"))
    p.add_argument("--tracks", default="track1")
    p.add_argument("--speeds", type=float_list, default=[0.55, 0.65])
    p.add_argument("--seeds", type=int_list, default=[0, 1, 2])
    p.add_argument("--laps", type=positive_int, default=10)
    p.add_argument("--before", type=positive_int, default=5, help="cycles before each event that are read")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--run-missing", action="store_true", help="run (and cache) the cells the cache lacks")
    args = p.parse_args()
    if not args.cache.is_dir():
        print(f"--cache: {args.cache} is not a folder", file=sys.stderr)
        return 2
    cfg = load_config(overrides=parse_set(args.set))
    how = reading_from_config(cfg, args.before)
    cache = RunCache(args.cache, cfg)
    data: dict[str, Any] = {"strategy": args.strategy, "laps": args.laps, "before": args.before, "cells": []}
    pooled: dict[str, list[dict[str, Any]]] = {}
    found = 0
    for track in args.tracks.split(","):
        for speed in args.speeds:
            spec = RunSpec(args.strategy, speed, track, args.laps)
            outcomes = run_all(cfg, [spec], seeds=args.seeds, cache=cache, cached_only=not args.run_missing)
            if not outcomes:
                continue  # a cell the sweep did not run
            found += len(outcomes)
            pooled.setdefault(track, []).extend(outcomes)
            events = [e for o in outcomes for e in run_events(o, how)]
            summary = summarise_events(events, pooled_lane_shares(outcomes))
            cell = {"track": track, "speed": speed, "seeds": [o.get("seed") for o in outcomes]}
            data["cells"].append({**cell, "summary": summary, "events": events})
            print(cell_line(f"{args.strategy} {track} {speed:.2f} seeds {cell['seeds']}", summary), flush=True)
    if not found:
        print(
            f"no {args.strategy} runs of those cells in {args.cache} (this config, {args.laps} laps)", file=sys.stderr
        )
        return 2
    data["pooled"] = {}
    for track, outcomes in pooled.items():
        events = [e for o in outcomes for e in run_events(o, how)]
        data["pooled"][track] = summarise_events(events, pooled_lane_shares(outcomes))
        data["pooled"][track]["warning_rates"] = rates = warning_rates(outcomes, args.before)
        data["pooled"][track]["all_cycles"] = base = steering_errors(outcomes)
        print(cell_line(f"{args.strategy} {track} pooled", data["pooled"][track]))
        print(f"  all blended cycles: {base}")
        print(
            f"  share of cycles within {args.before} of an event, by lanes seen: "
            + "; ".join(
                f"{seg} " + ", ".join(f"{n} lanes {v['share']:.1%} of {v['cycles']}" for n, v in by.items())
                for seg, by in rates.items()
            )
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


def run() -> int:
    try:
        return main()
    except UserError as err:  # a bad --set or config: one line, exit 2
        print(err, file=sys.stderr)
        return EXIT_USER_ERROR


if __name__ == "__main__":
    raise SystemExit(run())
