"""The GPIO actor: applies commands to the PWM outputs; neutral on STOP, on shutdown, and when commands stop."""

from __future__ import annotations

import contextlib
import time

from deepnncar.actuation import Actuation, CommandWatchdog, limit_command, neutral
from deepnncar.hal.factory import open_pwm
from deepnncar.messages import Actuation as ActuationMsg
from deepnncar.sim.latency import CommandHold, sampler_from

from .base import ActorContext

POLL_S = 0.05
SHUTDOWN_FLUSH_S = 0.05  # lets the last actuation leave before the bus closes with LINGER 0


def applied_message(act: Actuation, label: int, reason: str, now: float) -> ActuationMsg:
    return ActuationMsg(
        label=label,
        steering_duty=act.steering_duty,
        throttle_duty=act.throttle_duty,
        neutral=reason != "command",
        reason=reason,
        t_applied=now,
    )


def main(ctx: ActorContext) -> None:
    params = ctx.config.actuation
    pwm = open_pwm(ctx.config, ctx.bus)
    commands = ctx.bus.subscriber("gpio.command")
    applied = ctx.bus.publisher("gpio.actuation")
    watchdog = CommandWatchdog(params.watchdog_s)
    is_neutral = True
    pwm.neutral()
    clamp_count = 0
    last_label = 0  # the watchdog's neutral carries the label of the command that lapsed (labels are >= 0)
    hold = hold_from(ctx)

    def apply(act: Actuation, label: int, reason: str, now: float) -> None:
        pwm.set_duty(act.steering_duty, act.throttle_duty)
        applied.send(applied_message(act, label, reason, now))

    try:
        while not ctx.stopping:
            now = time.monotonic()
            # wake exactly when the watchdog would expire, so neutral follows the last command by watchdog_s
            wait = POLL_S if is_neutral else max(0.0, min(POLL_S, watchdog.remaining(now)))
            msg = commands.recv_latest(int(wait * 1000) + 1)
            now = time.monotonic()
            if msg is not None:
                watchdog.feed(now)
                if hold is not None and not wait_for_release(ctx, hold, msg.t_tick):
                    continue  # ticked while the Pi would still be busy with the held cycle
                now = time.monotonic()
                watchdog.feed(now)
                last_label = msg.label
                if msg.stop:
                    apply(neutral(params), msg.label, "stop", now)
                    is_neutral = True
                else:
                    act = limit_command(params, msg.steering_duty, msg.throttle_duty)
                    if act.clamped:
                        clamp_count += 1
                        if clamp_count <= 5 or clamp_count % 100 == 0:
                            ctx.log.warning(
                                "clamped command %.3f/%.3f to %.3f/%.3f (%d so far)",
                                msg.steering_duty,
                                msg.throttle_duty,
                                act.steering_duty,
                                act.throttle_duty,
                                clamp_count,
                            )
                    apply(act, msg.label, "command", now)
                    is_neutral = False
            elif not is_neutral and watchdog.expired(now):
                apply(neutral(params), last_label, "watchdog", now)
                is_neutral = True
                ctx.log.warning("no command for %.0f ms: neutral", params.watchdog_s * 1000)
            ctx.heartbeat(now)
    finally:
        pwm.neutral()
        with contextlib.suppress(Exception):  # tell the run it went neutral (best effort: the bus may be gone)
            applied.send(applied_message(neutral(params), last_label, "shutdown", time.monotonic()))
            time.sleep(SHUTDOWN_FLUSH_S)
        pwm.close()


def hold_from(ctx: ActorContext) -> CommandHold | None:
    """`deepnncar up --hold-pipeline-time` (simulated HAL only): T_R sampled like the lockstep simulator's."""
    cfg = ctx.config
    if cfg.hal != "sim" or not cfg.lockstep.hold_pipeline_time:
        return None
    return CommandHold(sampler_from(cfg.lockstep, cfg.run.strategy, cfg.run.seed))


def wait_for_release(ctx: ActorContext, hold: CommandHold, t_tick: float) -> bool:
    """Sleep until the command ticked at t_tick may act (heartbeating); False if it is to be dropped."""
    release = hold.release_time(t_tick)
    if release is None:
        return False
    while not ctx.stopping and (left := release - time.monotonic()) > 0:
        time.sleep(min(left, POLL_S))
        ctx.heartbeat(time.monotonic())
    return True
