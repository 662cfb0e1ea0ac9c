"""Issue 12's pipeline from a clean checkout: re-learn the DW Q-table on track 1, run the paper's comparison into a
run cache, and build the report with section 8 from the real Pi 3's log. Every step is a `deepnncar` command (or
scripts/forecast_vs_actual.py), printed before it runs; nothing here repeats their logic.

    .venv/bin/python scripts/relearn_and_compare.py [--reduced] [--runs 40 --steps 1000] [--stop-at HH:MM]
        [--cache DIR] [--work DIR] [--out docs/report] [--skip-explore] [--dry-run]

1. explore: `deepnncar explore --track track1 --runs R --steps S --seed 0 --out qtables/dw-track1.npz --force`
   (its output also in qtables/dw-track1.txt, beside the .json provenance and the .png learning curve).
2. sweep: one `deepnncar report --tracks T --speed V --strategy ... --seeds ... --cache DIR --jobs 1` per part.
   Two parts run at a time (--slots, two cores): while explore runs, the parts that do not load the Q-table (cv,
   lec, fw, simplex) run beside it; the dw parts wait for the new table. Parts start in order, the paper's goal
   cells first (issue 12: track 1 at 0.65 and 0.55 m/s, then track 3 from 0.65 m/s down); a dw part goes first once
   the table is there. Finished runs stay in the cache (keyed by config, code, track, LEC and Q-table), so a
   stopped sweep resumes where it was.
   --reduced: the goal cells alone (track 1 at 0.55/0.65 m/s: cv, lec, fw, dw; track 3 at 0.25-0.65 m/s: cv, lec,
   dw), seeds 0-2, 69 runs. Default: those first, then the issue's whole sweep (5 strategies x 5 speeds x tracks 1
   and 3 x seeds 0-4, 250 runs): track 1's goal cells at seeds 3-4 and with simplex, then from 0.65 m/s down, at
   each speed track 3's goal cells at seeds 3-4, its fw and simplex cells, and track 1's cells below 0.55 m/s.
   --stop-at HH:MM (UTC): no part starts after it; a part still running --grace seconds later is stopped (its
   finished runs are cached; the report says n=k for cells with fewer seeds).
3. report: `scripts/forecast_vs_actual.py --out OUT/inputs` (the shipped forecaster on the held-out rows of
   data/real-car/rpi3-thermal.csv), then `deepnncar report --out OUT --cache DIR --cached-only --seeds ...
   --forecast OUT/inputs/forecast.csv --monitor-log OUT/inputs/monitor.jsonl`. Sections 4 (T_R of real `up` runs)
   and 8's onboard-vs-offloaded rows need runs on the car and stay "not available".
4. diagnose: `scripts/diagnose_dw.py --cache DIR --out DIAG` reads DW's runs from the cache (nothing re-run): per
   out-of-track event who led, who was nearer pure pursuit, the segment, the ν, and the t̂ the reward saw before it.
Optional, --rules-seeds S: `scripts/compare_unvisited_rules.py --track track2 --seeds S --speeds --rules-speeds
   --qtable qtables/dw-track1.npz --cache DIR --out docs/unvisited-rules.json` (issue 12: the unvisited-state rules on
   track 2, never explored), queued after the sweep's parts (--rules-first: before them) once the table is there,
   stopped by --stop-at like them.

Writes WORK/pipeline.json (every command, its start, wall time and exit code), copied to OUT/pipeline.json.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
QTABLE = Path("qtables/dw-track1.npz")
SPEEDS_DOWN = (0.65, 0.55, 0.45, 0.35, 0.25)  # the fast cells decide the goals; slow runs take longest
NO_QTABLE = ("cv", "lec", "fw", "simplex")
POLL_S = 2.0
TMP = Path(tempfile.gettempdir()) / "deepnncar-issue12"
PART_LD_FRAMES = 10  # each part's own report is thrown away; the final one runs the lane-detection section in full


@dataclass
class Task:
    name: str
    argv: list[str]
    needs_qtable: bool = False
    log: Path | None = None
    proc: subprocess.Popen | None = None
    record: dict[str, Any] = field(default_factory=dict)


def part(
    track: str, speed: float, strategies: tuple[str, ...], seeds: tuple[int, ...], args: argparse.Namespace
) -> Task:
    name = f"{track}-{speed:.2f}-{'+'.join(strategies)}-s{'.'.join(map(str, seeds))}"
    argv = [
        *deepnncar(),
        "report",
        "--tracks",
        track,
        "--speed",
        f"{speed:g}",
        "--strategy",
        ",".join(strategies),
        "--seeds",
        ",".join(map(str, seeds)),
        "--laps",
        str(args.laps),
        "--cache",
        str(args.cache),
        "--out",
        str(args.work / "parts" / name),
        "--ld-frames",
        str(PART_LD_FRAMES),
        "--jobs",
        "1",
    ]
    return Task(name, argv, needs_qtable="dw" in strategies)


def sweep_parts(args: argparse.Namespace) -> list[Task]:
    """The sweep in the order it should run: the goal cells at seeds 0-2, then (full) track 1's goal cells at seeds
    3-4 and simplex there, then every other cell from 0.65 m/s down (track 3's seeds 3-4 first at each speed)."""
    goal = [("track1", v, ("cv", "lec", "fw")) for v in (0.65, 0.55)]
    goal += [("track1", v, ("dw",)) for v in (0.65, 0.55)]
    for v in SPEEDS_DOWN:
        goal += [("track3", v, ("cv", "lec")), ("track3", v, ("dw",))]
    first = (0, 1, 2)
    tasks = [part(t, v, s, first, args) for t, v, s in goal]
    if args.reduced:
        return tasks
    rest = (3, 4)
    every = (*first, *rest)
    tasks += [part(t, v, s, rest, args) for t, v, s in goal if t == "track1"]
    # then track 1's goal cells complete (simplex), then the rest from the fastest set speed down: at each speed
    # track 3's seeds 3-4, its fw and simplex, then track 1's slower cells (slow runs cost most and decide no goal)
    tasks += [part("track1", v, ("simplex",), every, args) for v in (0.65, 0.55)]
    for v in SPEEDS_DOWN:
        tasks += [part(t, s_v, s, rest, args) for t, s_v, s in goal if t == "track3" and s_v == v]
        tasks.append(part("track3", v, ("fw", "simplex"), every, args))
        if v < 0.55:
            tasks += [part("track1", v, NO_QTABLE, every, args), part("track1", v, ("dw",), every, args)]
    return tasks


def deepnncar() -> list[str]:
    exe = Path(sys.executable).with_name("deepnncar")
    return [short(exe)] if exe.exists() else [short(Path(sys.executable)), "-m", "deepnncar.cli"]


def short(path: Path) -> str:
    """A path as the checkout names it (the pipeline runs from its root), so the records hold no worktree prefix."""
    return os.path.relpath(path, ROOT) if path.is_relative_to(ROOT) else str(path)


def explore_task(args: argparse.Namespace) -> Task:
    argv = [
        *deepnncar(),
        "explore",
        "--track",
        "track1",
        "--runs",
        str(args.runs),
        "--steps",
        str(args.steps),
        "--seed",
        str(args.seed),
        "--out",
        str(QTABLE),
        "--force",
        "--no-progress",
    ]
    return Task("explore", argv, log=QTABLE.with_suffix(".txt"))


def rules_task(args: argparse.Namespace) -> Task:
    """The unvisited-state rules on track 2 with the new table, into the same run cache."""
    argv = [
        short(Path(sys.executable)),
        "scripts/compare_unvisited_rules.py",
        "--out",
        str(args.rules_out),
        "--track",
        "track2",
        "--speeds",
        args.rules_speeds,
        "--seeds",
        args.rules_seeds,
        "--laps",
        str(args.laps),
        "--jobs",
        "1",
        "--qtable",
        str(QTABLE),
        "--cache",
        str(args.cache),
        "--progress",
        str(args.work / "logs" / "unvisited-rules-progress.txt"),
    ]
    return Task("unvisited-rules", argv, needs_qtable=True)


def diagnose_task(args: argparse.Namespace) -> Task:
    """DW's out-of-track events in the sweep's runs (from the cache), goal cells and track 3."""
    argv = [
        short(Path(sys.executable)),
        "scripts/diagnose_dw.py",
        "--cache",
        str(args.cache),
        "--out",
        str(args.diagnose_out),
        "--tracks",
        "track1,track3",
        "--speeds",
        ",".join(f"{v:g}" for v in SPEEDS_DOWN),
        "--seeds",
        "0,1,2" if args.reduced else "0,1,2,3,4",
        "--laps",
        str(args.laps),
    ]
    return Task("diagnose-dw", argv)


def report_tasks(args: argparse.Namespace) -> list[Task]:
    inputs = args.out / "inputs"
    seeds = "0,1,2" if args.reduced else "0,1,2,3,4"
    forecast = [short(Path(sys.executable)), "scripts/forecast_vs_actual.py", "--out", str(inputs)]
    report = [
        *deepnncar(),
        "report",
        "--out",
        str(args.out),
        "--seeds",
        seeds,
        "--laps",
        str(args.laps),
        "--cache",
        str(args.cache),
        "--cached-only",
        "--ld-frames",
        str(args.ld_frames),
        "--jobs",
        "2",
        "--forecast",
        str(inputs / "forecast.csv"),
        "--monitor-log",
        str(inputs / "monitor.jsonl"),
    ]
    return [Task("forecast", forecast), Task("report", report)]


def plan(args: argparse.Namespace) -> tuple[list[Task], list[Task]]:
    """(the queue run_sweep schedules, the steps run one after another once it is done)."""
    queue = [] if args.skip_explore else [explore_task(args)]
    rules = [rules_task(args)] if args.rules_seeds else []
    queue += rules if args.rules_first else []
    queue += [] if args.skip_sweep else sweep_parts(args)
    queue += [] if args.rules_first else rules
    return queue, [*report_tasks(args), diagnose_task(args)]


def utc_now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def stop_time(text: str | None) -> dt.datetime | None:
    if text is None:
        return None
    try:
        hh, mm = (int(x) for x in text.split(":"))
        at = utc_now().replace(hour=hh, minute=mm, second=0, microsecond=0)
    except ValueError:
        print(f"--stop-at: {text!r} is not HH:MM (UTC)", file=sys.stderr)
        raise SystemExit(2) from None
    return at


def start(task: Task, args: argparse.Namespace) -> None:
    task.log = task.log or args.work / "logs" / f"{task.name}.log"
    task.log.parent.mkdir(parents=True, exist_ok=True)
    print(f"[{utc_now():%H:%M:%S}] start {task.name}: {shlex.join(task.argv)}", flush=True)
    task.record = {
        "name": task.name,
        "command": shlex.join(task.argv),
        "log": str(task.log),
        "start_utc": utc_now().isoformat(),
    }
    task.record["t0"] = time.monotonic()
    with open(task.log, "w") as fh:  # the child keeps its own copy of the descriptor
        task.proc = subprocess.Popen(task.argv, stdout=fh, stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)


def finish(task: Task, stopped: bool = False) -> dict[str, Any]:
    assert task.proc is not None
    rc = task.proc.returncode
    rec = dict(task.record)
    rec["wall_s"] = round(time.monotonic() - rec.pop("t0"), 1)
    rec["returncode"] = rc
    rec["stopped_at_deadline"] = stopped
    print(
        f"[{utc_now():%H:%M:%S}] end {task.name}: exit {rc}, {rec['wall_s']:.0f} s{' (stopped)' if stopped else ''}",
        flush=True,
    )
    return rec


def stop(task: Task) -> None:
    """SIGTERM to the part's own process group (it and its worker processes), SIGKILL if it lingers."""
    assert task.proc is not None
    with_group = os.getpgid(task.proc.pid)
    os.killpg(with_group, signal.SIGTERM)
    try:
        task.proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(with_group, signal.SIGKILL)
        task.proc.wait()


def run_sweep(queue: list[Task], args: argparse.Namespace, records: list[dict[str, Any]]) -> bool:
    """Runs `queue` args.slots at a time (explore counts as one); dw parts wait for explore. False if explore failed."""
    deadline = stop_time(args.stop_at)
    running: list[Task] = []
    explore_ok: bool | None = None if any(t.name == "explore" for t in queue) else True
    while queue or running:
        now = utc_now()
        late = deadline is not None and now >= deadline
        for task in list(running):
            overdue = late and task.name != "explore" and (now - deadline).total_seconds() > args.grace
            if overdue:
                stop(task)
            if task.proc is not None and task.proc.poll() is not None:
                running.remove(task)
                records.append(finish(task, stopped=overdue))
                write_records(records, args)
                if task.name == "explore":
                    explore_ok = task.proc.returncode == 0
                    if not explore_ok:
                        print(f"explore failed (exit {task.proc.returncode}); see {task.log}", file=sys.stderr)
        if late:
            skipped = [t.name for t in queue]
            if skipped:
                print(f"[{now:%H:%M:%S}] --stop-at {args.stop_at}: not started: {', '.join(skipped)}", flush=True)
                records.append({"not_started_at_deadline": skipped})
            queue.clear()
        while len(running) < args.slots:
            ready = [t for t in queue if not t.needs_qtable or explore_ok]
            if not ready:
                break
            queue.remove(ready[0])
            start(ready[0], args)
            running.append(ready[0])
        if explore_ok is False:
            queue[:] = [t for t in queue if not t.needs_qtable]
        if queue or running:
            time.sleep(POLL_S)
    return explore_ok is not False


def write_records(records: list[dict[str, Any]], args: argparse.Namespace) -> None:
    (args.work / "pipeline.json").write_text(json.dumps(records, indent=2) + "\n")


def run_serial(tasks: list[Task], args: argparse.Namespace, records: list[dict[str, Any]]) -> bool:
    for task in tasks:
        start(task, args)
        assert task.proc is not None
        task.proc.wait()
        records.append(finish(task))
        write_records(records, args)
        if task.proc.returncode != 0:
            print(f"{task.name} failed; see {task.log}", file=sys.stderr)
            return False
    return True


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reduced", action="store_true", help="the goal cells alone, seeds 0-2 (69 runs)")
    p.add_argument("--runs", type=int, default=40, help="exploration runs (README: 40, docs/strategies.md's study)")
    p.add_argument("--steps", type=int, default=1000, help="decisions per exploration run (paper: 1000)")
    p.add_argument("--seed", type=int, default=0, help="exploration seed")
    p.add_argument("--laps", type=int, default=10, help="laps per comparison run (issue 12: 10)")
    p.add_argument("--ld-frames", type=int, default=300, help="frames of the final report's lane-detection section")
    p.add_argument("--skip-explore", action="store_true", help="compare with the Q-table already in qtables/")
    p.add_argument("--skip-sweep", action="store_true", help="build the report from the cache alone")
    p.add_argument("--stop-at", help="HH:MM UTC after which no part of the sweep starts")
    p.add_argument("--grace", type=float, default=300.0, help="seconds a running part may go on after --stop-at")
    p.add_argument("--cache", type=Path, default=TMP / "cache", help="the run cache")
    p.add_argument("--work", type=Path, default=TMP, help="logs and part reports")
    p.add_argument("--out", type=Path, default=Path("docs/report"), help="the report's folder")
    p.add_argument("--slots", type=int, default=2, help="processes at a time (each part runs --jobs 1)")
    p.add_argument("--rules-seeds", help="also compare the unvisited-state rules on track 2 with these seeds")
    p.add_argument(
        "--rules-first",
        action="store_true",
        help="queue that comparison before the sweep (it still waits for the table)",
    )
    p.add_argument("--rules-speeds", default="0.65", help="set speeds (DW's ceiling) of that comparison")
    p.add_argument("--rules-out", type=Path, default=Path("docs/unvisited-rules.json"), help="its JSON")
    p.add_argument(
        "--diagnose-out", type=Path, default=Path("docs/diagnosis-dw/failures.json"), help="DW's failures, JSON"
    )
    p.add_argument("--dry-run", action="store_true", help="print the commands in order and stop")
    args = p.parse_args()
    os.chdir(ROOT)
    args.work.mkdir(parents=True, exist_ok=True)
    if subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True).stdout.strip():
        print("note: the checkout has uncommitted changes; explore's provenance records HEAD only", file=sys.stderr)
    queue, final = plan(args)
    if args.dry_run:
        for task in [*queue, *final]:
            print(f"{task.name}: {shlex.join(task.argv)}")
        return 0
    records: list[dict[str, Any]] = []
    t0 = time.monotonic()
    ok = run_sweep(queue, args, records)
    ok = run_serial(final, args, records) and ok
    records.append({"total_wall_s": round(time.monotonic() - t0, 1), "reduced": args.reduced, "argv": sys.argv[1:]})
    write_records(records, args)
    shutil.copyfile(args.work / "pipeline.json", args.out / "pipeline.json")
    print(f"wrote {args.out}/report.md; every command and its wall time in {args.out}/pipeline.json")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
