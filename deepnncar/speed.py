"""Wheel speed from opto-coupler pulse ticks (pure: ticks in, m/s out; no clocks, no I/O).

Used by the opto-coupler actor on the car (ticks from pigpio callbacks) and against the simulator (ticks from the
simulated tachometer), so both report speed the same way.

Ticks are pigpio-style microsecond counters that wrap at 2**32 (about every 71.6 min). Differences are taken modulo
2**32 exactly like `pigpio.tickDiff`.

Threading: `on_pulse` is called from the driver's callback thread and `speed_mps` from the actor's reader; both take
one internal lock, held only for a few arithmetic operations, so the pair is safe to use across those two threads.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Protocol

TICK_MODULUS = 1 << 32
_HALF_RANGE = 1 << 31


def tick_diff(t1: int, t2: int) -> int:
    """Microseconds from tick t1 (earlier) to tick t2 (later), across the 32-bit wrap: pigpio's tickDiff."""
    return (t2 - t1) % TICK_MODULUS


def signed_tick_diff(t1: int, t2: int) -> int:
    """t2 - t1 in microseconds as a signed 32-bit value: negative when t2 is (slightly) before t1."""
    d = tick_diff(t1, t2)
    return d - TICK_MODULUS if d >= _HALF_RANGE else d


class SpeedEstimator:
    """Speed from the time between the last pulses; 0 after `timeout_s` without a pulse.

    - A pulse closer than `debounce_us` to the last accepted pulse is ignored (contact bounce / slot edge noise).
    - A pulse after a gap longer than `timeout_s` starts a new measurement whose only interval is that gap, so a
      car driving slower than distance_per_pulse / timeout_s (0.251 m/s with one pulse per 80 mm wheel revolution)
      still reads its speed after each pulse instead of 0 for ever (the real car logged 0.13-0.25 m/s:
      measured on the real DeepNNCar (scope-lab-vu/deep-nn-car)). The next in-time interval replaces it, so a gap
      that was a stop is never averaged into a window. After `timeout_s` without a pulse the reading is 0.
    - `speed_mps(now)` = distance of the last `window` intervals / their duration, capped by distance_per_pulse /
      (time since the last pulse): while slowing down no pulse has arrived for longer than the last interval,
      so the true average speed since that pulse is below the cap. The cap makes deceleration visible before
      the timeout and is exact at constant speed.
    """

    def __init__(
        self,
        wheel_diameter_m: float,
        pulses_per_rev: int,
        debounce_us: int,
        timeout_s: float,
        window: int = 1,
    ) -> None:
        if wheel_diameter_m <= 0 or pulses_per_rev < 1 or debounce_us < 0 or timeout_s <= 0 or window < 1:
            raise ValueError("SpeedEstimator needs diameter > 0, pulses_per_rev >= 1, debounce >= 0, timeout > 0")
        self.distance_per_pulse_m = math.pi * wheel_diameter_m / pulses_per_rev
        self._debounce_us = int(debounce_us)
        self._timeout_us = round(timeout_s * 1e6)
        self._intervals: deque[int] = deque(maxlen=window)
        self._long_gap = False  # the only interval is a gap longer than the timeout (see the class docstring)
        self._last_tick: int | None = None
        self._accepted = 0
        self._lock = threading.Lock()

    @property
    def pulse_count(self) -> int:
        """Pulses accepted so far (after debouncing)."""
        return self._accepted

    def on_pulse(self, tick_us: int) -> bool:
        """Record a pulse at tick_us; return False when it was debounced away."""
        tick = int(tick_us) % TICK_MODULUS
        with self._lock:
            if self._last_tick is None:
                self._accept(tick)
                return True
            # Callbacks arrive in order, so the unsigned difference is the true gap (mod 71.6 min).
            gap = tick_diff(self._last_tick, tick)
            if gap == 0 or gap < self._debounce_us:
                return False
            if gap > self._timeout_us or self._long_gap:
                self._intervals.clear()
            self._intervals.append(gap)
            self._long_gap = gap > self._timeout_us
            self._accept(tick)
            return True

    def _accept(self, tick: int) -> None:
        self._last_tick = tick
        self._accepted += 1

    def speed_mps(self, now_tick_us: int) -> float:
        """Speed in m/s at now_tick_us (same clock as the pulses)."""
        now = int(now_tick_us) % TICK_MODULUS
        with self._lock:
            if self._last_tick is None or not self._intervals:
                return 0.0
            # Signed: the reader may have sampled `now` just before a pulse with a later tick was recorded.
            since_last = max(0, signed_tick_diff(self._last_tick, now))
            if since_last > self._timeout_us:
                # Forget the history so a tick wrap ~36 min later cannot bring the old speed back.
                self._intervals.clear()
                return 0.0
            intervals_speed = len(self._intervals) * self.distance_per_pulse_m * 1e6 / sum(self._intervals)
            if since_last == 0:
                return intervals_speed
            return min(intervals_speed, self.distance_per_pulse_m * 1e6 / since_last)

    def reset(self) -> None:
        """Forget all pulses (e.g. after the tachometer restarts)."""
        with self._lock:
            self._intervals.clear()
            self._long_gap = False
            self._last_tick = None


class EstimatorSettings(Protocol):
    """The config's `opto` section (deepnncar.config.OptoParams)."""

    wheel_diameter_m: float
    pulses_per_rev: int
    debounce_us: int
    timeout_s: float
    window: int


def estimator_from(p: EstimatorSettings) -> SpeedEstimator:
    """The opto-coupler's estimator as configured: one place for the actor, lockstep runs and data collection."""
    return SpeedEstimator(p.wheel_diameter_m, p.pulses_per_rev, p.debounce_us, p.timeout_s, p.window)
