"""The GPIO actor's pure logic: duty-cycle limits, the paper's PWM maps, and the command watchdog."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field, model_validator

from deepnncar import units


class ActuationParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    steering_duty_range: tuple[float, float] = Field(
        (10.0, 20.0), description="servo duty % for full left .. full right (paper 'DeepNNCar': [10 %, 20 %])"
    )
    max_steering_deg: float = Field(
        30.0, gt=0, le=45, description="steering angle at the ends of the duty range (paper: ±30°)"
    )
    neutral_steering_duty: float = Field(15.0, ge=0, le=100, description="steering centred, duty % (original code)")
    neutral_throttle_duty: float = Field(
        15.0, ge=0, le=100, description="ESC neutral, duty % (original code); the lowest throttle: no reverse"
    )
    throttle_max_duty: float = Field(
        15.70, ge=0, le=100, description="highest throttle duty % allowed (paper: 15.70 % = 1 m/s)"
    )
    throttle_curve: list[tuple[float, float]] = Field(
        [(15.58, 0.0), (15.62, 0.65), (15.70, 1.0)],
        description=(
            "throttle duty % -> speed m/s, piecewise linear (paper 'DeepNNCar': 15.58-15.70 % <-> 0-1 m/s, and "
            "'The Learning Approach': [15.58, 15.62] % <-> [0, 0.65] m/s; this curve satisfies both)"
        ),
    )
    pwm_frequency_hz: int = Field(100, ge=1, le=1000, description="PWM frequency (paper: 10 ms period, 100 Hz)")
    watchdog_s: float = Field(
        0.20,
        gt=0,
        le=5,
        description="neutral when no command arrives within this time (200 ms: within 250 ms of the fault itself)",
    )

    @model_validator(mode="after")
    def _check(self) -> ActuationParams:
        lo, hi = self.steering_duty_range
        if not lo < self.neutral_steering_duty < hi:
            raise ValueError("neutral_steering_duty must lie inside steering_duty_range")
        duties = [p[0] for p in self.throttle_curve]
        speeds = [p[1] for p in self.throttle_curve]
        if len(self.throttle_curve) < 2 or any(b <= a for a, b in itertools.pairwise(duties)):
            raise ValueError("throttle_curve needs at least two points with increasing duty")
        if any(b <= a for a, b in itertools.pairwise(speeds)) or speeds[0] != 0.0:
            raise ValueError("throttle_curve speeds must start at 0 and increase")
        if not self.neutral_throttle_duty < duties[0] <= self.throttle_max_duty:
            raise ValueError("throttle_curve must start above neutral_throttle_duty and at or below throttle_max_duty")
        return self

    def in_range(self, steering_duty: float, throttle_duty: float) -> bool:
        """Inside the car's limits: steering in its duty band, throttle from neutral (no reverse) to its maximum."""
        lo, hi = self.steering_duty_range
        return lo <= steering_duty <= hi and self.neutral_throttle_duty <= throttle_duty <= self.throttle_max_duty

    def speed_to_duty(self, speed_mps: float) -> float:
        return units.throttle_mps_to_duty(speed_mps, self.throttle_curve)

    def duty_to_speed(self, duty: float) -> float:
        return units.throttle_duty_to_mps(duty, self.throttle_curve)

    def steering_to_deg(self, duty: float) -> float:
        return units.steering_duty_to_deg(duty, self.steering_duty_range, self.max_steering_deg)


@dataclass(frozen=True)
class Actuation:
    steering_duty: float
    throttle_duty: float
    clamped: bool  # the command was out of range (or not finite) and was limited


def limit_command(params: ActuationParams, steering_duty: float, throttle_duty: float) -> Actuation:
    """Clamp a command into the car's safe duty ranges; a non-finite value becomes neutral."""
    lo, hi = params.steering_duty_range
    steer = steering_duty if math.isfinite(steering_duty) else params.neutral_steering_duty
    throttle = throttle_duty if math.isfinite(throttle_duty) else params.neutral_throttle_duty
    limited_steer = min(max(steer, lo), hi)
    limited_throttle = min(max(throttle, params.neutral_throttle_duty), params.throttle_max_duty)
    clamped = limited_steer != steering_duty or limited_throttle != throttle_duty
    return Actuation(limited_steer, limited_throttle, clamped)


def neutral(params: ActuationParams) -> Actuation:
    return Actuation(params.neutral_steering_duty, params.neutral_throttle_duty, clamped=False)


class CommandWatchdog:
    """Neutral when the command path goes quiet: expired() once no command was fed for `timeout_s`."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self._last_fed: float | None = None

    def feed(self, now_s: float) -> None:
        self._last_fed = now_s

    def expired(self, now_s: float) -> bool:
        return self._last_fed is None or now_s - self._last_fed >= self.timeout_s

    def remaining(self, now_s: float) -> float:
        """Seconds until expiry (0 when expired)."""
        if self._last_fed is None:
            return 0.0
        return max(0.0, self.timeout_s - (now_s - self._last_fed))
