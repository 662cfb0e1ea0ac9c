"""Peak PSS and CPU per cycle of `deepnncar up --hal car`: a recorded video for the webcam and the pigpiod stand-in
(tests/pigpio_standin.py) on loopback, zygote and spawn alternately. The car HAL has no simulated world, so this is
the stack that would run on the Pi.

    DEEPNNCAR_CACHE=/tmp/dnc-cache PYTHONPATH=.:tests .venv/bin/python scripts/bench_car_pss.py --duration 20 \
        --out docs/car-pss-bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pigpio_standin import PigpioStandin

from deepnncar.lab.bench import CpuSampler, _tree_pss, actor_names, cpu_per_cycle
from deepnncar.lab.faults import write_track_video


def run_car(strategy: str, start: str, duration_s: float, video: Path, port: int, workdir: Path) -> dict:
    report_path = workdir / f"car-{strategy}-{start}.json"
    cmd = [
        sys.executable, "-m", "deepnncar.cli", "up", "--hal", "car", "--quiet", "--strategy", strategy,
        "--duration", str(duration_s), "--report", str(report_path), "--log", str(workdir / f"car-{start}.log"),
        "--set", f"car.camera_source={video}", "--set", f"runtime.process_start={start}",
    ]  # fmt: skip
    env = {**os.environ, "PIGPIO_ADDR": "127.0.0.1", "PIGPIO_PORT": str(port)}
    launched = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    sampler = CpuSampler()
    peak, peak_tree = 0.0, {}
    while proc.poll() is None:
        sampler.sample(proc.pid)
        tree = _tree_pss(proc.pid)
        if sum(mb for _p, mb in tree) > peak:
            peak, peak_tree = sum(mb for _p, mb in tree), dict(tree)
        time.sleep(1.0)
    if proc.returncode != 0:
        raise SystemExit(f"up --hal car failed: {proc.stderr.read() if proc.stderr else ''}")
    report = json.loads(report_path.read_text())
    names = actor_names(report)
    first = report.get("first_actuation_t")
    return {
        "strategy": strategy,
        "process_start": start,
        "pss_mb": peak,
        "pss_by_actor_mb": {names.get(pid, "other"): mb for pid, mb in peak_tree.items()},
        "cpu_ms": cpu_per_cycle(report, sampler, duration_s),
        "cycles": report["cycles"],
        "startup_s": None if first is None else first - launched,
        "load_avg": os.getloadavg(),
    }


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--strategy", default="dw")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="deepnncar-car-pss-") as tmp, PigpioStandin() as standin:
        video = write_track_video(Path(tmp) / "track.avi", seconds=args.duration + 30)
        for start in ("zygote", "spawn"):
            rows.append(run_car(args.strategy, start, args.duration, video, standin.port, Path(tmp)))
            print(json.dumps(rows[-1]), flush=True)
    args.out.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
