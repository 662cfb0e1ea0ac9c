"""Inject faults into the real stack and print + save the results tables.

    .venv/bin/python scripts/fault_table.py --out docs/reliability-faults.json [--repeats 3] [--seed 8]
    .venv/bin/python scripts/fault_table.py --only failsafe --failsafe-repeats 3 --out docs/reliability-failsafe.json

Simulated HAL (`--only sim`): three runs of `deepnncar up --strategy dw`: kill -9 of every actor `--repeats` times
at random moments; SIGSTOP (1 s) + SIGCONT of every actor; dropped (8 %) and delayed (4 %, 20-300 ms) messages on
every link for 20 s.

Fail-safe inside pigpiod (`--only failsafe`): `deepnncar up --hal car --strategy cv` against the pigpiod stand-in
of the tests (tests/pigpio_standin.py, which interprets the fail-safe script and logs every hardware PWM change),
the camera reading a video file; per repeat one run with kill -9 of the GPIO actor, SIGSTOP (1 s) of it, then
kill -9 of the supervisor, and one run ended by kill -9 of its whole process group. Time to neutral = the fault ->
the first neutral throttle in the daemon's log, and who set it (the script, or a client: the supervisor or a GPIO
actor).

Writes the per-fault rows and the table (JSON, and Markdown next to it) and prints the Markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from deepnncar.commands.common import write_json_atomic
from deepnncar.config import load_config
from deepnncar.lab.faults import (
    NEUTRAL_WITHIN_S,
    FailsafeProbe,
    FailsafeResult,
    FaultResult,
    StackUnderTest,
    kill_schedule,
    markdown,
    table,
    write_track_video,
)
from deepnncar.messages import fields_of
from deepnncar.runtime.process_config import actors_for

TESTS = Path(__file__).resolve().parents[1] / "tests"  # the pigpiod stand-in lives with the tests

ACTORS = [a.name for a in actors_for(load_config(None, {"run.strategy": "dw"}))]  # what `up --strategy dw` runs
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
        traces = [fields_of(m.msg) for m in stack.messages if m.type == "trace"]
        summary["cycles_missing"] = {c: sum(c in f["missed"] for f in traces) for c in ("cv", "lec", "rl")}
        summary["crashes"] = sum(e["event"] in ("exit", "hung") for e in report.get("events", []))
        return summary
    finally:
        stack.abort()


def failsafe_runs(work: Path, repeats: int) -> list[FailsafeResult]:
    sys.path.insert(0, str(TESTS))
    from pigpio_standin import PigpioStandin

    video = write_track_video(work / "track.avi")
    results: list[FailsafeResult] = []
    for i in range(repeats):
        for faults in (("kill_gpio", "stop_gpio", "kill_supervisor"), ("kill_group",)):
            with PigpioStandin() as standin:
                stack = StackUnderTest(
                    work / f"car{i}-{faults[-1]}", "cv", duration_s=600, hal="car", new_session=True,
                    extra_args=("--set", f"car.camera_source={video}"),
                    extra_env={"PIGPIO_ADDR": "127.0.0.1", "PIGPIO_PORT": str(standin.port)},
                )  # fmt: skip
                probe = FailsafeProbe(stack, lambda since, s=standin: s.pwm_changes(since=since))
                try:
                    t0 = time.monotonic()
                    stack.start()
                    probe.wait_driving(t0)
                    for fault in faults:
                        stack.wait_steady(timeout_s=20)
                        time.sleep(0.5)
                        results.append(probe.inject(fault))
                        print(f"  {fault}: {results[-1].row()}", file=sys.stderr)
                finally:
                    stack.abort()
    return results


def failsafe_table(results: list[FailsafeResult]) -> list[dict[str, Any]]:
    rows: dict[str, dict[str, Any]] = {}
    for r in results:
        row = rows.setdefault(
            r.fault,
            {"fault": r.fault, "injected": 0, "survived": 0, "worst_neutral_ms": None, "neutral_over_250ms": 0,
             "neutral_by": {}, "worst_script_neutral_ms": None, "worst_driving_again_ms": None},
        )  # fmt: skip
        row["injected"] += 1
        row["survived"] += int(r.survived)
        row["neutral_over_250ms"] += int(r.neutral_s is None or r.neutral_s > NEUTRAL_WITHIN_S)
        row["neutral_by"][r.neutral_by or "none"] = row["neutral_by"].get(r.neutral_by or "none", 0) + 1
        for key, value in (("worst_neutral_ms", r.neutral_s), ("worst_script_neutral_ms", r.script_neutral_s),
                           ("worst_driving_again_ms", r.driving_again_s)):  # fmt: skip
            if value is not None:
                row[key] = max(row[key] or 0.0, value * 1000.0)
    return list(rows.values())


def failsafe_markdown(rows: list[dict[str, Any]]) -> str:
    def cell(v: Any) -> str:
        return "-" if v is None else f"{v:.0f}"

    lines = [
        "| fault | injected | survived | worst time to neutral, ms | neutral > 250 ms | set by | "
        "worst script neutral, ms | worst driving again, ms |",
        "|---|---:|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        by = ", ".join(f"{k} {v}" for k, v in sorted(r["neutral_by"].items()))
        lines.append(
            f"| {r['fault']} | {r['injected']} | {r['survived']} | {cell(r['worst_neutral_ms'])} | "
            f"{r['neutral_over_250ms']} | {by} | {cell(r['worst_script_neutral_ms'])} | "
            f"{cell(r['worst_driving_again_ms'])} |"
        )
    return "\n".join(lines)


def write_out(path: Path, out: dict[str, Any], text: str) -> None:
    write_json_atomic(path, out)
    path.with_suffix(".md").write_text(text + "\n")
    print(text)
    print()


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
    parser.add_argument("--only", choices=("all", "sim", "failsafe"), default="all")
    parser.add_argument("--failsafe-repeats", type=int, default=3)
    args = parser.parse_args()
    command = " ".join(["scripts/fault_table.py", *sys.argv[1:]])
    if args.only in ("all", "failsafe"):
        with tempfile.TemporaryDirectory(prefix="failsafe-") as tmp:
            fs = failsafe_runs(Path(tmp), args.failsafe_repeats)
        fs_rows = failsafe_table(fs)
        fs_out = {"rows": fs_rows, "faults": [r.row() for r in fs], "command": command}
        path = args.out if args.only == "failsafe" else args.out.with_name(f"{args.out.stem}-failsafe.json")
        write_out(path, fs_out, failsafe_markdown(fs_rows))
        print(f"fail-safe faults injected {len(fs)}, survived {sum(r.survived for r in fs)}")
        if args.only == "failsafe":
            return 0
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
        "command": command,
    }
    write_out(args.out, out, text)
    total = len(results)
    print(f"faults injected {total}, survived {sum(r.survived for r in results)}")
    for name, summary in out["runs"].items():
        print(f"{name} run: {json.dumps(summary)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
