"""The desk client against the simulated car on loopback (real stack, real CurveZMQ tcp, headless pygame).

One `deepnncar up --mode data-collection` for the module; the tests run in file order against it: an unknown
client is refused; the scripted client drives, records a dataset and B stops the car; a killed client makes the DMA
stop the car and the stop holds (judged on GPIO's record, in order; scripts/demo_client.py measures the time to
neutral, docs/client.md); the livestream shows frames with the lane overlay; autonomous mode + e-stop.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import pytest
from stack_helpers import record_actuations, stop_that_held, stop_up, wait_for_stops
from wire import make

from deepnncar.lec.dataset import read_dataset
from deepnncar.messaging.bus import Bus, TcpLink
from deepnncar.messaging.curve import CurveClient, generate_keypair

pytestmark = pytest.mark.stack
GUARD_S = 60.0  # bounds a broken test only
NEUTRAL = 15.0


def free_base_port() -> int:
    """A port P with P, P+1, P+2 free right now."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port > 65000:
            continue
        try:
            for p in (port + 1, port + 2):
                with socket.socket() as s:
                    s.bind(("127.0.0.1", p))
            return port
        except OSError:
            continue
    raise RuntimeError("no free port triple")


@dataclass
class Car:
    address: str
    keys: Path
    runtime_dir: Path
    dataset: Path
    tmp: Path
    actuations: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def since(self, t: float) -> list[dict[str, Any]]:
        with self.lock:
            return [f for t_recv, f in self.actuations if t_recv >= t]


@pytest.fixture(scope="module")
def car(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Car]:
    tmp = tmp_path_factory.mktemp("client")
    keys = tmp / "keys"
    generate_keypair(keys, "car")
    generate_keypair(keys, "desk")
    generate_keypair(tmp / "strangers", "intruder")
    (keys / "desk-clients").mkdir()
    (keys / "desk-clients" / "desk.key").write_bytes((keys / "desk.key").read_bytes())
    address = f"tcp://127.0.0.1:{free_base_port()}"
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["TMPDIR"] = str(tmp)
    dataset = tmp / "drive"
    up = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "deepnncar.cli",
            "up",
            "--mode",
            "data-collection",
            "--hal",
            "sim",
            "--quiet",
            "--duration",
            "300",
            "--listen",
            address,
            "--keys",
            str(keys),
            "--dataset",
            str(dataset),
            "--log",
            str(tmp / "actors.log"),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    deadline = time.monotonic() + GUARD_S
    runtime = None
    while runtime is None and time.monotonic() < deadline:
        found = [p for p in tmp.glob("deepnncar-*") if (p / "gpio.actuation.sock").exists()]
        runtime = found[0] if found else None
        time.sleep(0.1)
    assert runtime is not None, "the stack did not start"
    c = Car(address, keys, runtime, dataset, tmp)
    stop = threading.Event()
    watcher = threading.Thread(target=record_actuations, args=(c.runtime_dir, c.actuations, c.lock, stop), daemon=True)
    watcher.start()
    _wait_for_link(c)
    yield c
    stop.set()
    watcher.join(timeout=5)
    stop_up(up)


def _wait_for_link(car: Car) -> None:
    """Until the car's telemetry reaches an allowed client."""
    curve = CurveClient(car.keys / "desk.key_secret", car.keys / "car.key")
    tel = car.address.rsplit(":", 1)
    link = TcpLink(f"{tel[0]}:{int(tel[1]) + 1}", curve)
    with Bus(None, "test-desk", tcp={"link.telemetry": link}) as bus:  # tcp only: no runtime directory
        assert bus.subscriber("link.telemetry").recv(GUARD_S * 1000) is not None


