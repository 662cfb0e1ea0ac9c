"""The supervisor's CPU per cycle when it wakes on every message (runtime.supervisor_wake_s=0, the old loop) against
taking its feeds in batches every 100 ms (the default), `up --strategy dw` alternately, each figure from
`deepnncar bench`'s per-process CPU sampling.

    DEEPNNCAR_CACHE=/tmp/dnc-cache .venv/bin/python scripts/bench_supervisor_wake.py --repeat 3 --duration 20 \
        --out docs/supervisor-wake-bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
from pathlib import Path

from deepnncar.lab.bench import run_up

WAKES = ("0", "0.1")


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--strategy", default="dw")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="deepnncar-wake-") as tmp:
        for i in range(args.repeat):
            for wake in WAKES:
                rep = run_up(args.strategy, args.duration, 0.35, Path(tmp), sets=(f"runtime.supervisor_wake_s={wake}",))
                cpu = rep["cpu"]
                rows.append(
                    {
                        "repeat": i,
                        "supervisor_wake_s": float(wake),
                        "supervisor_ms": cpu["actors_ms"].get("supervisor"),
                        "stack_ms": cpu["stack_ms"],
                        "cycles": rep["cycles"],
                        "missed_deadlines": rep["missed_deadlines"],
                        "frames_skipped": rep["frames_skipped"],
                        "load_avg": os.getloadavg(),
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
    summary = {
        wake: {
            "supervisor_ms_median": statistics.median(
                r["supervisor_ms"] for r in rows if r["supervisor_wake_s"] == float(wake)
            ),
            "stack_ms_median": statistics.median(r["stack_ms"] for r in rows if r["supervisor_wake_s"] == float(wake)),
        }
        for wake in WAKES
    }
    args.out.write_text(json.dumps({"strategy": args.strategy, "rows": rows, "summary": summary}, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
