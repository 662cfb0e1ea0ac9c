"""Onboard vs offloaded RL on the simulated car: T_R, nu_MAX = d_S / T_R and speed, with a delay proxy standing in
for the WiFi latency to the fog device (paper 'Experiments on Task Offloading': 0.42 vs 0.34 m/s, 130 vs 140 ms).

    .venv/bin/python scripts/bench_offload.py [--duration 30] [--delays-ms 0,40,80]

Each scenario is one `deepnncar up --strategy dw` run with the RM on; "onboard" never offloads (trigger 85 °C),
the others offload as soon as a fog device is selected (trigger 30 °C) to a `deepnncar fog` process on loopback,
reached through a TCP proxy that delays each direction by the given time. Prints per-placement figures from the
run reports and checks nu_MAX against d_S / T_R.
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from deepnncar.commands.keys import make_keys
from deepnncar.lab.delay_proxy import DelayProxy

SAFE_DISTANCE_M = 0.09


def free_port_pair() -> int:
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        try:
            with socket.socket() as s2:
                s2.bind(("127.0.0.1", port + 1))
            return port
        except OSError:
            continue


def start_fog(keys: Path, port: int) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "deepnncar.cli", "fog", "--listen", f"tcp://127.0.0.1:{port}", "--keys", str(keys)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 30)
    if not ready or "serving RL" not in proc.stdout.readline():
        raise SystemExit("fog process did not start")
    return proc


def run(duration: float, keys: Path, port: int, trigger_c: float, report: Path, log: Path) -> dict:
    devices = f'[{{name: Fog1, address: "tcp://127.0.0.1:{port}"}}]'
    cmd = [
        sys.executable,
        "-m",
        "deepnncar.cli",
        "up",
        "--strategy",
        "dw",
        "--duration",
        str(duration),
        "--quiet",
        "--report",
        str(report),
        "--log",
        str(log),
        "--set",
        "rm.enabled=true",
        "--set",
        f"rm.keys_dir={keys}",
        "--set",
        f"rm.fog_devices={devices}",
        "--set",
        "rm.fog_ping_period_s=1",
        "--set",
        "rm.fog_select_after_s=3",
        "--set",
        "rm.monitor_period_s=2",
        "--set",
        f"rm.offload.trigger_c={trigger_c}",
        "--set",
        "rm.fog_rl_deadline_s=0.3",
    ]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads(report.read_text())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--delays-ms", default="0,40,80", help="one-way delays to the fog device, ms")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-offload-"))
    keys = work / "keys"
    make_keys(keys, ["fog"])
    fog_port = free_port_pair()
    fog = start_fog(keys, fog_port)
    rows = []
    try:
        rep = run(args.duration, keys, fog_port, 85.0, work / "onboard.json", work / "up.log")
        rows.append(("onboard", 0.0, rep, "onboard"))
        for delay_ms in (float(d) for d in args.delays_ms.split(",")):
            proxy_port = free_port_pair()
            proxy = DelayProxy(proxy_port, fog_port, delay_ms / 1000.0).start()
            try:
                rep = run(args.duration, keys, proxy_port, 30.0, work / f"off{delay_ms:.0f}.json", work / "up.log")
            finally:
                proxy.stop()
            rows.append((f"offloaded +{delay_ms:.0f} ms", delay_ms, rep, "offloaded"))
    finally:
        fog.kill()
        fog.wait()
    print(
        f"{'scenario':<20} {'cycles':>6} {'T_R p50':>8} {'T_R p90':>8} {'nu_MAX':>7} {'d_S/p90':>7} "
        f"{'speed':>6} {'missed':>6} {'events':>6}"
    )
    for name, _delay, rep, where in rows:
        off = rep["offload"]
        placed = off["by_placement"].get(where)
        if placed is None:
            print(f"{name:<20} (no cycles {where})")
            continue
        p50, p90 = placed["pipeline_ms"]["p50"], placed["pipeline_p90_ms"]
        v_max = placed["median_v_max_mps"] or float("nan")
        predicted = SAFE_DISTANCE_M / (p90 / 1000.0)
        print(
            f"{name:<20} {placed['cycles']:>6} {p50:>6.1f}ms {p90:>6.1f}ms {v_max:>7.3f} {predicted:>7.3f} "
            f"{placed['mean_measured_speed_mps']:>6.3f} {rep['missed_deadlines']:>6} {len(off['events']):>6}"
        )
    print(
        "T_R: sample published -> command sent, cycles of that placement; nu_MAX: median of the cap in force over "
        "those cycles (m/s); d_S/p90: d_S / T_R p90 of the placement; speed: mean measured (opto) speed, m/s"
    )
    print(f"reports in {work}")


if __name__ == "__main__":
    main()