def client(car: Car, *args: str, script: list[dict[str, Any]] | None = None) -> subprocess.Popen[bytes]:
    desk_tmp = car.tmp / "desk-tmp"  # the client's temp dir: a test can see it leaves nothing there
    desk_tmp.mkdir(exist_ok=True)
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", TMPDIR=str(desk_tmp))
    env.pop("XDG_RUNTIME_DIR", None)
    extra: list[str] = []
    if script is not None:
        path = car.tmp / f"script-{time.monotonic_ns()}.jsonl"
        path.write_text("".join(json.dumps(e) + "\n" for e in script))
        extra = ["--script", str(path)]
    return subprocess.Popen(
        [sys.executable, "-m", "deepnncar.cli", "client", "--car", car.address, "--keys", str(car.keys), *extra, *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def finish(proc: subprocess.Popen[bytes]) -> None:
    _out, err = proc.communicate(timeout=GUARD_S)
    assert proc.returncode == 0, err.decode()[-2000:]


def test_unknown_client_cannot_drive_or_watch(car: Car) -> None:
    pytest.importorskip("pygame")
    curve = CurveClient(car.tmp / "strangers" / "intruder.key_secret", car.keys / "car.key")
    host, port = car.address.rsplit(":", 1)
    links = {"link.command": TcpLink(car.address, curve), "link.telemetry": TcpLink(f"{host}:{int(port) + 1}", curve)}
    t0 = time.monotonic()
    with Bus(None, "intruder", tcp=links) as bus:
        push = bus.pusher("link.command")
        tel = bus.subscriber("link.telemetry")
        got_telemetry = False
        for seq in range(1, 46):  # 1.5 s at 30 Hz: ask for data-collection with throttle, every message
            push.send(
                make(
                    "client_command",
                    {
                        "session": 9,
                        "seq": seq,
                        "t_sent": time.monotonic(),
                        "steering_duty": 12.0,
                        "throttle_duty": 15.68,
                        "set_speed_mps": 0.3,
                        "request": "data-collection",
                        "request_id": 1,
                    },
                )
            )
            got_telemetry = got_telemetry or tel.recv(33) is not None
    assert not got_telemetry
    assert not [f for f in car.since(t0) if f["reason"] == "command"]  # nothing drove the car


def test_client_drives_records_and_b_stops(car: Car) -> None:
    pytest.importorskip("pygame")
    shot = car.tmp / "drive.png"
    summary = car.tmp / "drive.json"
    t0 = time.monotonic()
    # full trigger: the scripted driver steers at full lock (the paper's lane rule), which slows the car (cornering
    # drag, docs/simulator.md), and the opto-coupler reads 0 below ~0.25 m/s (one pulse per 0.251 m, 0 after 1 s)
    proc = client(
        car,
        "--driver",
        "lanes",
        "--driver-throttle",
        "1.0",
        "--duration",
        "10",
        "--screenshot",
        str(shot),
        "--screenshot-at",
        "4",
        "--summary",
        str(summary),
        script=[{"t": 1.0, "button": 2}, {"t": 8.0, "button": 1}],
    )
    finish(proc)
    t_end = time.monotonic()
    seen = json.loads(summary.read_text())
    # counts, not rates: the frame, command and record rates fall with this machine's load (at load 14, 25 Hz of
    # commands, 11-14 records/s); scripts/demo_client.py prints the command rate
    assert seen["frames"] > 30 and seen["commands"] > 100 and seen["screenshot"]
    assert seen["telemetry"]["estop"] and seen["telemetry"]["reason"] == "client e-stop"
    drove = [(t, f) for t, f in car.actuations if t >= t0 and f["reason"] == "command" and f["throttle_duty"] > NEUTRAL]
    assert len(drove) > 30
    # B at 8 s of 10: the scripted driver kept its trigger pressed for 2 s more, and the car stayed stopped
    last_drive = drove[-1][0]
    assert t_end - last_drive > 1.0
    assert [f for t, f in car.actuations if t > last_drive and f["reason"] == "stop"], "B did not stop the car"
    records = read_dataset(car.dataset)
    assert len(records) > 30
    assert max(r.throttle_duty for r in records) > NEUTRAL and max(r.speed_mps or 0 for r in records) > 0.1
    assert len({round(r.steering_duty, 1) for r in records}) >= 2  # it steered
    assert cv2.imread(str(shot)) is not None and t_end > t0


def test_killed_client_leaves_the_throttle_neutral(car: Car) -> None:
    pytest.importorskip("pygame")
    t0 = time.monotonic()
    proc = client(car, "--driver", "lanes", "--duration", "30", script=[{"t": 0.5, "button": 7}])  # Start: resume
    deadline = t0 + GUARD_S
    while time.monotonic() < deadline:
        if len([f for f in car.since(t0) if f["reason"] == "command" and f["throttle_duty"] > NEUTRAL]) > 30:
            break
        time.sleep(0.02)
    assert [f for f in car.since(t0) if f["reason"] == "command"], "the client never drove"
    proc.send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    proc.wait(timeout=GUARD_S)
    applied = wait_for_stops(lambda: car.since(t_kill), 3, GUARD_S, "killed client")
    stop = stop_that_held(applied, NEUTRAL)  # the link's lost-client rule, not only GPIO's watchdog
    with car.lock:
        t_stop = next(t for t, f in car.actuations if f is stop)
    print(f"\nkill -> stop applied {1000 * (t_stop - t_kill):.0f} ms")  # shown with pytest -s; not judged here
    assert not list((car.tmp / "desk-tmp").glob("deepnncar-*")), "the killed client left a runtime directory"


def test_livestream_shows_frames_with_the_lane_overlay(car: Car) -> None:
    pytest.importorskip("pygame")
    shot = car.tmp / "livestream.png"
    summary = car.tmp / "livestream.json"
    # Y at once: the killed client's lease may still be lapsing (link.lease_timeout_s, 1 s); the press must wait, not
    # be lost (tests/test_lease.py)
    finish(
        client(
            car,
            "--duration",
            "5",
            "--screenshot",
            str(shot),
            "--screenshot-at",
            "4",
            "--summary",
            str(summary),
            script=[{"t": 0.3, "button": 3}],
        )
    )
    seen = json.loads(summary.read_text())
    assert seen["telemetry"]["mode"] == "livestream" and seen["frames"] > 30
    image = cv2.imread(str(shot))
    view = image[:480, :640]

    def count(bgr: tuple[int, int, int]) -> int:
        return int(((view[:, :, 0] == bgr[0]) & (view[:, :, 1] == bgr[1]) & (view[:, :, 2] == bgr[2])).sum())

    found, missing = count((0, 220, 255)), count((0, 0, 255))  # each ROI's box: lane seen / not seen
    assert found + missing > 100  # both ROI boxes are drawn over the frame
    # the Canny edges of the white mask are drawn where tape is in view; the car may stand where its detector sees
    # none (the lane detector's STOP), and then both boxes say so
    assert count((0, 255, 0)) > 100 or (found == 0 and missing > 100)


def test_a_press_right_after_the_last_client_quit_waits_for_its_lease(
    car: Car, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The desk client started again at once (in this process, so within ~0.1 s): its X lands while the old
    client's lease (link.lease_timeout_s, 1 s) is lapsing, and must apply when it lapses, not be lost (a fresh-clone
    CI run lost an A press so)."""
    pytest.importorskip("pygame")
    from deepnncar.client.app import ClientOptions, run_client

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")

    def run(duration_s: float, script: list[dict[str, Any]]) -> dict[str, Any]:
        secret, public = car.keys / "desk.key_secret", car.keys / "car.key"
        return run_client(ClientOptions(car.address, secret, public, duration_s=duration_s, script=script))

    first = run(3.0, [])  # it takes the lease once the one the livestream client left has lapsed
    assert first["telemetry"] is not None and first["telemetry"]["driver"] == first["session"], "never drove"
    second = run(4.0, [{"t": 0.0, "button": 2}])  # X: data-collection, recording
    assert second["requests"] == 1
    t = second["telemetry"]
    assert t["driver"] == second["session"] and t["mode"] == "data-collection" and t["recording"], (
        f"the X pressed within the old client's lease was lost: {t}"
    )


def test_autonomous_mode_and_b_from_the_client(car: Car) -> None:
    pytest.importorskip("pygame")
    t0 = time.monotonic()
    summary = car.tmp / "auto.json"
    finish(
        client(
            car, "--duration", "8", "--summary", str(summary), script=[{"t": 0.3, "button": 0}, {"t": 6.0, "button": 1}]
        )
    )
    t_end = time.monotonic()
    auto = [t for t, f in car.actuations if t >= t0 and f["reason"] == "command" and f["throttle_duty"] > NEUTRAL]
    assert len(auto) > 30  # the DMA drove (A), with no throttle from the client
    assert t_end - auto[-1] > 1.0  # B at 6 s of 8: stopped, and it stayed stopped
    assert [f for t, f in car.actuations if t > auto[-1] and f["reason"] == "stop"]
    assert json.loads(summary.read_text())["telemetry"]["theta_cv"] is not None  # the DMA's trace reaches the client
