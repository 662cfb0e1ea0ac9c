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
