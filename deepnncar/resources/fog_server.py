"""The fog device's process (`deepnncar fog`): hosts the RL task while the car's RM has offloaded it."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

from deepnncar.config import Config
from deepnncar.messaging.bus import Bus
from deepnncar.resources.fog_link import DEFAULT_FOG_KEY, server_bus
from deepnncar.resources.rl_service import RlService
from deepnncar.runtime.build import load_agent

POLL_MS = 100


class FogServer:
    """Binds fog.rl.decide (PORT) and fog.control (PORT + 1); inactive until the car imports the task."""

    def __init__(self, cfg: Config, runtime_dir: Path, listen: str, keys_dir: Path, log: logging.Logger,
                 key_name: str = DEFAULT_FOG_KEY) -> None:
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
                reply = self.service.decide(msg.fields)
                if reply is None:
                    self.decide.reply_error("fog device not active: the task is not offloaded here")
                else:
                    self.decide.reply("rl_reply", reply)
                    self.served += 1
            else:
                fields, arrays = self.service.control(msg)
                self.control.reply("rl_control_reply", fields, arrays)
                if msg.fields["op"] != "ping":
                    self.log.info("%s: ok=%s active=%s %s", msg.fields["op"], fields["ok"], fields["active"],
                                  fields.get("reason") or "")

    def run(self, stopping: Callable[[], bool]) -> None:
        while not stopping():
            self.step()

    def close(self) -> None:
        self.bus.close()
