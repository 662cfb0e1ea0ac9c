"""The fog server restarts when it crashes: `deepnncar fog` supervises the server process (issue 15).

kill -9 of the server: a new server process comes up on the same address and answers the car's ping (over CurveZMQ,
as the car's resource manager asks); SIGTERM of the supervisor stops both, exit 0; a user error (no keys) is
reported once, exit 2, and not retried.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import subprocess
import sys
import time
import typing
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from wire import make

from deepnncar.commands.keys import make_keys
from deepnncar.messages import RlOp, fields_of
from deepnncar.resources.fog import FogDevice
from deepnncar.resources.fog_link import device_bus

pytestmark = [pytest.mark.stack, pytest.mark.timeout(180)]
WAIT_S = 60.0


def free_port_pair() -> int:
    import socket

    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        try:
            with socket.socket() as s1, socket.socket() as s2:
                s1.bind(("127.0.0.1", port))
                s2.bind(("127.0.0.1", port + 1))
        except OSError:
            continue
        return port
    raise RuntimeError("no free port pair")


def serving_pid(proc: subprocess.Popen[str]) -> int:
    """The pid in the next "serving RL" line the fog server prints."""
    assert proc.stdout is not None
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = proc.stdout.readline()
        if "serving RL" in line:
            return int(line.split("pid ")[1].split()[0])
        if not line:
            break
    raise AssertionError("the fog server did not (re)start")


def ping(keys: Path, address: str) -> dict:
    assert "ping" in typing.get_args(RlOp)
    bus = device_bus(None, "test", logging.getLogger("test"), FogDevice(name="Fog1", address=address), keys)
    try:
        reply = bus.requester("fog.control").request(
            make("rl_control", {"op": "ping", "label": 1, "t_request": time.monotonic()}), 10.0
        )
        assert reply is not None, "no answer to the ping"
        return fields_of(reply)
    finally:
        bus.close()


@pytest.fixture
def keys(tmp_path: Path) -> Path:
    make_keys(tmp_path / "keys", ["fog"])
    return tmp_path / "keys"


@pytest.fixture
def fog(keys: Path) -> Iterator[tuple[subprocess.Popen[str], str]]:
    address = f"tcp://127.0.0.1:{free_port_pair()}"
    cmd = [sys.executable, "-m", "deepnncar.cli", "fog", "--listen", address, "--keys", str(keys)]
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["TMPDIR"] = str(keys.parent)  # a killed server must leave no runtime directory here
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    yield proc, address
    if proc.poll() is None:
        proc.kill()
    proc.wait()


def test_a_crashed_fog_server_is_restarted(fog: tuple[subprocess.Popen[str], str], keys: Path) -> None:
    proc, address = fog
    first = serving_pid(proc)
    assert first != proc.pid, "the server runs in a child of the supervisor"
    assert ping(keys, address)["ok"]
    os.kill(first, signal.SIGKILL)
    second = serving_pid(proc)
    assert second != first and proc.poll() is None
    assert ping(keys, address)["ok"], "the restarted server does not answer"
    assert not list(keys.parent.glob("deepnncar-*")), "the killed server left a runtime directory"
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert f"fog server (pid {first}) exited with -9" in err and "restarting in" in err
    assert not psutil.pid_exists(second) or psutil.Process(second).status() == psutil.STATUS_ZOMBIE


def test_killed_supervisor_takes_the_server_with_it(fog: tuple[subprocess.Popen[str], str]) -> None:
    proc, _address = fog
    child = serving_pid(proc)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and psutil.pid_exists(child):
        if psutil.Process(child).status() == psutil.STATUS_ZOMBIE:
            break
        time.sleep(0.1)
    assert not psutil.pid_exists(child) or psutil.Process(child).status() == psutil.STATUS_ZOMBIE


def test_user_error_is_not_retried(tmp_path: Path) -> None:
    address = f"tcp://127.0.0.1:{free_port_pair()}"
    cmd = [sys.executable, "-m", "deepnncar.cli", "fog", "--listen", address, "--keys", str(tmp_path / "none")]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert "restarting" not in result.stderr and "Traceback" not in result.stderr
    assert len([line for line in result.stderr.splitlines() if line.strip()]) == 1, result.stderr
