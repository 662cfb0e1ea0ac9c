"""Per-thread CPU and wake-ups of every actor process (`dnc-*`) over a window: `python3 threads.py SECONDS`.

CPU is each thread's run time from /proc/PID/task/TID/schedstat (ns), wake-ups its voluntary context switches
(/proc/PID/task/TID/status); both are printed per cycle at a nominal 30 Hz (divided by SECONDS * 30), so at a load
that slows the cycle the figures understate the cost per real cycle. "*" marks a process's main thread.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

HZ = 30.0

Sample = dict[int, tuple[str, int, int]]  # tid -> (thread name, run ns, voluntary switches)


def actors() -> dict[int, str]:
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            comm = Path(f"/proc/{entry}/comm").read_text().strip()
        except OSError:
            continue
        if comm.startswith("dnc-"):
            found[int(entry)] = comm
    return found


def threads(pid: int) -> Sample:
    out: Sample = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        task = Path(f"/proc/{pid}/task/{tid}")
        try:
            name = (task / "comm").read_text().strip()
            run_ns = int((task / "schedstat").read_text().split()[0])
            status = (task / "status").read_text().splitlines()
            voluntary = next(int(line.split()[1]) for line in status if line.startswith("voluntary_ctxt_switches"))
        except (OSError, ValueError, StopIteration):
            continue
        out[int(tid)] = (name, run_ns, voluntary)
    return out


def main(seconds: float) -> None:
    procs = actors()
    before = {pid: threads(pid) for pid in procs}
    time.sleep(seconds)
    after = {pid: threads(pid) for pid in procs}
    cycles = seconds * HZ
    rows: dict[str, list[tuple[str, bool, float, float]]] = {}
    for pid, comm in procs.items():
        for tid, (name, ns1, v1) in after[pid].items():
            if tid in before[pid]:
                _, ns0, v0 = before[pid][tid]
                rows.setdefault(comm, []).append((name, tid == pid, (ns1 - ns0) / 1e6 / cycles, (v1 - v0) / cycles))
    totals = {comm: sum(r[2] for r in rs) for comm, rs in rows.items()}
    for comm in sorted(totals, key=lambda c: -totals[c]):
        parts = [
            f"{n}{'*' if main else ''}:{ms:.2f}/{w:.1f}w" for n, main, ms, w in rows[comm] if ms > 0.005 or w > 0.05
        ]
        print(f"{comm:14s} {totals[comm]:5.2f} ms/cyc   {'  '.join(parts)}")


if __name__ == "__main__":
    main(float(sys.argv[1]))
