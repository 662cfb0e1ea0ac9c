"""Starting `deepnncar up` as a real process from a test: a private runtime directory and one command line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from deepnncar.messages import fields_of
from deepnncar.messaging.bus import Bus


def private_env(folder: Path) -> dict[str, str]:
    """The run's runtime directory goes under `folder`, so a test can see that nothing is left behind."""
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["TMPDIR"] = str(folder)
    return env


def up_command(folder: Path, *args: str) -> list[str]:
    """`deepnncar up` on the simulated HAL, quiet, with its report and actor log in `folder`."""
    return [
        sys.executable, "-m", "deepnncar.cli", "up", "--hal", "sim", "--quiet",
        "--report", str(folder / "r.json"), "--log", str(folder / "actors.log"), *args,
    ]  # fmt: skip


def start_up(folder: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        up_command(folder, *args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=private_env(folder)
    )


def run_up(folder: Path, *args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        up_command(folder, *args), capture_output=True, text=True, timeout=timeout, env=private_env(folder)
    )


def stop_up(up: subprocess.Popen[str], grace_s: float = 30) -> None:
    """Ctrl-C, as a user stops the stack; killed only if it does not stop within grace_s."""
    up.send_signal(signal.SIGINT)
    try:
        up.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        up.kill()
        up.wait()


def record_actuations(
    runtime_dir: Path,
    into: list[tuple[float, dict[str, Any]]],
    lock: threading.Lock,
    stop: threading.Event,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Append the GPIO actor's actuations, stamped with `clock` on arrival, until `stop` is set (run in a thread)."""
    bus = Bus(runtime_dir, "test-watch")
    sub = bus.subscriber("gpio.actuation")
    try:
        while not stop.is_set():
            msg = sub.recv(50)
            if msg is not None:
                with lock:
                    into.append((clock(), fields_of(msg)))
    finally:
        bus.close()


def stop_that_held(applied: list[dict[str, Any]], neutral_throttle: float) -> dict[str, Any]:
    """The first `stop` in GPIO's own record of what it applied (`gpio.actuation`, in its order), checked to hold.

    A stop is the DMA's command on the link's word (an e-stop, a silent or a lost client), not GPIO's watchdog.
    Holding: every actuation after it is neutral, and none of them is a cycle's `command` (the DMA sends GPIO its
    commands on one PUB socket, so a driving command decided before the stop can only come before it). This is an
    order, not a wall-clock bound: load delays the stop but cannot reorder GPIO's record. The time bounds behind it
    are tested on a fake clock (tests/test_lease.py, tests/test_client_controls.py, tests/test_actuation.py) and
    measured by scripts/demo_client.py (docs/client.md)."""
    first = next((i for i, f in enumerate(applied) if f["reason"] == "stop"), None)
    tail = [(f["reason"], f["throttle_duty"]) for f in applied[-5:]]
    assert first is not None, f"GPIO applied no stop (its last actuations: {tail})"
    after = applied[first:]
    drove = [f for f in after if f["reason"] == "command" or f["throttle_duty"] != neutral_throttle or not f["neutral"]]
    assert not drove, f"GPIO drove after the stop: {drove[:3]}"
    return applied[first]


def wait_for_stops(
    record: Callable[[], list[dict[str, Any]]], count: int, guard_s: float, what: str = "a stop"
) -> list[dict[str, Any]]:
    """`record()` (GPIO's actuations so far, in order) once it holds `count` stops, so a stop that did not hold
    would show after it; `guard_s` bounds a broken run only."""
    deadline = time.monotonic() + guard_s
    while True:
        applied = record()
        if sum(f["reason"] == "stop" for f in applied) >= count:
            return applied
        assert time.monotonic() < deadline, f"{what}: GPIO applied fewer than {count} stops"
        time.sleep(0.05)
