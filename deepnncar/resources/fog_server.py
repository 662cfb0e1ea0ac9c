"""The fog device's process (`deepnncar fog`): hosts the RL task while the car's RM has offloaded it, and the small
supervisor that restarts it when it crashes."""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

from deepnncar.build import load_agent
from deepnncar.config import Config
from deepnncar.messaging.bus import Bus
from deepnncar.resources.fog_link import DEFAULT_FOG_KEY, server_bus
from deepnncar.resources.rl_service import RlService

POLL_MS = 100
RESTART_BACKOFF_S = (0.5, 10.0)  # first delay, and the cap it doubles up to
HEALTHY_RUN_S = 60.0  # a child that ran this long starts the backoff over
USER_ERROR = 2  # bad keys, address or config: restarting cannot fix it
STOP_GRACE_S = 10.0


class FogServer:
    """Binds fog.rl.decide (PORT) and fog.control (PORT + 1); inactive until the car imports the task."""

    def __init__(
        self,
        cfg: Config,
        runtime_dir: Path | None,
        listen: str,
        keys_dir: Path,
        log: logging.Logger,
        key_name: str = DEFAULT_FOG_KEY,
    ) -> None:
        agent = load_agent(cfg, learning=cfg.rl.learning, seed=cfg.run.seed)
        self.service = RlService(agent, os.getpid(), active=False, serve_inactive=False)
        self.log = log
        self.bus: Bus = server_bus(runtime_dir, "fog", log, listen, keys_dir, key_name)
        self.decide = self.bus.replier("fog.rl.decide")
        self.control = self.bus.replier("fog.control")
        self.served = 0

    @property
    def addresses(self) -> tuple[str, str]:
        return self.decide.address, self.control.address

    def step(self, timeout_ms: int = POLL_MS) -> None:
        """Answer whatever is waiting (at most one request per link)."""
        for sock in self.bus.poll([self.decide, self.control], timeout_ms):
            msg = sock.recv(0)
            if msg is None:
                continue
            if sock is self.decide:
                reply = self.service.decide(msg)
                if reply is None:
                    self.decide.reply_error("fog device not active: the task is not offloaded here")
                else:
                    self.decide.reply(reply)
                    self.served += 1
            else:
                answer = self.service.control(msg)
                self.control.reply(answer)
                if answer.op != "ping":
                    self.log.info("%s: ok=%s active=%s %s", answer.op, answer.ok, answer.active, answer.reason or "")

    def run(self, stopping: Callable[[], bool]) -> None:
        while not stopping():
            self.step()

    def close(self) -> None:
        self.bus.close()


def _killed_with_parent() -> None:
    """In the child, before exec: Linux SIGKILLs it when the supervisor dies, so a killed `deepnncar fog` takes its
    server down at once, as before it supervised (an orderly stop goes through the supervisor's SIGTERM instead)."""
    pr_set_pdeathsig = 1
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)


def supervise(cmd: list[str], log: logging.Logger, poll_s: float = 0.1) -> int:
    """Run `cmd` (the fog server serving in its own process) and restart it when it exits on a crash: any exit but
    0 (stopped) and 2 (a user error, reported by the child in one line). SIGTERM/SIGINT stop the child and return 0.
    Backoff 0.5 s doubling to 10 s, back to 0.5 s after a run of a minute."""
    stop = {"now": False}

    def request_stop(_signum: int, _frame: object) -> None:
        stop["now"] = True

    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGTERM, signal.SIGINT)}
    backoff = 0.0
    try:
        while True:
            started = time.monotonic()
            child = subprocess.Popen(cmd, preexec_fn=_killed_with_parent)
            while child.poll() is None and not stop["now"]:
                time.sleep(poll_s)
            if stop["now"]:
                _stop(child)
                return 0
            code = child.returncode
            if code in (0, USER_ERROR):
                return code
            ran = time.monotonic() - started
            first, cap = RESTART_BACKOFF_S
            backoff = first if ran > HEALTHY_RUN_S else min(cap, max(first, 2 * backoff))
            log.warning("fog server (pid %d) exited with %d after %.1f s; restarting in %.1f s",
                        child.pid, code, ran, backoff)  # fmt: skip
            deadline = time.monotonic() + backoff
            while time.monotonic() < deadline and not stop["now"]:
                time.sleep(poll_s)
            if stop["now"]:
                return 0
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _stop(child: subprocess.Popen[bytes]) -> None:
    if child.poll() is None:
        child.send_signal(signal.SIGTERM)
        try:
            child.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
