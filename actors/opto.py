"""The opto-coupler device actor: wheel pulses in, measured speed out."""

from __future__ import annotations

import time

from deepnncar.hal.factory import open_tachometer
from deepnncar.messages import Speed
from deepnncar.speed import estimator_from

from .base import ActorContext

MAX_SPEED_MPS = 10.0  # the `speed` message's maximum; no 1/10-scale car gets near it


def main(ctx: ActorContext) -> None:
    p = ctx.config.opto
    estimator = estimator_from(p)
    tachometer = open_tachometer(ctx.config, ctx.runtime_dir, ctx.name)
    speeds = ctx.bus.publisher("opto.speed")
    tachometer.start(estimator.on_pulse)
    period = 1.0 / p.publish_rate_hz
    try:
        while not ctx.stopping:
            time.sleep(period)
            now = time.monotonic()
            # bouncing pulses just past the debounce read as >100 m/s; the wire caps speed at 10 m/s (schema)
            speed_mps = min(estimator.speed_mps(tachometer.tick_us()), MAX_SPEED_MPS)
            speeds.send(Speed(speed_mps=speed_mps, t_measured=now))
            ctx.heartbeat(now)
    finally:
        tachometer.stop()
