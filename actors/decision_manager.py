"""The decision manager actor (DMA): runs the paper's cycle (deepnncar.cycle) over the bus.

Tick the message buffer for a labelled sample, run the cycle with the controller actors as its port
(deepnncar.runtime.bus_controllers), send the command to GPIO, trace the cycle. No fresh sample: no command, so
GPIO's watchdog goes neutral if that persists. When the desk-client link runs, its mode and e-stop come first.
"""

from __future__ import annotations

import time
from typing import Any

from deepnncar.cycle import Cycle, Sample
from deepnncar.link import link_runs
from deepnncar.messages import Tick, TickReply, Vmax
from deepnncar.runtime.bus_controllers import BusControllers, DmaLinkGate, send_command
from deepnncar.strategies import make_strategy, needed_controllers

from .base import ActorContext


def main(ctx: ActorContext) -> None:
    cfg, bus = ctx.config, ctx.bus
    needs = needed_controllers(cfg.run.strategy)
    controllers = BusControllers(bus, cfg, needs, ctx.runtime_dir, ctx.log)
    cycle = Cycle(make_strategy(cfg), controllers, cfg.actuation.speed_to_duty(cfg.run.speed_mps), needs)
    tick = bus.requester("mba.tick")
    vmax = bus.subscriber("rm.vmax")
    commands = bus.publisher("gpio.command")
    traces = bus.publisher("dma.trace")
    throttle_floor, throttle_ceiling = cfg.actuation.neutral_throttle_duty, cfg.actuation.throttle_max_duty
    vmax_fields: dict[str, Any] = {}  # nu_MAX and the T_R behind it, for the trace
    gate = DmaLinkGate(bus, cfg) if link_runs(cfg.run.mode, cfg.link, cfg.web.enabled) else None  # client, web
    label = 0
    while not ctx.stopping:
        if gate is not None:
            ctx.heartbeat()
            action = gate.action()
            cycle.speed_pwm = gate.update_speed(cycle.strategy) or cycle.speed_pwm
            if action != "autonomous":  # manual mode, e-stop or lost client: no cycle, GPIO gets the link's word
                gate.act(action, commands, label)
                continue
        label += 1
        t_tick = time.monotonic()
        ctx.heartbeat(t_tick)
        cap = vmax.recv_latest(0)
        if isinstance(cap, Vmax):  # a cap outside [neutral, throttle max] would make an invalid (or reversing) command
            cycle.speed_pwm_max = min(max(cap.speed_pwm_max, throttle_floor), throttle_ceiling)
            vmax_fields = {"v_max_mps": cap.v_max_mps, "pipeline_time_s": cap.pipeline_time_s}
        sample = tick.request(Tick(label=label, t_tick=t_tick), cfg.runtime.tick_deadline_s)
        if not isinstance(sample, TickReply):
            continue  # no fresh sample: send nothing, so GPIO's watchdog goes neutral if this persists
        cmd, trace = cycle.step(label, Sample(sample.speed_mps, frame=sample))
        t_sent = send_command(commands, label, cmd, t_tick)
        traces.send(controllers.trace(t_tick, t_sent, sample, cmd, trace, vmax_fields))
        controllers.between_cycles()  # a task move happens here, after this cycle's command went out
