"""Soak: a long autonomous run on the simulated HAL, watching memory, deadlines and restarts (issue 8, part 6).

    .venv/bin/python scripts/soak.py [--minutes 30] [--strategy dw] [--warmup-s 60] [--out docs/soak.json]

Samples every actor's RSS and CPU (and the supervisor's) every --sample-s seconds, with the host's load: the load
average, CPU pressure (/proc/pressure/cpu, "some avg10": the share of time a runnable task waited for a CPU) and how
much of the machine's CPU our stack used against everything else. Memory growth is the last sample against the
first one after the warm-up (imports, model load and caches settle in the first minute). Every missed deadline is
explained from the DMA's traces (`deepnncar.lab.misses`: which actor, which wait), next to the host sample
of that moment. Prints and saves: growth per actor and in total, missed deadlines and cycles (the run's report),
each miss's attribution, and restarts (the report's events; with no fault injected, every restart is unexplained).
Pass criteria (issues 8 and 15): total growth <= 5 %, zero unexplained restarts, and zero missed deadlines or every
miss explained (the report's count equals the attributed misses).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

from deepnncar.commands.common import write_json_atomic
from deepnncar.config import RuntimeParams, load_config
from deepnncar.lab.faults import StackUnderTest
from deepnncar.lab.misses import NEIGHBOURS, Miss, attribute, summary
from deepnncar.messages import fields_of

PSI_CPU = Path("/proc/pressure/cpu")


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


def cpu_pressure() -> float | None:
    """CPU pressure, "some avg10" (%), or None where the kernel has no PSI."""
    try:
        first = PSI_CPU.read_text().splitlines()[0]
    except OSError:
        return None
    return float(dict(kv.split("=") for kv in first.split()[1:])["avg10"])


class HostSampler:
    """The stack's CPU per process and the whole machine's, between two samples (psutil's cpu_percent)."""

    def __init__(self) -> None:
        self.procs: dict[int, psutil.Process] = {}
        psutil.cpu_percent(None)

    def sample(self, stack: StackUnderTest) -> dict[str, Any]:
        pids = dict(stack.pids())
        if stack.popen is not None:
            pids["supervisor"] = stack.popen.pid
        per: dict[str, float] = {}
        for name, pid in pids.items():
            proc = self.procs.get(pid)
            if proc is None:
                proc = self.procs[pid] = psutil.Process(pid)
                with contextlib.suppress(psutil.Error):
                    proc.cpu_percent(None)  # primes it; the first real figure comes next sample
                continue
            with contextlib.suppress(psutil.Error):
                per[name] = proc.cpu_percent(None)
        machine = psutil.cpu_percent(None) * psutil.cpu_count()  # percent of one core, like the per-process figures
        ours = sum(per.values())
        return {
            "load1": os.getloadavg()[0],
            "cpu_pressure_avg10": cpu_pressure(),
            "cpu_machine_pct": machine,
            "cpu_stack_pct": ours,
            "cpu_others_pct": max(0.0, machine - ours),
            "cpu_by_actor_pct": per,
        }


class MissLog:
    """Attributes missed deadlines as the traces arrive, keeping only the traces the attribution still needs."""

    def __init__(self, rt: RuntimeParams, frame_period_s: float) -> None:
        self.rt, self.frame_period_s = rt, frame_period_s
        self.window: list[dict[str, Any]] = []
        self.cursor = 0  # first trace of the window not yet attributed
        self.misses: list[Miss] = []
        self.traces = 0

    def feed(self, traces: list[dict[str, Any]], final: bool = False) -> list[Miss]:
        self.window.extend(traces)
        self.traces += len(traces)
        stop = len(self.window) if final else max(self.cursor, len(self.window) - NEIGHBOURS)
        new = attribute(self.window, self.rt, self.frame_period_s, self.cursor, stop)
        self.misses.extend(new)
        keep_from = max(0, stop - NEIGHBOURS - 1)
        self.window = self.window[keep_from:]
        self.cursor = stop - keep_from
        return new


def drain(stack: StackUnderTest) -> list[dict[str, Any]]:
    """The traces the observer got since the last call (and forget what it holds, so it stays small)."""
    if stack.observer is None:
        return []
    msgs = stack.observer.messages
    n = len(msgs)
    batch = msgs[:n]
    del msgs[:n]  # the observer thread only appends
    return [fields_of(m.msg) for m in batch if m.type == "trace"]


def host_at(samples: list[dict[str, Any]], t: float | None) -> dict[str, Any] | None:
    """The host sample that covers time t (CPU figures are over the interval before each sample)."""
    later = [s for s in samples if t is not None and s["t_mono"] >= t]
    return {k: v for k, v in later[0].items() if k != "rss"} if later else None


def restart_causes(events: list[dict[str, Any]]) -> dict[str, int]:
    """Why each restarted actor went: "hung" (silent > heartbeat_timeout_s; "hung with N others" when several
    went at the same moment: the machine, not the actor) or its exit code."""
    hung_at: dict[float, list[str]] = {}
    for e in events:
        if e["event"] == "hung":
            hung_at.setdefault(round(e["t"], 1), []).append(e["actor"])
    out: dict[str, int] = {}
    for e in events:
        if e["event"] != "exit":
            continue
        together = hung_at.get(round(e["t"], 1), [])
        key = f"exit {e['code']}"
        if e["actor"] in together:
            key = "hung" if len(together) == 1 else f"hung with {len(together) - 1} others"
        out[key] = out.get(key, 0) + 1
    return out


def host_summary(samples: list[dict[str, Any]]) -> dict[str, Any]:
    def stat(key: str) -> dict[str, float] | None:
        values = sorted(s[key] for s in samples if s.get(key) is not None)
        if not values:
            return None
        return {"median": values[len(values) // 2], "max": values[-1]}

    keys = ("load1", "cpu_pressure_avg10", "cpu_machine_pct", "cpu_stack_pct", "cpu_others_pct")
    return {k: stat(k) for k in keys}


def growth(first: dict[str, int], last: dict[str, int]) -> dict[str, float]:
    return {k: 100.0 * (last[k] - first[k]) / first[k] for k in first if k in last and first[k] > 0}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--strategy", default="dw")
    parser.add_argument("--warmup-s", type=float, default=60.0)
    parser.add_argument("--sample-s", type=float, default=5.0)
    parser.add_argument("--out", type=Path, default=Path("soak.json"))
    args = parser.parse_args()
    duration = args.minutes * 60.0
    samples: list[dict[str, Any]] = []
    cfg = load_config(None)
    misses = MissLog(cfg.runtime, 1.0 / cfg.lockstep.frame_rate_hz)
    host = HostSampler()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        stack = StackUnderTest(Path(tmp), args.strategy, duration_s=duration)
        try:
            stack.start()
            t0 = time.monotonic()
            while stack.popen is not None and stack.popen.poll() is None:
                now = time.monotonic()
                samples.append({"t": now - t0, "t_mono": now, "rss": rss_by_actor(stack), **host.sample(stack)})
                for m in misses.feed(drain(stack)):
                    print(f"miss label {m.label}: {'/'.join(m.actors)} on {m.wait}: {m.cause}", flush=True)
                time.sleep(args.sample_s)
            report = stack.finish()
            misses.feed(drain(stack), final=True)
        finally:
            stack.abort()
    after_warmup = [s for s in samples if s["t"] >= args.warmup_s] or samples
    first = after_warmup[0]["rss"]
    # the last sample with every process of the first one: a sample taken while the stack shuts down has fewer
    last = next((s["rss"] for s in reversed(after_warmup) if set(first) <= set(s["rss"])), after_warmup[-1]["rss"])
    per_actor = growth(first, last)
    common = [k for k in first if k in last]
    first_total = sum(first[k] for k in common)
    total = 100.0 * (sum(last[k] for k in common) - first_total) / max(1, first_total)
    restarts = [e for e in report.get("events", []) if e["event"] == "restart"]
    stalls = [e for e in report.get("events", []) if e["event"] == "stall"]
    causes = restart_causes(report.get("events", []))
    attributed = [{**m.row(), "host": host_at(samples, m.t_tick)} for m in misses.misses]
    explained = len(attributed) == report.get("missed_deadlines")
    result = {
        "command": " ".join(["scripts/soak.py", *sys.argv[1:]]),
        "duration_s": report.get("duration_s"),
        "strategy": args.strategy,
        "cycles": report.get("cycles"),
        "missed_deadlines": report.get("missed_deadlines"),
        "traces_seen": misses.traces,
        "misses_attributed": summary(misses.misses),
        "all_misses_explained": explained,
        "misses": attributed,
        "host_load_before": {"load1": load_before[0], "load5": load_before[1], "load15": load_before[2]},
        "host_summary": host_summary(samples),
        "cycle_ms": report.get("cycle_ms"),
        "laps": report.get("laps"),
        "out_of_track": report.get("out_of_track"),
        "unexplained_restarts": len(restarts),
        "restart_causes": causes,
        "supervisor_stalls": stalls,
        "events": report.get("events", []),
        "memory_growth_pct": {"total": total, **per_actor},
        "rss_mb_first": {k: v / 2**20 for k, v in first.items()},
        "rss_mb_last": {k: v / 2**20 for k, v in last.items()},
        "samples": samples,
    }
    write_json_atomic(args.out, result)
    print(f"soak {args.strategy}, {result['duration_s']:.0f} s: cycles {result['cycles']}, missed deadlines "
          f"{result['missed_deadlines']}, unexplained restarts {len(restarts)}, T_R p50/p99 "
          f"{(result['cycle_ms'] or {}).get('p50')}/{(result['cycle_ms'] or {}).get('p99')} ms")  # fmt: skip
    if restarts:
        print(f"restarts (no fault injected: unexplained): {causes}")
    if stalls:
        print(f"supervisor loop stalls (machine starved; heartbeat clocks moved on): {len(stalls)}, longest "
              f"{max(e['gap_s'] for e in stalls):.2f} s")  # fmt: skip
    print(f"misses attributed from the trace: {result['misses_attributed']} (report: {result['missed_deadlines']};"
          f" {'all explained' if explained else 'NOT all explained'})")  # fmt: skip
    print(f"host: load before {load_before[0]:.2f}/{load_before[1]:.2f}/{load_before[2]:.2f}, during "
          f"{result['host_summary']}")  # fmt: skip
    print(f"memory growth after {args.warmup_s:.0f} s warm-up: total {total:+.2f} %")
    for name, pct in sorted(per_actor.items()):
        print(f"  {name:10} {first[name] / 2**20:7.1f} MB -> {last[name] / 2**20:7.1f} MB  {pct:+.2f} %")
    ok = total <= 5.0 and (result["missed_deadlines"] == 0 or explained) and not restarts
    print("PASS" if ok else "FAIL (see figures above)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
