"""The opto-coupler device actor: wheel pulses in, measured speed out."""

from __future__ import annotations

import time

from deepnncar.hal.factory import open_tachometer
from deepnncar.speed import SpeedEstimator

from .base import ActorContext


def main(ctx: ActorContext) -> None:
    p = ctx.config.opto
    estimator = SpeedEstimator(p.wheel_diameter_m, p.pulses_per_rev, p.debounce_us, p.timeout_s, p.window)
    tachometer = open_tachometer(ctx.config, ctx.runtime_dir, ctx.name)
    speeds = ctx.bus.publisher("opto.speed")
    tachometer.start(estimator.on_pulse)
    period = 1.0 / p.publish_rate_hz
    try:
        while not ctx.stopping:
            time.sleep(period)
            now = time.monotonic()
            speeds.send("speed", {"speed_mps": estimator.speed_mps(tachometer.tick_us()), "t_measured": now})
            ctx.heartbeat(now)
    finally:
        tachometer.stop()
