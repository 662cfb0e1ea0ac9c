"""The decision manager's view of the desk-client link (docs/client.md "Modes and mode switching").

Which action this cycle (deepnncar.link.dma_action), the client's set speed, and the client's command to forward.
In the manual modes the DMA forwards the client's command to GPIO (source "client"); an e-stop or a lost client is
a `stop` command in every mode.
"""

from __future__ import annotations

import time
from typing import Any

from deepnncar.config import Config
from deepnncar.decision import Command, Strategy
from deepnncar.link import dma_action
from deepnncar.messaging.bus import Bus, Publisher
from deepnncar.runtime.bus_controllers import send_command


class DmaLinkGate:
    def __init__(self, bus: Bus, cfg: Config) -> None:
        self.cfg = cfg
        self.sub = bus.subscriber("link.control")
        self.control: dict[str, Any] | None = None
        self.received_at = 0.0
        self.set_speed_mps = cfg.run.speed_mps
        self.stale_s = 3 * cfg.link.control_period_s

    def _take(self, timeout_ms: int) -> None:
        msg = self.sub.recv_latest(timeout_ms)
        if msg is not None:
            self.control = msg.fields
            self.received_at = time.monotonic()

    def action(self) -> str:
        self._take(0)
        now = time.monotonic()
        return dma_action(self.control, now - self.received_at, self.stale_s, self.cfg.run.mode)

    def update_speed(self, strategy: Strategy) -> float | None:
        """The client's set speed (D-pad) as nu for the strategy; the new speed_pwm when it changed."""
        if self.control is None or self.control["set_speed_mps"] == self.set_speed_mps:
            return None
        self.set_speed_mps = float(self.control["set_speed_mps"])
        speed_pwm = self.cfg.actuation.speed_to_duty(self.set_speed_mps)
        if hasattr(strategy, "speed_pwm"):
            strategy.speed_pwm = speed_pwm
        return speed_pwm

    def act(self, action: str, commands: Publisher, label: int) -> None:
        """Send what a non-autonomous cycle sends, then wait for the next control (so the loop never spins)."""
        a = self.cfg.actuation
        c = self.control or {}
        if action == "forward":
            send_command(commands, label, Command(c["steering_duty"], c["throttle_duty"], 0.0, 0.0, False, "client"))
        elif action == "stop":
            neutral = Command(a.neutral_steering_duty, a.neutral_throttle_duty, 0.0, 0.0, True, "link-stop")
            send_command(commands, label, neutral)
        self._take(int(self.cfg.link.control_period_s * 1000))
