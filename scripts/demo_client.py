"""The desk client's "done means", end to end on loopback against the simulated car; prints what it measured.

    .venv/bin/python scripts/demo_client.py --out /tmp/client-demo [--screenshot docs/client.png] [--train]

1. keys (car, desk; desk allow-listed), `deepnncar up --mode data-collection --laps 1`;
2. the headless client with the scripted lane-watching driver: X (record) at 1 s, drives until the lap is done;
3. the recorded dataset: records, and (--train) `deepnncar train` on it for 1 epoch;
4. livestream: Y, a screenshot of the window with the lane overlay;
5. kill -9 of a driving client: time until GPIO applies neutral throttle (repeated --kills times).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from deepnncar.lec.dataset import read_dataset
from deepnncar.messaging.bus import Bus
from deepnncar.messaging.curve import generate_keypair

NEUTRAL = 15.0


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "deepnncar.cli", *args]


def start_car(out: Path, address: str, *extra: str) -> tuple[subprocess.Popen[bytes], Path]:
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["TMPDIR"] = str(out)
    before = set(out.glob("deepnncar-*"))
    proc = subprocess.Popen(
        cli(
            "up",
            "--mode",
            "data-collection",
            "--hal",
            "sim",
            "--quiet",
            "--listen",
            address,
            "--keys",
            str(out / "keys"),
            "--dataset",
            str(out / "drive"),
            "--log",
            str(out / "actors.log"),
            "--report",
            str(out / "report.json"),
            *extra,
        ),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    for _ in range(600):
        new = [p for p in set(out.glob("deepnncar-*")) - before if (p / "gpio.actuation.sock").exists()]
        if new:
            time.sleep(2.0)  # let every actor come up
            return proc, new[0]
        time.sleep(0.05)
    raise SystemExit("the stack did not start")


def client(out: Path, address: str, *args: str, script: list[dict] | None = None) -> subprocess.Popen[bytes]:
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    extra: list[str] = []
    if script:
        path = out / f"script-{time.monotonic_ns()}.jsonl"
        path.write_text("".join(json.dumps(e) + "\n" for e in script))
        extra = ["--script", str(path)]
    return subprocess.Popen(
        cli("client", "--car", address, "--keys", str(out / "keys"), *extra, *args),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )


def kill_to_neutral(out: Path, address: str, runtime: Path) -> float:
    bus = Bus(runtime, "demo-watch")
    sub = bus.subscriber("gpio.actuation")
    proc = client(out, address, "--driver", "lanes", "--duration", "60", script=[{"t": 0.5, "button": 7}])
    driving = 0
    while driving < 30:
        msg = sub.recv(5000)
        if msg is None:
            raise SystemExit("the client did not drive")
        driving += msg.reason == "command" and msg.throttle_duty > NEUTRAL
    proc.send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    proc.wait()
    while True:
        msg = sub.recv(5000)
        if msg is None:
            raise SystemExit("no neutral after the kill")
        if msg.throttle_duty == NEUTRAL:
            bus.close()
            return msg.t_applied - t_kill


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--port", type=int, default=5590)
    ap.add_argument("--screenshot", type=Path)
    ap.add_argument("--train", action="store_true")
    ap.add_argument("--kills", type=int, default=5)
    args = ap.parse_args()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    keys = out / "keys"
    if not (keys / "car.key_secret").exists():
        generate_keypair(keys, "car")
        generate_keypair(keys, "desk")
        (keys / "desk-clients").mkdir(exist_ok=True)
        (keys / "desk-clients" / "desk.key").write_bytes((keys / "desk.key").read_bytes())
    address = f"tcp://127.0.0.1:{args.port}"

    car, _ = start_car(out, address, "--laps", "1")
    t0 = time.monotonic()
    drive = client(
        out,
        address,
        "--driver",
        "lanes",
        "--duration",
        "90",
        "--summary",
        str(out / "lap.json"),
        script=[{"t": 1.0, "button": 2}],
    )
    car.wait(timeout=120)
    lap_s = time.monotonic() - t0
    drive.wait(timeout=120)
    report = json.loads((out / "report.json").read_text())
    records = read_dataset(out / "drive")
    print(
        f"lap: laps {report['laps']}  out-of-track {report['out_of_track']}  interventions "
        f"{report['interventions']}  in {lap_s:.1f} s (client started to lap done), mean speed "
        f"{report['mean_speed_mps']:.3f} m/s"
    )
    steer = sorted({round(r.steering_duty, 1) for r in records})
    print(
        f"dataset {out / 'drive'}: {len(records)} records, steering duties {steer}, max speed "
        f"{max(r.speed_mps or 0 for r in records):.2f} m/s"
    )
    if args.train:
        t = time.monotonic()
        res = subprocess.run(
            cli(
                "train",
                "--data",
                str(out / "drive"),
                "--out",
                str(out / "lec"),
                "--epochs",
                "1",
                "--no-progress",
                "--force",
            ),
            capture_output=True,
            text=True,
        )
        print(
            f"train: exit {res.returncode} in {time.monotonic() - t:.0f} s; "
            f"{'ok: ' + str(out / 'lec.onnx') if (out / 'lec.onnx').exists() else res.stderr[-500:]}"
        )

    car, runtime = start_car(out, address, "--duration", "600")
    try:
        shot = args.screenshot or out / "client.png"
        live = client(
            out,
            address,
            "--driver",
            "lanes",
            "--duration",
            "9",
            "--screenshot",
            str(shot),
            "--screenshot-at",
            "7",
            "--summary",
            str(out / "live.json"),
            script=[{"t": 0.5, "button": 3}],
        )
        live.wait(timeout=60)
        seen = json.loads((out / "live.json").read_text())
        print(
            f"livestream: mode {seen['telemetry']['mode']}, {seen['frames']} frames in 9 s, "
            f"{seen['commands']} commands ({seen['commands'] / 9:.1f} Hz), screenshot {shot}"
        )
        times = [kill_to_neutral(out, address, runtime) for _ in range(args.kills)]
        print(
            "kill -9 -> neutral throttle, ms: "
            + " ".join(f"{1000 * t:.0f}" for t in times)
            + f"  (max {1000 * max(times):.0f})"
        )
    finally:
        car.send_signal(signal.SIGINT)
        car.wait(timeout=60)
    return 0


if __name__ == "__main__":
    sys.exit(main())
