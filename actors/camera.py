"""The camera device actor: writes every frame the HAL camera gives into its shared-memory ring and publishes where
it is (deepnncar/messaging/frames.py); the pixels never travel over ZeroMQ."""

from __future__ import annotations

import time

from deepnncar.hal.factory import open_camera
from deepnncar.messages import FrameMsg
from deepnncar.messaging.frames import FrameRing

from .base import ActorContext


def main(ctx: ActorContext) -> None:
    dims = ctx.config.image_dims()
    ring = FrameRing(ctx.runtime_dir, (dims["camera_height"], dims["camera_width"], 3), ctx.config.runtime.frame_slots)
    camera = open_camera(ctx.config, ctx.bus)
    images = ctx.bus.publisher("camera.image")
    frame_id = 0
    try:
        while not ctx.stopping:
            ok, frame = camera.read()
            now = time.monotonic()
            if ok and frame is not None:
                t_capture = getattr(camera, "last_capture_s", 0.0) or now
                slot = ring.write(frame_id, frame)
                images.send(FrameMsg(ring=ring.ring_id, slot=slot, frame_id=frame_id, t_capture=t_capture))
                frame_id += 1
            ctx.heartbeat(now)
    finally:
        camera.release()
        ring.close()
