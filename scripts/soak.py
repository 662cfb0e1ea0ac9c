"""Soak: a long autonomous run on the simulated HAL, watching memory, deadlines and restarts (issue 8, part 6).

    .venv/bin/python scripts/soak.py [--minutes 10] [--strategy dw] [--warmup-s 60] [--out soak.json]

Samples every actor's RSS (and the supervisor's) every --sample-s seconds. Memory growth is the last sample against
the first one after the warm-up (imports, model load and caches settle in the first minute). Prints and saves:
growth per actor and in total, missed deadlines and cycles (the run's report), and restarts (the report's events;
with no fault injected, every restart is unexplained). Pass criteria (issue 8): total growth <= 5 %, zero missed
deadlines, zero unexplained restarts.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

from deepnncar.runtime.faults import StackUnderTest


def rss_by_actor(stack: StackUnderTest) -> dict[str, int]:
    out: dict[str, int] = {}
    for name, pid in stack.pids().items():
        try:
            out[name] = psutil.Process(pid).memory_info().rss
        except psutil.NoSuchProcess:
            continue
    if stack.popen is not None:
        with contextlib.suppress(psutil.NoSuchProcess):
            out["supervisor"] = psutil.Process(stack.popen.pid).memory_info().rss
    return out


def growth(first: dict[str, int], last: dict[str, int]) -> dict[str, float]:
    return {k: 100.0 * (last[k] - first[k]) / first[k] for k in first if k in last and first[k] > 0}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--strategy", default="dw")
    parser.add_argument("--warmup-s", type=float, default=60.0)
    parser.add_argument("--sample-s", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=Path("soak.json"))
    args = parser.parse_args()
    duration = args.minutes * 60.0
    samples: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        stack = StackUnderTest(Path(tmp), args.strategy, duration_s=duration)
        try:
            stack.start()
            t0 = time.monotonic()
            while stack.popen is not None and stack.popen.poll() is None:
                elapsed = time.monotonic() - t0
                samples.append({"t": elapsed, "rss": rss_by_actor(stack)})
                if stack.observer is not None:  # the observer's own list is not what we measure: keep it small
                    del stack.observer.messages[:-2000]
                time.sleep(args.sample_s)
            report = stack.finish()
        finally:
            stack.abort()
    after_warmup = [s for s in samples if s["t"] >= args.warmup_s] or samples
    first, last = after_warmup[0]["rss"], after_warmup[-1]["rss"]
    per_actor = growth(first, last)
    common = [k for k in first if k in last]
    first_total = sum(first[k] for k in common)
    total = 100.0 * (sum(last[k] for k in common) - first_total) / max(1, first_total)
    restarts = [e for e in report.get("events", []) if e["event"] == "restart"]
    result = {
        "command": " ".join(["scripts/soak.py", *sys.argv[1:]]),
        "duration_s": report.get("duration_s"),
        "strategy": args.strategy,
        "cycles": report.get("cycles"),
        "missed_deadlines": report.get("missed_deadlines"),
        "cycle_ms": report.get("cycle_ms"),
        "laps": report.get("laps"),
        "out_of_track": report.get("out_of_track"),
        "unexplained_restarts": len(restarts),
        "events": report.get("events", []),
        "memory_growth_pct": {"total": total, **per_actor},
        "rss_mb_first": {k: v / 2**20 for k, v in first.items()},
        "rss_mb_last": {k: v / 2**20 for k, v in last.items()},
        "samples": samples,
    }
    tmp_out = args.out.with_name(f".{args.out.name}.tmp")
    tmp_out.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp_out, args.out)
    print(f"soak {args.strategy}, {result['duration_s']:.0f} s: cycles {result['cycles']}, missed deadlines "
          f"{result['missed_deadlines']}, unexplained restarts {len(restarts)}, T_R p50/p99 "
          f"{(result['cycle_ms'] or {}).get('p50')}/{(result['cycle_ms'] or {}).get('p99')} ms")  # fmt: skip
    print(f"memory growth after {args.warmup_s:.0f} s warm-up: total {total:+.2f} %")
    for name, pct in sorted(per_actor.items()):
        print(f"  {name:10} {first[name] / 2**20:7.1f} MB -> {last[name] / 2**20:7.1f} MB  {pct:+.2f} %")
    ok = total <= 5.0 and result["missed_deadlines"] == 0 and not restarts
    print("PASS" if ok else "FAIL (see figures above)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
