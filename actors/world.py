"""The simulated world in real time (simulated HAL only): physics, camera frames, tachometer pulses, ground truth."""

from __future__ import annotations

import time
from collections.abc import Callable

import psutil

from deepnncar.config import resolve_track
from deepnncar.hal.sim.standins import TICK_WRAP, monotonic_tick_us
from deepnncar.messages import ImageMsg, Pulses, Truth, fields_from
from deepnncar.sim.latency import sampler_from
from deepnncar.sim.track import load_track
from deepnncar.sim.world import CameraRateFrameAges, World

from .base import ActorContext

TRUTH_EVERY_N_FRAMES = 3
CPU_LOAD_PERIOD_S = 1.0


def truth_message(world: World) -> Truth:
    return Truth(**fields_from(Truth, world.truth()))


def camera_frame(world: World, age_s: float, frame_id: int, clock: Callable[[], float]) -> ImageMsg:
    """The simulated camera's frame, stamped when the render is done: the moment the frame is in hand, as the car's
    camera actor stamps a frame when `VideoCapture.read` returns it. The render is the simulator's own work
    (milliseconds of its CPU per frame), which the car's camera does in hardware; stamped before it, every
    frame->actuation figure counted the render as the runtime's latency (docs/results.md, issue 13, "Fifth pass")."""
    image = world.render(age_s)
    return ImageMsg(frame_id=frame_id, t_capture=clock(), image=image)


def main(ctx: ActorContext) -> None:
    cfg = ctx.config
    world = World(load_track(resolve_track(cfg.run.track)), cfg.sim, seed=cfg.run.seed, t0_us=monotonic_tick_us())
    # before the first heartbeat, so the first frame is on time and the next ones do not come in a catch-up burst
    world.prepare_camera()
    # frame_age_model capture_queue: the frames are as old as the paper's camera path makes them for the strategy's
    # cycles, whose T_R is drawn as --hold-pipeline-time draws it (docs/simulator.md "Latency")
    ages = CameraRateFrameAges(world, sampler_from(cfg.lockstep, cfg.run.strategy, cfg.run.seed))
    frames = ctx.bus.publisher("world.camera")
    pulses = ctx.bus.publisher("world.tacho")
    truth = ctx.bus.publisher("world.truth")
    pwm_in = ctx.bus.puller("world.pwm")
    # with the resource manager on, the Pi's load is the stack's own CPU use scaled to a Pi 3 (rm.py)
    rm_load = ctx.bus.puller("world.cpu_load") if cfg.rm.enabled else None
    frame_period = 1.0 / cfg.lockstep.frame_rate_hz
    last = time.monotonic()
    next_frame = last
    next_load = last
    frame_id = 0
    psutil.cpu_percent(interval=None)
    while not ctx.stopping:
        now = time.monotonic()
        msg = pwm_in.recv(max(0, int((next_frame - now) * 1000)))
        now = time.monotonic()
        ticks = world.step(now - last)  # physics up to the moment the command arrived
        last = now
        if msg is not None:
            world.apply_pwm(msg.steering_duty, msg.throttle_duty)
        if ticks:
            pulses.send(Pulses(ticks=[int(t) % TICK_WRAP for t in ticks]))
        if now >= next_frame:
            frames.send(camera_frame(world, ages.age_s(), frame_id, time.monotonic))
            if frame_id % TRUTH_EVERY_N_FRAMES == 0:
                truth.send(truth_message(world))
            frame_id += 1
            next_frame = max(next_frame + frame_period, now)
        if now >= next_load:
            load_msg = rm_load.recv_latest(0) if rm_load is not None else None
            if load_msg is not None:
                world.set_cpu_load(load_msg.load)
            elif rm_load is None:
                world.set_cpu_load(psutil.cpu_percent(interval=None) / 100.0)
            next_load = now + CPU_LOAD_PERIOD_S
        ctx.heartbeat(now)
