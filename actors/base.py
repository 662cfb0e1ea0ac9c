"""What every actor process shares: its config, its Bus, heartbeats, and a clean stop on SIGTERM."""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from deepnncar.config import Config
from deepnncar.messages import Heartbeat
from deepnncar.messaging.bus import Bus, Pusher
from deepnncar.messaging.runtime_dir import resolved_config_path


@dataclass
class ActorContext:
    name: str
    config: Config
    runtime_dir: Path
    bus: Bus
    log: logging.Logger
    stopping: bool = False
    _last_beat: float = field(default=0.0, repr=False)
    _heartbeat: Pusher | None = field(default=None, repr=False)

    def heartbeat(self, now: float | None = None) -> None:
        """Send a heartbeat when one is due; call it from the actor's loop at least every 100 ms."""
        now = time.monotonic() if now is None else now
        if now - self._last_beat < self.config.runtime.heartbeat_period_s:
            return
        self._last_beat = now
        if self._heartbeat is None:
            self._heartbeat = self.bus.pusher("supervisor.heartbeat")
        self._heartbeat.send(
            Heartbeat(
                name=self.name,
                pid=os.getpid(),
                t=now,
                rejected=int(self.bus.rejected.total()),
                handled=int(self.bus.handled.total()),
            )
        )


def make_logger(name: str) -> logging.Logger:
    log = logging.getLogger(f"deepnncar.{name}")
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(f"%(asctime)s {name}[%(process)d] %(levelname)s %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False
    return log


def open_context(name: str, runtime_dir: Path) -> ActorContext:
    config = Config.model_validate_json(resolved_config_path(runtime_dir).read_text())
    log = make_logger(name)
    ctx = ActorContext(
        name=name,
        config=config,
        runtime_dir=runtime_dir,
        bus=Bus(runtime_dir, name, log, dims=config.image_dims()),
        log=log,
    )

    def request_stop(_signum: int, _frame: object) -> None:
        ctx.stopping = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    return ctx
