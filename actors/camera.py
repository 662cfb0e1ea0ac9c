"""The camera device actor: publishes every frame the HAL camera gives."""

from __future__ import annotations

import time

from deepnncar.hal.factory import open_camera
from deepnncar.messages import ImageMsg

from .base import ActorContext


def main(ctx: ActorContext) -> None:
    camera = open_camera(ctx.config, ctx.bus)
    images = ctx.bus.publisher("camera.image")
    frame_id = 0
    try:
        while not ctx.stopping:
            ok, frame = camera.read()
            now = time.monotonic()
            if ok and frame is not None:
                t_capture = getattr(camera, "last_capture_s", 0.0) or now
                images.send(ImageMsg(frame_id=frame_id, t_capture=t_capture, image=frame))
                frame_id += 1
            ctx.heartbeat(now)
    finally:
        camera.release()
