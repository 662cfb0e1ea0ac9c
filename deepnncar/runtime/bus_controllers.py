"""The decision manager's side of the bus, and all its wire format: the cycle's Controllers port (requests and
replies), the desk-client link's gate, the command and the trace. The OpenCV controller and the LEC are asked in
parallel under one deadline; the RL agent through the RlRouter (the local RL actor, or a fog device with failover
to the local one). A missed reply is None."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import msgspec

from deepnncar.config import Config
from deepnncar.cycle import CycleTrace, Sample, Steer
from deepnncar.decision import Command, CvOutput, RlOutput, Strategy
from deepnncar.link import dma_action
from deepnncar.messages import (
    CommandMsg,
    CvReply,
    LecReply,
    LinkControl,
    Msg,
    RlJoin,
    RlReply,
    RlRequest,
    SteerRequest,
    TickReply,
    Trace,
    fields_from,
)
from deepnncar.messaging.bus import Bus, Publisher
from deepnncar.resources.rl_router import RlRouter


class BusControllers:
    def __init__(self, bus: Bus, cfg: Config, needs: frozenset[str], runtime_dir: Path, log: Any) -> None:
        self.bus = bus
        self.deadline_s = cfg.runtime.controller_deadline_s
        self.cv = bus.requester("cv.steer")
        self.lec = bus.requester("lec.steer") if "lec" in needs else None
        self.rl = RlRouter(bus, cfg, runtime_dir, log) if "rl" in needs else None
        self.rl_join = bus.requester("rl.join") if self.rl is not None and cfg.runtime.rl_join else None
        self.rl_deadline_s = cfg.runtime.rl_deadline_s
        self._joined: int | None = None  # the label this cycle's rl.join was sent for
        self.replies: dict[str, CvReply | LecReply | RlReply] = {}  # this cycle's, for the trace

    def steer(self, label: int, sample: Sample, speed_pwm: float, lec: bool) -> Steer:
        f = sample.frame  # the MBA's tick reply: the frame the controllers read from the ring
        if f is None:
            raise ValueError("the bus's controllers need the sample's frame (ring, slot, frame_id)")
        request = SteerRequest(
            label=label, t_request=time.monotonic(), ring=f.ring, slot=f.slot, frame_id=f.frame_id, speed_pwm=speed_pwm
        )
        asks = [(self.cv, request)]
        if lec and self.lec is not None:
            asks.append((self.lec, request))
        self._joined = None
        if self.rl is not None and self.rl_join is not None and self.rl.onboard():
            # the local RL actor takes theta_L and theta_C for L from the controllers as they answer: ask it now
            join = RlJoin(label=label, speed_mps=sample.speed_mps, t_request=request.t_request)
            self._joined = label if self.rl_join.send(join) else None
        replies = self.bus.request_all(asks, self.deadline_s)
        cv_reply = replies[0] if isinstance(replies[0], CvReply) else None
        lec_reply = replies[1] if len(replies) > 1 and isinstance(replies[1], LecReply) else None
        self.replies = {name: r for name, r in (("cv", cv_reply), ("lec", lec_reply)) if r is not None}
        cv = None if cv_reply is None else CvOutput(**fields_from(CvOutput, cv_reply))  # the brain's view: no label
        return Steer(cv, None if lec_reply is None else lec_reply.theta_lec)

    def weights(self, label: int, sample: Sample, theta_lec: float, cv: CvOutput) -> RlOutput | None:
        if self.rl is None:
            return None
        if self._joined == label and self.rl_join is not None:  # asked with the controllers: its answer is due now
            joined = self.rl_join.wait(label, self.rl_deadline_s)
            reply = joined if isinstance(joined, RlReply) else None
            if reply is None:
                return None
            self.rl.served_locally()
            self.replies["rl"] = reply
            return RlOutput(**fields_from(RlOutput, reply))
        reply = self.rl.request(
            RlRequest(
                label=label,
                theta_lec=theta_lec,
                theta_cv=cv.theta_cv,
                lane_count=cv.lane_count,
                speed_mps=sample.speed_mps,
                t_request=time.monotonic(),
            )
        )
        if reply is None:
            return None
        self.replies["rl"] = reply
        return RlOutput(**fields_from(RlOutput, reply))

    def between_cycles(self) -> None:
        if self.rl is not None:
            self.rl.between_cycles()  # a task move happens here, after this cycle's command went out

    def trace(
        self, t_tick: float, t_sent: float, sample: TickReply, cmd: Command, trace: CycleTrace, extra: dict[str, Any]
    ) -> Trace:
        """The cycle's `dma.trace`: when the sample and each reply came, what they said, the command, who missed;
        `extra`: nu_MAX and the T_R behind it."""
        out = trace.outputs
        times: dict[str, Any] = {f"t_{name}": reply.t_done for name, reply in self.replies.items()}
        rl = self.rl.trace_fields(self.replies.get("rl")) if self.rl is not None else {}  # type: ignore[arg-type]
        return Trace(
            label=out.label,
            t_tick=t_tick,
            t_sample=sample.t_published,
            t_capture=sample.t_capture,
            frame_id=sample.frame_id,
            t_sent=t_sent,
            speed_mps=sample.speed_mps,
            missed=list(trace.missed),
            w_lec=cmd.w_lec,
            w_cv=cmd.w_cv,
            steering_duty=cmd.steering_duty,
            throttle_duty=cmd.throttle_duty,
            source=cmd.source,
            **times,
            theta_cv=None if out.cv is None else out.cv.theta_cv,
            lane_count=None if out.cv is None else out.cv.lane_count,
            segment=None if out.cv is None else out.cv.segment,
            theta_lec=out.theta_lec,
            **rl,
            **extra,
        )


def send_command(commands: Publisher, label: int, cmd: Command, t_tick: float | None = None) -> float:
    """The command to GPIO, for the cycle ticked at `t_tick` (none: a link command); returns when it was sent."""
    t_sent = time.monotonic()
    t_tick = t_sent if t_tick is None else t_tick
    commands.send(CommandMsg(label=label, **msgspec.structs.asdict(cmd), t_tick=t_tick, t_sent=t_sent))
    return t_sent


class DmaLinkGate:
    """The desk-client link as the DMA sees it (docs/client.md "Modes and mode switching"): this cycle's action
    (deepnncar.link.dma_action), the client's set speed, and in the manual modes the client's command to forward
    (source "client"); an e-stop or a lost client is a `stop` command in every mode."""

    def __init__(self, bus: Bus, cfg: Config) -> None:
        self.cfg = cfg
        self.sub = bus.subscriber("link.control")
        self.control: LinkControl | None = None
        self.received_at = 0.0
        self.set_speed_mps = cfg.run.speed_mps
        self.stale_s = 3 * cfg.link.control_period_s

    def _take(self, timeout_ms: int) -> None:
        msg: Msg | None = self.sub.recv_latest(timeout_ms)
        if isinstance(msg, LinkControl):
            self.control = msg
            self.received_at = time.monotonic()

    def action(self) -> str:
        self._take(0)
        now = time.monotonic()
        return dma_action(self.control, now - self.received_at, self.stale_s, self.cfg.run.mode)

    def update_speed(self, strategy: Strategy) -> float | None:
        """The client's set speed (D-pad) as nu for the strategy; the new speed_pwm when it changed."""
        if self.control is None or self.control.set_speed_mps == self.set_speed_mps:
            return None
        self.set_speed_mps = self.control.set_speed_mps
        speed_pwm = self.cfg.actuation.speed_to_duty(self.set_speed_mps)
        if hasattr(strategy, "speed_pwm"):
            strategy.speed_pwm = speed_pwm
        return speed_pwm

    def act(self, action: str, commands: Publisher, label: int) -> None:
        """Send what a non-autonomous cycle sends, then wait for the next control (so the loop never spins)."""
        a = self.cfg.actuation
        c = self.control
        if action == "forward" and c is not None:
            send_command(commands, label, Command(c.steering_duty, c.throttle_duty, 0.0, 0.0, False, "client"))
        elif action in ("forward", "stop"):
            neutral = Command(a.neutral_steering_duty, a.neutral_throttle_duty, 0.0, 0.0, True, "link-stop")
            send_command(commands, label, neutral)
        self._take(int(self.cfg.link.control_period_s * 1000))
