"""Which unvisited-state rule should DW exploit with? Compare them on a track the agent never explored.

Usage: python scripts/compare_unvisited_rules.py --out docs/unvisited-rules.json [--track track2]
       [--rules hold,nearest,cautious,nearest_state] [--speeds 0.25,...,0.65] [--seeds 0,1,2] [--laps 10] [--jobs 2]
       [--qtable qtables/dw-track1.npz] [--cache DIR] [--set KEY=VALUE ...]

Runs dw with the shipped Q-table (rl.qtable, or --qtable) under each rule (`rl.agent.unvisited_rule`), set speed =
DW's ceiling, and prints per rule: out-of-track mean [min-max] over seeds @ mean speed per set speed, the total,
interventions and the share of decisions made in never-updated states. Best = fewest out-of-track events in all
(mean over seeds summed over speeds), ties to more interventions avoided, then to the higher mean speed; a rule whose
runs did not all drive their laps (it stalled the car) ranks last. Writes every run and the summary to --out (JSON).
With --cache (a report run cache, keyed by config incl. the rule, and the Q-table's sha256) finished runs are kept,
so a stopped comparison resumes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from deepnncar.commands.common import float_list, int_list, name_list, parse_set, positive_int
from deepnncar.config import load_config
from deepnncar.errors import EXIT_USER_ERROR, UserError
from deepnncar.lab.evaluation import RunSpec
from deepnncar.report.runs import RunCache, for_json, run_all, sha256_file, summarise_seeds

RULES = ("hold", "nearest", "cautious", "nearest_state")


def with_rule(cfg: Any, rule: str) -> Any:
    agent = cfg.rl.agent.model_copy(update={"unvisited_rule": rule})
    return cfg.model_copy(update={"rl": cfg.rl.model_copy(update={"agent": agent})})


def drove_the_laps(runs: list[dict[str, Any]]) -> bool:
    """Every run drove the laps it was asked for (a rule that stalls the car has no out-of-track events to count)."""
    return all(int(r["laps"]) >= int(r["laps_asked"]) for r in runs)


def rank(
    summary: dict[str, list[dict[str, Any]]], runs: dict[str, list[dict[str, Any]]]
) -> list[tuple[str, float, float, float, bool]]:
    """(rule, total out-of-track, total interventions, mean speed, drove its laps), best first; a rule whose runs did
    not all drive their laps ranks after every rule that did."""
    rows = []
    for rule, entries in summary.items():
        oot = sum(e["out_of_track"]["mean"] for e in entries)
        interventions = sum(e["interventions"]["mean"] for e in entries)
        speed = sum(e["mean_speed_mps"]["mean"] for e in entries) / len(entries)
        rows.append((rule, oot, interventions, speed, drove_the_laps(runs[rule])))
    return sorted(rows, key=lambda r: (not r[4], r[1], r[2], -r[3]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--track", default="track2")
    p.add_argument("--rules", type=name_list(RULES), default=list(RULES))
    p.add_argument("--speeds", type=float_list, default=[0.25, 0.35, 0.45, 0.55, 0.65])
    p.add_argument("--seeds", type=int_list, default=[0, 1, 2])
    p.add_argument("--laps", type=positive_int, default=10)
    p.add_argument("--jobs", type=positive_int, default=2)
    p.add_argument("--progress", type=Path, help="append one line per finished run to this file")
    p.add_argument("--qtable", type=Path, help="the Q-table to exploit (default: the config's rl.qtable)")
    p.add_argument("--cache", type=Path, help="a run cache (deepnncar report --cache): reuse and keep finished runs")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args()
    overrides = parse_set(args.set)
    if args.qtable is not None:
        if not args.qtable.is_file():
            print(f"--qtable: {args.qtable} is not a file", file=sys.stderr)
            return 2
        overrides["rl.qtable"] = str(args.qtable)
    base = load_config(overrides=overrides)
    specs = [RunSpec("dw", v, args.track, args.laps) for v in args.speeds]
    runs: dict[str, list[dict[str, Any]]] = {}
    summary: dict[str, list[dict[str, Any]]] = {}
    t0 = time.monotonic()
    for rule in args.rules:

        def done(spec: RunSpec, o: dict[str, Any], _rule: str = rule) -> None:
            if args.progress is not None:
                with open(args.progress, "a") as fh:
                    fh.write(
                        f"{time.monotonic() - t0:.0f}s {_rule} {spec.speed_mps:.2f} seed {o['seed']}: "
                        f"out {o['out_of_track']} interv {o['interventions']} v {o['mean_speed_mps']:.3f}\n"
                    )

        cfg = with_rule(base, rule)
        cache = RunCache(args.cache, cfg) if args.cache is not None else None
        outcomes = run_all(cfg, specs, jobs=args.jobs, seeds=args.seeds, on_done=done, cache=cache)
        runs[rule] = [for_json(o) for o in outcomes]
        summary[rule] = summarise_seeds(outcomes)
        print(
            f"{rule}: "
            + "  ".join(
                f"{e['speed']:.2f}: {e['out_of_track']['mean']:.1f} [{e['out_of_track']['min']:g}-"
                f"{e['out_of_track']['max']:g}] @{e['mean_speed_mps']['mean']:.2f} "
                f"unvisited {100 * e.get('unvisited_share', {}).get('mean', 0):.0f}%"
                for e in summary[rule]
            ),
            flush=True,
        )
    ranking = rank(summary, runs)
    print("rule           out-of-track (sum of means)  interventions  mean speed  drove its laps")
    for rule, oot, interventions, speed, drove in ranking:
        print(f"{rule:14} {oot:27.1f} {interventions:14.1f} {speed:11.3f}  {'yes' if drove else 'NO'}")
    print(f"best: {ranking[0][0]}")
    data = {
        "track": args.track,
        "speeds": args.speeds,
        "seeds": args.seeds,
        "laps": args.laps,
        "qtable": base.rl.qtable,
        "qtable_sha256": sha256_file(Path(base.rl.qtable)),
        "wall_s": round(time.monotonic() - t0, 1),
        "best": ranking[0][0],
        "ranking": [
            {"rule": r, "out_of_track": o, "interventions": i, "mean_speed_mps": v, "drove_the_laps": d}
            for r, o, i, v, d in ranking
        ],
        "summary": summary,
        "runs": runs,
    }
    args.out.write_text(json.dumps(data, indent=2) + "\n")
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
