"""The decision manager actor (DMA): runs the paper's cycle.

Tick the message buffer, ask the controllers (in parallel) for their output on that label, ask the RL agent for the
weights when the strategy needs them, blend, cap the speed at nu_MAX, send the command to GPIO, trace the cycle.
A missed reply follows the simplex rules of deepnncar.decision.
"""

from __future__ import annotations

import time
from typing import Any

from deepnncar.decision import Command, ControllerOutputs, CvOutput, RlOutput
from deepnncar.link import link_runs
from deepnncar.messages import (
    CommandMsg,
    CvReply,
    LecReply,
    RlReply,
    RlRequest,
    SteerRequest,
    Tick,
    TickReply,
    Trace,
    Vmax,
)
from deepnncar.resources.rl_router import RlRouter
from deepnncar.runtime.process_config import STRATEGY_CONTROLLERS
from deepnncar.strategies import make_strategy

from .base import ActorContext
from .link import DmaLinkGate


def cv_output(reply: CvReply | None) -> CvOutput | None:
    if reply is None:
        return None
    return CvOutput(theta_cv=reply.theta_cv, lane_count=reply.lane_count, segment=reply.segment, stop=reply.stop)


def rl_output(reply: RlReply | None) -> RlOutput | None:
    if reply is None:
        return None
    return RlOutput(w_lec=reply.w_lec, w_cv=reply.w_cv, speed_pwm=reply.speed_pwm)


def capped(cmd: Command, speed_pwm_max: float | None) -> Command:
    if speed_pwm_max is None or cmd.stop or cmd.throttle_duty <= speed_pwm_max:
        return cmd
    return Command(cmd.steering_duty, speed_pwm_max, cmd.w_lec, cmd.w_cv, cmd.stop, cmd.source)


def main(ctx: ActorContext) -> None:
    cfg = ctx.config
    bus = ctx.bus
    needs = STRATEGY_CONTROLLERS[cfg.run.strategy]
    strategy = make_strategy(cfg)
    rt = cfg.runtime
    tick = bus.requester("mba.tick")
    cv = bus.requester("cv.steer")
    lec = bus.requester("lec.steer") if "lec" in needs else None
    rl = RlRouter(bus, cfg, ctx.runtime_dir, ctx.log) if "rl" in needs else None  # local / fog RL, failover
    vmax = bus.subscriber("rm.vmax")
    commands = bus.publisher("gpio.command")
    traces = bus.publisher("dma.trace")
    speed_pwm_max: float | None = None
    throttle_floor, throttle_ceiling = cfg.actuation.neutral_throttle_duty, cfg.actuation.throttle_max_duty
    vmax_fields: dict[str, Any] = {}  # nu_MAX and the T_R behind it, for the trace
    speed_pwm = cfg.actuation.speed_to_duty(cfg.run.speed_mps)
    label = 0
    link = link_runs(cfg.run.mode, cfg.link, cfg.web.enabled)
    gate = DmaLinkGate(ctx) if link else None  # desk client or web: modes, e-stop
    while not ctx.stopping:
        if gate is not None:
            ctx.heartbeat()
            action = gate.action()
            speed_pwm = gate.update_speed(strategy) or speed_pwm
            if action != "autonomous":  # manual mode, e-stop or lost client: no cycle, GPIO gets the link's word
                gate.act(action, commands, label)
                continue
        label += 1
        t_tick = time.monotonic()
        ctx.heartbeat(t_tick)
        cap = vmax.recv_latest(0)
        if isinstance(cap, Vmax):  # a cap outside [neutral, throttle max] would make an invalid (or reversing) command
            speed_pwm_max = min(max(cap.speed_pwm_max, throttle_floor), throttle_ceiling)
            vmax_fields = {"v_max_mps": cap.v_max_mps, "pipeline_time_s": cap.pipeline_time_s}
        sample = tick.request(Tick(label=label, t_tick=t_tick), rt.tick_deadline_s)
        if not isinstance(sample, TickReply):
            continue  # no fresh sample: send nothing, so GPIO's watchdog goes neutral if this persists
        missed: list[str] = []
        request = SteerRequest(label=label, t_request=time.monotonic(), speed_pwm=speed_pwm)
        asks = [(cv, request)] + ([(lec, request)] if lec is not None else [])
        replies = bus.request_all(asks, rt.controller_deadline_s)
        cv_reply = replies[0] if isinstance(replies[0], CvReply) else None
        lec_reply = replies[1] if lec is not None and isinstance(replies[1], LecReply) else None
        if cv_reply is None:
            missed.append("cv")
        if lec is not None and lec_reply is None:
            missed.append("lec")
        theta_lec = lec_reply.theta_lec if lec_reply is not None else None
        cv_out = cv_output(cv_reply)
        rl_reply = None
        if rl is not None and cv_out is not None and theta_lec is not None:
            rl_reply = rl.request(
                RlRequest(
                    label=label,
                    theta_lec=theta_lec,
                    theta_cv=cv_out.theta_cv,
                    lane_count=cv_out.lane_count,
                    speed_mps=sample.speed_mps,
                    t_request=time.monotonic(),
                )
            )
            if rl_reply is None:
                missed.append("rl")
        outputs = ControllerOutputs(
            label=label,
            speed_mps=sample.speed_mps,
            cv=cv_out,
            theta_lec=theta_lec,
            rl=rl_output(rl_reply),
        )
        cmd = capped(strategy.decide(outputs), speed_pwm_max)
        if not cmd.stop:
            speed_pwm = cmd.throttle_duty
        t_sent = time.monotonic()
        commands.send(
            CommandMsg(
                label=label,
                steering_duty=cmd.steering_duty,
                throttle_duty=cmd.throttle_duty,
                stop=cmd.stop,
                w_lec=cmd.w_lec,
                w_cv=cmd.w_cv,
                source=cmd.source,
                t_tick=t_tick,
                t_sent=t_sent,
            )
        )
        extra = {**vmax_fields, **(rl.trace_fields(rl_reply) if rl is not None else {})}
        traces.send(trace_message(label, t_tick, t_sent, sample, cv_reply, lec_reply, rl_reply, cmd, missed, extra))
        if rl is not None:
            rl.between_cycles()  # a task move happens here, after this cycle's command went out


def trace_message(
    label: int,
    t_tick: float,
    t_sent: float,
    sample: TickReply,
    cv_reply: CvReply | None,
    lec_reply: LecReply | None,
    rl_reply: RlReply | None,
    cmd: Command,
    missed: list[str],
    extra: dict[str, Any],
) -> Trace:
    """The cycle's trace; `extra` holds the resource manager's fields (nu_MAX, who served RL)."""
    return Trace(
        label=label,
        t_tick=t_tick,
        t_sample=sample.t_published,
        t_capture=sample.t_capture,
        frame_id=sample.frame_id,
        t_sent=t_sent,
        w_lec=cmd.w_lec,
        w_cv=cmd.w_cv,
        steering_duty=cmd.steering_duty,
        throttle_duty=cmd.throttle_duty,
        speed_mps=sample.speed_mps,
        source=cmd.source,
        missed=missed,
        t_cv=cv_reply.t_done if cv_reply is not None else None,
        theta_cv=cv_reply.theta_cv if cv_reply is not None else None,
        lane_count=cv_reply.lane_count if cv_reply is not None else None,
        segment=cv_reply.segment if cv_reply is not None else None,
        t_lec=lec_reply.t_done if lec_reply is not None else None,
        theta_lec=lec_reply.theta_lec if lec_reply is not None else None,
        t_rl=rl_reply.t_done if rl_reply is not None else None,
        **extra,
    )
