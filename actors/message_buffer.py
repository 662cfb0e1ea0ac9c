"""The message buffer actor (MBA): one slot holding the newest frame and speed; on the DMA's sampling tick it
labels the slot and publishes it to the controllers, waiting first for a frame newer than the last one sent.
The frame stays in the camera's shared-memory ring: the MBA passes on where it is (deepnncar/messaging/frames.py)."""

from __future__ import annotations

import time

import msgspec

from deepnncar.messages import FrameMsg, Sample, Tick, TickReply

from .base import ActorContext

POLL_MS = 20


def main(ctx: ActorContext) -> None:
    bus = ctx.bus
    images = bus.subscriber("camera.image")
    speeds = bus.subscriber("opto.speed")
    ticks = bus.replier("mba.tick")
    samples = bus.publisher("mba.sample")
    frame: FrameMsg | None = None
    speed_mps = 0.0
    last_sent_capture = -1.0
    pending: Tick | None = None
    pending_since = 0.0
    give_up_s = ctx.config.runtime.tick_deadline_s
    while not ctx.stopping:
        ready = bus.poll([images, speeds] if pending is not None else [images, speeds, ticks], POLL_MS)
        now = time.monotonic()
        if images in ready:
            frame = images.recv_latest(0) or frame
        if speeds in ready:
            msg = speeds.recv_latest(0)
            if msg is not None:
                speed_mps = msg.speed_mps
        if ticks in ready and pending is None:
            pending = ticks.recv(0)
            pending_since = now
        fresh = frame is not None and frame.t_capture > last_sent_capture
        if pending is not None and fresh and frame is not None:
            reply = TickReply(
                label=pending.label,
                frame_id=frame.frame_id,
                speed_mps=speed_mps,
                t_capture=frame.t_capture,
                t_published=time.monotonic(),
                ring=frame.ring,
                slot=frame.slot,
            )
            samples.send(Sample(**msgspec.structs.asdict(reply)))  # for the recorder; the DMA names the frame
            ticks.reply(reply)
            last_sent_capture = frame.t_capture
            pending = None
        elif pending is not None and now - pending_since > give_up_s:
            ticks.reply_error("no fresh frame")  # keeps the REP socket usable; the DMA has given up already
            pending = None
        ctx.heartbeat(now)
