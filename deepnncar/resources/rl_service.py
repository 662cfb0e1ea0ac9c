"""One RL server's logic, shared by the local RL actor and the fog process: answer `rl_request`s and the
`rl_control` ops that move the task (ping, import, export). No sockets here; the caller does the I/O."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from deepnncar.messaging.codec import Message
from deepnncar.resources.handover import empty_arrays, export_agent, import_agent
from deepnncar.rl.agent import QLearningAgent


@dataclass
class RlService:
    """`active`: this server currently owns the task. The local actor serves even while inactive (it is the
    failover path); a fog device refuses while inactive (`serve_inactive=False`), so a stray request is a fast
    error at the DMA rather than a decision made from a stale agent state."""

    agent: QLearningAgent
    pid: int
    active: bool
    serve_inactive: bool
    clock: Callable[[], float] = time.monotonic
    moves: list[dict[str, Any]] = field(default_factory=list)

    def decide(self, fields: dict[str, Any]) -> dict[str, Any] | None:
        """The rl_reply fields, or None when this server must refuse (inactive fog device)."""
        if not self.active and not self.serve_inactive:
            return None
        out = self.agent.decide(float(fields["theta_lec"]), float(fields["theta_cv"]), int(fields["lane_count"]))
        return {
            "label": fields["label"],
            "w_lec": out.w_lec,
            "w_cv": out.w_cv,
            "speed_pwm": out.speed_pwm,
            "t_done": self.clock(),
            "server_pid": self.pid,
        }

    def control(self, msg: Message) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The rl_control_reply (fields, arrays) for one rl_control request."""
        f = msg.fields
        op = f["op"]
        reply: dict[str, Any] = {
            "op": op,
            "label": f["label"],
            "ok": True,
            "active": self.active,
            "server_pid": self.pid,
        }
        arrays = empty_arrays()
        if op == "import":
            try:
                import_agent(self.agent, f, msg.arrays)
            except ValueError as exc:
                reply.update(ok=False, reason=f"import refused: {exc}"[:200])
            else:
                self.active = True
                self.moves.append({"op": "import", "t": self.clock(), "decisions": self.agent.decisions})
        elif op == "export":
            state, arrays = export_agent(self.agent)
            reply.update(state)
            self.active = False
            self.moves.append({"op": "export", "t": self.clock(), "decisions": self.agent.decisions})
        reply["active"] = self.active
        reply["t_done"] = self.clock()
        return reply, arrays
