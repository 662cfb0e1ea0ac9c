"""Inject faults into the real stack on the simulated HAL and print + save the results table.

    .venv/bin/python scripts/fault_table.py --out docs/reliability-faults.json [--repeats 3] [--seed 8]

Three runs of `deepnncar up --strategy dw`: kill -9 of every actor `--repeats` times at random moments; SIGSTOP
(1 s) + SIGCONT of every actor; dropped (8 %) and delayed (4 %, 20-300 ms) messages on every link for 20 s.
Writes the per-fault rows and the table (JSON, and Markdown next to it) and prints the Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from deepnncar.runtime.faults import FaultResult, StackUnderTest, kill_schedule, markdown, table

ACTORS = ["world", "gpio", "camera", "opto", "mba", "cv", "lec", "rl", "dma"]
CHAOS = "seed={seed},drop=0.08,delay=0.04,delay_ms=20:300,links=all"


def kill_run(work: Path, repeats: int, seed: int) -> tuple[list[FaultResult], dict[str, Any]]:
    stack = StackUnderTest(work / "kill", "dw", duration_s=900)
    try:
        stack.start()
        results = []
        for actor, extra_wait in kill_schedule(ACTORS, repeats, seed):
            stack.wait_steady(timeout_s=20)
            time.sleep(extra_wait)
            results.append(stack.kill(actor))
            print(f"  kill {actor}: {results[-1].row()}", file=sys.stderr)
        stack.wait_steady(timeout_s=20)
        report = stack.finish(early=True)
        stack.restart_times(results)
        return results, run_summary(stack, results, report)
    finally:
        stack.abort()


def stop_run(work: Path) -> tuple[list[FaultResult], dict[str, Any]]:
    stack = StackUnderTest(work / "stop", "dw", duration_s=900)
    try:
        stack.start()
        results = []
        for actor in ACTORS:
            stack.wait_steady(timeout_s=20)
            results.append(stack.hang(actor, hold_s=1.0))
            print(f"  stop {actor}: {results[-1].row()}", file=sys.stderr)
        stack.wait_steady(timeout_s=20)
        report = stack.finish(early=True)
        return results, run_summary(stack, results, report)
    finally:
        stack.abort()


def chaos_run(work: Path, seed: int) -> dict[str, Any]:
    stack = StackUnderTest(work / "chaos", "dw", duration_s=20, chaos=CHAOS.format(seed=seed))
    try:
        stack.start()
        report = stack.finish()
        summary = run_summary(stack, [], report)
        summary["injected"] = stack.chaos_counts()
        traces = [m.fields for m in stack.messages if m.type == "trace"]
        summary["cycles_missing"] = {c: sum(c in f["missed"] for f in traces) for c in ("cv", "lec", "rl")}
        summary["crashes"] = sum(e["event"] in ("exit", "hung") for e in report.get("events", []))
        return summary
    finally:
        stack.abort()


def run_summary(stack: StackUnderTest, results: list[FaultResult], report: dict[str, Any]) -> dict[str, Any]:
    time.sleep(0.5)
    return {
        "exit_code": stack.popen.returncode if stack.popen else None,
        "cycles": report.get("cycles"),
        "out_of_range_pwm": len(stack.out_of_range_pwm()),
        "left_running": len(stack.leftovers()),
        "runtime_dir_left": stack.runtime_dir_left(),
        "unexplained_restarts": stack.unexplained_restarts(results),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("fault_table.json"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=8)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="faults-") as tmp:
        work = Path(tmp)
        kills, kill_summary = kill_run(work, args.repeats, args.seed)
        stops, stop_summary = stop_run(work)
        chaos = chaos_run(work, args.seed)
    results = kills + stops
    rows = table(results)
    text = markdown(rows)
    out = {
        "rows": rows,
        "faults": [r.row() for r in results],
        "runs": {"kill": kill_summary, "stop": stop_summary, "chaos": chaos},
        "command": " ".join(["scripts/fault_table.py", *sys.argv[1:]]),
    }
    tmp_out = args.out.with_name(f".{args.out.name}.tmp")
    tmp_out.write_text(json.dumps(out, indent=2) + "\n")
    os.replace(tmp_out, args.out)
    args.out.with_suffix(".md").write_text(text + "\n")
    print(text)
    print()
    total = len(results)
    print(f"faults injected {total}, survived {sum(r.survived for r in results)}")
    for name, summary in out["runs"].items():
        print(f"{name} run: {json.dumps(summary)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
