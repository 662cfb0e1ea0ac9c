"""One RL server's logic, shared by the local RL actor and the fog process: answer `rl_request`s and the
`rl_control` ops that move the task (ping, import, export). No sockets here; the caller does the I/O."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec

from deepnncar.messages import RlControl, RlControlReply, RlReply, RlRequest
from deepnncar.resources.handover import export_agent, import_agent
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

    def decide(self, req: RlRequest) -> RlReply | None:
        """The rl_reply, or None when this server must refuse (inactive fog device)."""
        if not self.active and not self.serve_inactive:
            return None
        out = self.agent.decide(req.theta_lec, req.theta_cv, req.lane_count)
        return RlReply(
            label=req.label,
            w_lec=out.w_lec,
            w_cv=out.w_cv,
            speed_pwm=out.speed_pwm,
            t_done=self.clock(),
            server_pid=self.pid,
        )

    def control(self, msg: RlControl) -> RlControlReply:
        """The rl_control_reply for one rl_control request."""
        state: dict[str, Any] = {}
        reason = None
        if msg.op == "import":
            try:
                import_agent(self.agent, msg)
            except ValueError as exc:
                reason = f"import refused: {exc}"[:200]
            else:
                self.active = True
                self.moves.append({"op": "import", "t": self.clock(), "decisions": self.agent.decisions})
        elif msg.op == "export":
            state = msgspec.structs.asdict(export_agent(self.agent))
            self.active = False
            self.moves.append({"op": "export", "t": self.clock(), "decisions": self.agent.decisions})
        return RlControlReply(
            **state,
            op=msg.op,
            label=msg.label,
            ok=reason is None,
            reason=reason,
            active=self.active,
            server_pid=self.pid,
            t_done=self.clock(),
        )
