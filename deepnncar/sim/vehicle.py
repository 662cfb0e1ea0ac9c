"""The simulated car: a kinematic bicycle with a lagging steering servo and a lagging motor.

State is kept at the rear axle (where the bicycle model's turning radius is exactly L / tan(delta)); the car's
centre, used for the out-of-track rule, is half a wheelbase ahead. Angles follow the paper at the edges (steering
degrees positive to the right) and tarp coordinates inside (heading CCW from +x, so a right turn lowers it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field

from deepnncar.units import steering_duty_to_deg, throttle_duty_to_mps

# The paper: 15.58-15.70 % <-> 0-1 m/s, and 15.58-15.62 % <-> 0-0.65 m/s; this curve satisfies both.
DEFAULT_THROTTLE_CURVE: tuple[tuple[float, float], ...] = ((15.58, 0.0), (15.62, 0.65), (15.70, 1.0))


class VehicleParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    wheelbase_m: float = Field(0.335, gt=0.05, le=1.0, description="L, Traxxas 1/10 wheelbase, section 'DeepNNCar'")
    max_steer_deg: float = Field(30.0, gt=0.0, le=60.0, description="theta range ±30°, section 'DeepNNCar'")
    steering_duty_range: tuple[float, float] = Field(
        (10.0, 20.0), description="steering duty % at full left / full right, section 'DeepNNCar'"
    )
    throttle_curve: tuple[tuple[float, float], ...] = Field(
        DEFAULT_THROTTLE_CURVE, description="nu: (throttle duty %, steady speed m/s) points, section 'DeepNNCar'"
    )
    servo_tau_s: float = Field(0.08, gt=0.0, le=2.0, description="steering servo first-order time constant (s)")
    servo_rate_dps: float = Field(
        400.0, gt=0.0, le=5000.0, description="steering servo slew limit (deg/s; a hobby servo does 60° in ~0.15 s)"
    )
    motor_tau_s: float = Field(0.35, gt=0.0, le=5.0, description="motor/ESC first-order time constant to speed up (s)")
    brake_tau_s: float = Field(0.15, gt=0.0, le=5.0, description="time constant to slow down / brake (s)")
    wheel_diameter_m: float = Field(0.080, gt=0.0, le=0.5, description="wheel diameter, opto-coupler section")
    pulses_per_rev: int = Field(1, ge=1, le=64, description="opto-coupler pulses per wheel revolution")

    @property
    def min_turn_radius_m(self) -> float:
        return self.wheelbase_m / math.tan(math.radians(self.max_steer_deg))

    @property
    def metres_per_pulse(self) -> float:
        return math.pi * self.wheel_diameter_m / self.pulses_per_rev


@dataclass
class VehicleState:
    x: float  # rear axle, m, tarp coordinates
    y: float
    heading: float  # rad, CCW from +x
    speed: float  # m/s, rear axle, >= 0
    steer_deg: float  # actual servo angle, paper convention: + = right


class Vehicle:
    """Kinematic bicycle. `set_pwm` sets the servo/motor targets; `step` integrates one (small) time step."""

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self.state = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0)
        self.target_steer_deg = 0.0
        self.target_speed = 0.0

    def place(self, centre_x: float, centre_y: float, heading: float, speed: float = 0.0) -> None:
        """Put the car's centre at (x, y) facing `heading`; the servo keeps its angle (the supervisor lifts the car)."""
        half = self.params.wheelbase_m / 2.0
        self.state.x = centre_x - half * math.cos(heading)
        self.state.y = centre_y - half * math.sin(heading)
        self.state.heading = heading
        self.state.speed = speed

    def set_pwm(self, steering_duty: float, throttle_duty: float) -> None:
        p = self.params
        lo, hi = p.steering_duty_range
        duty = min(max(steering_duty, min(lo, hi)), max(lo, hi))
        self.target_steer_deg = steering_duty_to_deg(duty, p.steering_duty_range, p.max_steer_deg)
        # below the curve's first point (neutral 15 % included) the ESC brakes to a stop
        self.target_speed = throttle_duty_to_mps(throttle_duty, p.throttle_curve)

    @property
    def centre(self) -> tuple[float, float]:
        half = self.params.wheelbase_m / 2.0
        s = self.state
        return s.x + half * math.cos(s.heading), s.y + half * math.sin(s.heading)

    @property
    def yaw_rate(self) -> float:
        """rad/s, CCW positive."""
        s = self.state
        return s.speed * math.tan(math.radians(-s.steer_deg)) / self.params.wheelbase_m

    def step(self, dt: float) -> float:
        """Advance dt seconds (keep dt <= 5 ms); returns the distance the rear wheels rolled (m)."""
        p, s = self.params, self.state
        # servo: first-order lag, slew-limited
        want = s.steer_deg + (self.target_steer_deg - s.steer_deg) * (1.0 - math.exp(-dt / p.servo_tau_s))
        max_move = p.servo_rate_dps * dt
        s.steer_deg += min(max(want - s.steer_deg, -max_move), max_move)
        # motor: first-order lag towards the steady-state speed of the commanded duty
        tau = p.motor_tau_s if self.target_speed > s.speed else p.brake_tau_s
        v0 = s.speed
        s.speed = self.target_speed + (v0 - self.target_speed) * math.exp(-dt / tau)
        v = 0.5 * (v0 + s.speed)
        dist = v * dt
        # kinematic bicycle at the rear axle, midpoint heading
        omega = v * math.tan(math.radians(-s.steer_deg)) / p.wheelbase_m
        mid = s.heading + 0.5 * omega * dt
        s.x += dist * math.cos(mid)
        s.y += dist * math.sin(mid)
        s.heading = (s.heading + omega * dt + math.pi) % (2.0 * math.pi) - math.pi
        return dist
