"""Where `deepnncar up`'s start-up goes: for each run, seconds from launch to the end of each phase (`up` imported,
zygote preloaded, the run's files checked, each actor started and ready, first frame, first actuation), with the
stack's peak PSS per process. Several runs of one strategy, with the load average beside each.

    DEEPNNCAR_CACHE=/tmp/dnc-cache .venv/bin/python scripts/bench_startup.py --strategy dw --repeat 3 \\
        --out docs/startup-bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
from pathlib import Path

from deepnncar.lab.bench import format_startup, run_up


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--strategy", default="dw")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration", type=float, default=8.0, help="seconds of each run (PSS is sampled every 1 s)")
    parser.add_argument("--start", default="zygote", choices=("zygote", "spawn"))
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="deepnncar-startup-") as tmp:
        for _ in range(args.repeat):
            load = os.getloadavg()
            rep = run_up(args.strategy, args.duration, 0.35, Path(tmp), args.start)
            row = {
                "load_avg_before": load,
                "startup_s": rep["startup_s"],
                "phases_s": rep["startup_phases_s"],
                "pss_mb": rep["pss_mb"],
                "pss_by_actor_mb": {k: round(v, 1) for k, v in rep["pss_by_actor_mb"].items()},
                "cycles": rep["cycles"],
            }
            rows.append(row)
            print(f"load {load[0]:.1f}: first actuation {row['startup_s']:.2f} s, PSS {row['pss_mb']:.0f} MB")
            print("  " + format_startup(row["phases_s"]))
            print("  PSS: " + ", ".join(f"{k} {v:.0f}" for k, v in sorted(row["pss_by_actor_mb"].items())))
    firsts = [r["startup_s"] for r in rows if r["startup_s"] is not None]
    summary = {
        "strategy": args.strategy,
        "start": args.start,
        "median_startup_s": statistics.median(firsts) if firsts else None,
        "median_pss_mb": statistics.median(r["pss_mb"] for r in rows),
        "rows": rows,
    }
    print(f"median first actuation {summary['median_startup_s']} s, median peak PSS {summary['median_pss_mb']:.0f} MB")
    if args.out is not None:
        args.out.write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
