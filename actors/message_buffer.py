"""The message buffer actor (MBA): one slot holding the newest frame and speed; on the DMA's sampling tick it
labels the slot and publishes it to the controllers, waiting first for a frame newer than the last one sent.
The frame stays in the camera's shared-memory ring: the MBA passes on where it is (deepnncar/messaging/frames.py).

It wakes for what it waits on, not for every message: idle, for the tick; with a tick pending, for a camera frame.
The frames and speeds that came meanwhile wait in their sockets and are drained (newest kept) when a tick is in
hand, and at least every POLL_MS otherwise, so a pause in the ticks never leaves an old frame or speed queued
(docs/results.md, issue 13: each wake-up of a Python process costs far more than the message it reads)."""

from __future__ import annotations

import time

import msgspec

from deepnncar.messages import FrameMsg, Sample, Tick, TickReply
from deepnncar.messaging.bus import Publisher, Replier, Subscriber

from .base import ActorContext

POLL_MS = 50  # idle: the longest a frame or speed waits in its socket, and the heartbeat's pace
WAIT_MS = 100  # a tick in hand: the longest wait for a frame before looking at the give-up time


class Slot:
    """The newest frame and speed, taken from their sockets only when asked (latest-only, bad ones dropped)."""

    def __init__(self, images: Subscriber, speeds: Subscriber) -> None:
        self.images, self.speeds = images, speeds
        self.frame: FrameMsg | None = None
        self.speed_mps = 0.0

    def drain(self) -> None:
        self.frame = self.images.recv_latest(0) or self.frame
        msg = self.speeds.recv_latest(0)
        if msg is not None:
            self.speed_mps = msg.speed_mps


def answer_tick(ticks: Replier, samples: Publisher, reply: TickReply) -> None:
    """The DMA's reply first, then the same sample on `mba.sample` for the recorder: the cycle's T_R runs from the
    sample's t_published, and the recorder's copy (encoded and sent even with nobody subscribed) is not the
    cycle's business (docs/results.md, issue 13, "Fifth pass")."""
    ticks.reply(reply)
    samples.send(Sample(**msgspec.structs.asdict(reply)))


def main(ctx: ActorContext) -> None:
    bus = ctx.bus
    slot = Slot(bus.subscriber("camera.image"), bus.subscriber("opto.speed"))
    ticks = bus.replier("mba.tick")
    samples = bus.publisher("mba.sample")
    last_sent_capture = -1.0
    pending: Tick | None = None
    pending_since = 0.0
    give_up_s = ctx.config.runtime.tick_deadline_s
    while not ctx.stopping:
        # a REP socket polled must have answered: the tick socket is left out while a tick is pending
        if pending is None:
            tick_came = bool(bus.poll([ticks], POLL_MS))
        else:
            left_ms = (pending_since + give_up_s - time.monotonic()) * 1000.0
            bus.poll([slot.images], max(0, min(WAIT_MS, int(left_ms) + 1)))
            tick_came = False
        now = time.monotonic()
        if tick_came:
            pending = ticks.recv(0)  # None if it was bad (already answered with an error)
            pending_since = now
        slot.drain()
        frame = slot.frame
        if pending is not None and frame is not None and frame.t_capture > last_sent_capture:
            reply = TickReply(
                label=pending.label,
                frame_id=frame.frame_id,
                speed_mps=slot.speed_mps,
                t_capture=frame.t_capture,
                t_published=time.monotonic(),
                ring=frame.ring,
                slot=frame.slot,
            )
            answer_tick(ticks, samples, reply)
            last_sent_capture = frame.t_capture
            pending = None
        elif pending is not None and now - pending_since > give_up_s:
            ticks.reply_error("no fresh frame")  # keeps the REP socket usable; the DMA has given up already
            pending = None
        ctx.heartbeat(now)
