"""How quickly `deepnncar up --hal car` says that pigpiod is down (issue 17: within 2 s), beside the floor of any
command, `deepnncar --help`, measured alternately in one run so that the machine's load hits both alike.

    .venv/bin/python scripts/bench_up_errors.py [--runs N]

Needs no pigpiod on localhost:8888 (it checks). Prints wall and CPU seconds (median over the runs) and the ratios;
on a shared machine the CPU ratio is the steadier one."""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

UP = ["up", "--mode", "autonomous", "--hal", "car", "--strategy", "cv"]
EXPECTED = "deepnncar up: pigpiod at localhost:8888: not running; start it with: sudo pigpiod"


def timed(cmd: list[str]) -> tuple[float, float, subprocess.CompletedProcess[str]]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    with socket.socket() as s:
        if s.connect_ex(("127.0.0.1", 8888)) == 0:
            print("something listens on localhost:8888; stop pigpiod first", file=sys.stderr)
            return 2
    exe = str(Path(sys.executable).with_name("deepnncar"))
    env_ok = "PIGPIO_ADDR" not in os.environ and "PIGPIO_PORT" not in os.environ
    rows: dict[str, list[tuple[float, float]]] = {"up_pigpiod_down": [], "help": []}
    for _ in range(args.runs):
        wall, cpu, done = timed([exe, *UP])
        assert done.returncode == 2 and done.stderr.strip() == EXPECTED, done.stderr
        rows["up_pigpiod_down"].append((wall, cpu))
        wall, cpu, done = timed([exe, "--help"])
        assert done.returncode == 0
        rows["help"].append((wall, cpu))
    out = {
        name: {
            "wall_s_median": statistics.median(w for w, _ in r),
            "wall_s_max": max(w for w, _ in r),
            "cpu_s_median": statistics.median(c for _, c in r),
        }
        for name, r in rows.items()
    }
    out["ratio_wall_up_to_help"] = out["up_pigpiod_down"]["wall_s_median"] / out["help"]["wall_s_median"]
    out["ratio_cpu_up_to_help"] = out["up_pigpiod_down"]["cpu_s_median"] / out["help"]["cpu_s_median"]
    out["load_average_1min"] = os.getloadavg()[0]
    out["runs"] = args.runs
    out["default_pigpiod_address"] = env_ok
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
