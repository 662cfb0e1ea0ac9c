"""The cycle's Controllers port over the bus, and the decision manager's wire format (requests, replies, command,
trace). The OpenCV controller and the LEC are asked in parallel under one deadline; the RL agent through the
RlRouter (the local RL actor, or a fog device with failover to the local one). A missed reply is None."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from deepnncar.config import Config
from deepnncar.cycle import CycleTrace, Sample, Steer
from deepnncar.decision import Command, CvOutput, RlOutput
from deepnncar.messaging.bus import Bus, Publisher
from deepnncar.messaging.codec import Message
from deepnncar.resources.rl_router import RlRouter


class BusControllers:
    def __init__(self, bus: Bus, cfg: Config, needs: frozenset[str], runtime_dir: Path, log: Any) -> None:
        self.bus = bus
        self.deadline_s = cfg.runtime.controller_deadline_s
        self.cv = bus.requester("cv.steer")
        self.lec = bus.requester("lec.steer") if "lec" in needs else None
        self.rl = RlRouter(bus, cfg, runtime_dir, log) if "rl" in needs else None
        self.replies: dict[str, Message] = {}  # this cycle's, for the trace

    def steer(self, label: int, sample: Sample, speed_pwm: float, lec: bool) -> Steer:
        request = {"label": label, "t_request": time.monotonic(), "speed_pwm": speed_pwm}
        asks = [(self.cv, "steer_request", request)]
        if lec and self.lec is not None:
            asks.append((self.lec, "steer_request", request))
        replies = dict(zip(("cv", "lec"), self.bus.request_all(asks, self.deadline_s), strict=False))
        self.replies = {name: reply for name, reply in replies.items() if reply is not None}
        cv_reply, lec_reply = self.replies.get("cv"), self.replies.get("lec")
        cv = None
        if cv_reply is not None:
            f = cv_reply.fields
            cv = CvOutput(theta_cv=f["theta_cv"], lane_count=f["lane_count"], segment=f["segment"], stop=f["stop"])
        return Steer(cv, None if lec_reply is None else float(lec_reply.fields["theta_lec"]))

    def weights(self, label: int, sample: Sample, theta_lec: float, cv: CvOutput) -> RlOutput | None:
        if self.rl is None:
            return None
        fields = {"label": label, "theta_lec": theta_lec, "theta_cv": cv.theta_cv, "lane_count": cv.lane_count}
        reply = self.rl.request({**fields, "speed_mps": sample.speed_mps, "t_request": time.monotonic()})
        if reply is None:
            return None
        self.replies["rl"] = reply
        return RlOutput(w_lec=reply.fields["w_lec"], w_cv=reply.fields["w_cv"], speed_pwm=reply.fields["speed_pwm"])

    def between_cycles(self) -> None:
        if self.rl is not None:
            self.rl.between_cycles()  # a task move happens here, after this cycle's command went out

    def trace_fields(self, t_tick: float, t_sent: float, sample: Message, cmd: Command, trace: CycleTrace) -> dict:
        """The cycle's `dma.trace`: when the sample and each reply came, what they said, the command, who missed."""
        s, out = sample.fields, trace.outputs
        fields: dict[str, Any] = {
            "label": out.label,
            "t_tick": t_tick,
            "t_sample": s["t_published"],
            "t_capture": s["t_capture"],
            "frame_id": s["frame_id"],
            "t_sent": t_sent,
            "speed_mps": s["speed_mps"],
            "missed": list(trace.missed),
            **{k: getattr(cmd, k) for k in ("w_lec", "w_cv", "steering_duty", "throttle_duty", "source")},
            **{f"t_{name}": reply.fields["t_done"] for name, reply in self.replies.items()},
        }
        if out.cv is not None:
            fields.update(theta_cv=out.cv.theta_cv, lane_count=out.cv.lane_count, segment=out.cv.segment)
        if out.theta_lec is not None:
            fields.update(theta_lec=out.theta_lec)
        return {**fields, **(self.rl.trace_fields(self.replies.get("rl")) if self.rl is not None else {})}


def send_command(commands: Publisher, label: int, cmd: Command, t_tick: float | None = None) -> float:
    """The command to GPIO, for the cycle ticked at `t_tick` (none: a link command); returns when it was sent."""
    t_sent = time.monotonic()
    fields = {"label": label, **vars(cmd), "t_tick": t_sent if t_tick is None else t_tick, "t_sent": t_sent}
    commands.send("command", fields)
    return t_sent
