"""The web dashboard actor (docs/web.md): one more thin shell on the bus, serving the page with aiohttp.

It subscribes like the desk link does (camera frames, trace, speed, actuation, the link's control, the resource
manager, the supervisor's restarts, the simulated world's truth), draws the lane detector's overlay on the frames
while someone watches, and forwards the driving browser's commands to the link actor on `web.command`. One asyncio
loop: the aiohttp server and a 20 ms bus poll share it, so there are no threads and no locks.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from deepnncar.client.controls import KEY_HELP, PAD_HELP
from deepnncar.hal.factory import open_thermometer
from deepnncar.messages import ClientCommand, WebInput, fields_of
from deepnncar.messaging.frames import FrameReader
from deepnncar.web.control import WebControl
from deepnncar.web.dashboard import Dashboard, FrameRenderer, track_geometry
from deepnncar.web.server import make_app, start_site

from .base import ActorContext

POLL_S = 0.02
FEEDS = ("dma.trace", "opto.speed", "gpio.actuation", "link.control", "rm.offload", "rm.vmax", "supervisor.status")


class LiveSource:
    """The running stack as the page's source."""

    def __init__(self, ctx: ActorContext) -> None:
        cfg = ctx.config
        self.ctx = ctx
        self.web = cfg.web
        run = cfg.run
        static = {
            "replay": False,
            "strategy": run.strategy,
            "hal": cfg.hal,
            "track": run.track,
            "mode": run.mode,
            "set_speed_mps": run.speed_mps,
        }
        self.dashboard = Dashboard(cfg.actuation, static, cfg.web.trail_points)
        self.control = WebControl(cfg.actuation, cfg.link.lease_timeout_s, run.speed_mps)
        self.renderer = FrameRenderer(cfg.lane_detection, cfg.web.jpeg_quality)
        bus = ctx.bus
        self.images = bus.subscriber("camera.image")
        self.frames = FrameReader(ctx.runtime_dir, bus.dims)
        self.feeds = [bus.subscriber(name) for name in FEEDS]
        if cfg.hal == "sim":
            self.feeds.append(bus.subscriber("world.truth"))
            self.thermometer = None
        else:
            self.thermometer = open_thermometer(cfg, bus, ctx.log)
        self.commands = bus.pusher("web.command")
        self.track = track_geometry(run.track) if cfg.hal == "sim" else None
        self.viewers = 0
        self.jpeg: bytes | None = None
        self.frame_seq = 0
        self._next_frame = self._next_temperature = 0.0

    # --- the bus side ------------------------------------------------------------------------------------------
    def poll(self, now: float) -> None:
        for sock in self.ctx.bus.poll(self.feeds, 0):
            while (msg := sock.recv(0)) is not None:
                self.dashboard.on(msg.type, fields_of(msg))
        latest = self.images.recv_latest(0)
        image = self.frames.copy(latest) if latest is not None and self.viewers and now >= self._next_frame else None
        if image is not None:
            self.jpeg = self.renderer.render(image)
            self.frame_seq += 1
            self._next_frame = max(self._next_frame + 1.0 / self.web.stream_hz, now - 0.5 / self.web.stream_hz)
        if self.thermometer is not None and now >= self._next_temperature:
            self.dashboard.on_temperature(self.thermometer.read_celsius())
            self._next_temperature = now + 1.0

    # --- the page side (Source) --------------------------------------------------------------------------------
    def hello(self) -> dict[str, Any]:
        return {"replay": False, "track": self.track, "key_help": KEY_HELP, "pad_help": PAD_HELP}

    def snapshot(self, session: int) -> dict[str, Any]:
        now = time.monotonic()
        snap = self.dashboard.snapshot()
        web_driver = self.control.driver(now)
        link_driver = snap["link_driver"]
        if link_driver is not None and link_driver not in self.control.browsers:
            driver = "desk"
        elif web_driver is None:
            driver = "nobody"
        else:
            driver = "you" if web_driver == session else "another browser"
        snap.update(driver=driver, viewers=self.viewers, lanes=self.renderer.lanes)
        return snap

    def history(self) -> tuple[int, dict[str, Any]]:
        return 0, self.dashboard.history()

    def frame(self) -> tuple[int, bytes | None]:
        return self.frame_seq, self.jpeg

    def connect(self, session: int) -> None:
        self.viewers += 1
        self.control.connect(session)

    def disconnect(self, session: int) -> None:
        self.viewers -= 1
        self._forward(self.control.disconnect(session, time.monotonic()))

    def on_input(self, session: int, msg: WebInput) -> None:
        self._forward(self.control.on_input(session, msg, time.monotonic()))

    def _forward(self, commands: list[ClientCommand]) -> None:
        for cmd in commands:
            self.commands.send(cmd)


async def serve(ctx: ActorContext) -> None:
    source = LiveSource(ctx)
    runner = await start_site(make_app(source, ctx.config.web, ctx.log), ctx.config.web)
    ctx.log.info("web dashboard on %s:%d", ctx.config.web.host, ctx.config.web.port)
    try:
        while not ctx.stopping:
            now = time.monotonic()
            source.poll(now)
            ctx.heartbeat(now)
            await asyncio.sleep(POLL_S)
    finally:
        await runner.cleanup()


def main(ctx: ActorContext) -> None:
    asyncio.run(serve(ctx))
