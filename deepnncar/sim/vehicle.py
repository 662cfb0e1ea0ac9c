"""The simulated car: a bicycle with a lagging steering servo and a lagging motor, and the effects a real 1/10 car on a
plastic tarp has (docs/simulator.md "Vehicle"): servo deadband and linkage backlash, understeer and a grip limit on
the tarp, cornering drag that slows the open-loop ESC in turns, and speed drifting with the battery's voltage.

State is kept at the rear axle (where the bicycle model's turning radius is exactly L / tan(delta)); the car's
centre, used for the out-of-track rule, is half a wheelbase ahead. Angles follow the paper at the edges (steering
degrees positive to the right) and tarp coordinates inside (heading CCW from +x, so a right turn lowers it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from deepnncar.actuation import ActuationParams
from deepnncar.units import steering_duty_to_deg, throttle_duty_to_mps

_PAPER_CAR = ActuationParams()  # by default the simulated car answers duties as the paper's car does


class VehicleParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    wheelbase_m: float = Field(0.335, gt=0.05, le=1.0, description="L, Traxxas 1/10 wheelbase, section 'DeepNNCar'")
    max_steer_deg: float = Field(30.0, gt=0.0, le=60.0, description="theta range ±30°, section 'DeepNNCar'")
    steering_duty_range: tuple[float, float] = Field(
        _PAPER_CAR.steering_duty_range, description="steering duty % at full left / full right, section 'DeepNNCar'"
    )
    throttle_curve: tuple[tuple[float, float], ...] = Field(
        tuple(_PAPER_CAR.throttle_curve),
        description="nu: (throttle duty %, steady speed m/s) points, section 'DeepNNCar'",
    )
    servo_tau_s: float = Field(0.08, gt=0.0, le=2.0, description="steering servo first-order time constant (s)")
    servo_rate_dps: float = Field(
        400.0, gt=0.0, le=5000.0, description="steering servo slew limit (deg/s; a hobby servo does 60° in ~0.15 s)"
    )
    motor_tau_s: float = Field(0.35, gt=0.0, le=5.0, description="motor/ESC first-order time constant to speed up (s)")
    brake_tau_s: float = Field(0.15, gt=0.0, le=5.0, description="time constant to slow down / brake (s)")
    wheel_diameter_m: float = Field(0.080, gt=0.0, le=0.5, description="wheel diameter, opto-coupler section")
    pulses_per_rev: int = Field(1, ge=1, le=64, description="opto-coupler pulses per wheel revolution")
    # ---- effects of the real car (docs/simulator.md "Vehicle": the argument and the figure behind each) ----
    servo_deadband_deg: float = Field(
        0.25, ge=0.0, le=5.0, description="servo ignores position errors below this (deg; ~4 us of a 16.7 us/deg pulse)"
    )
    steering_backlash_deg: float = Field(
        1.5, ge=0.0, le=10.0, description="play between the servo horn and the wheels (servo saver, linkage), deg"
    )
    grip_mu: float = Field(
        0.45, gt=0.0, le=2.0, description="tyre-tarp friction coefficient: |a_lat| and |a_long| <= grip_mu g"
    )
    understeer_deg_per_g: float = Field(
        4.0, ge=0.0, le=30.0, description="understeer gradient K: extra steer needed per g of lateral acceleration"
    )
    cornering_drag: float = Field(
        0.4, ge=0.0, le=0.9, description="steady-speed loss at full lock (fraction): tyre scrub loads the open-loop ESC"
    )
    battery_nominal_v: float = Field(
        8.4, gt=0.0, le=20.0, description="7-cell NiMH pack voltage at which throttle_curve holds (V)"
    )
    battery_v_range: tuple[float, float] = Field(
        (7.8, 9.0), description="the pack's voltage under load at the start of a run, drawn per run from the seed (V)"
    )
    battery_sag_v_per_min: float = Field(0.03, ge=0.0, le=2.0, description="voltage lost per minute of driving (V/min)")
    wrinkle_steer_deg: float = Field(
        0.0,
        ge=0.0,
        le=5.0,
        description="rms deflection of the front wheels by the tarp's wrinkles (deg); fitted, docs/simulator.md",
    )
    wrinkle_length_m: float = Field(
        0.3, gt=0.0, le=5.0, description="distance over which that deflection decorrelates: the wrinkles' spacing (m)"
    )

    @model_validator(mode="after")
    def _check_battery(self) -> VehicleParams:
        lo, hi = self.battery_v_range
        if not 0.0 < lo <= hi <= 20.0:
            raise ValueError("battery_v_range must be [low, high] volts with 0 < low <= high <= 20")
        return self

    @property
    def metres_per_pulse(self) -> float:
        return math.pi * self.wheel_diameter_m / self.pulses_per_rev


@dataclass
class VehicleState:
    x: float  # rear axle, m, tarp coordinates
    y: float
    heading: float  # rad, CCW from +x
    speed: float  # m/s, rear axle, >= 0
    steer_deg: float  # actual wheel angle, paper convention: + = right
    servo_deg: float = 0.0  # the servo horn's angle; the wheels follow it through the linkage's backlash
    wrinkle_deg: float = 0.0  # the wheels' deflection by the tarp's wrinkles, on top of steer_deg
    battery_v: float = 8.4  # pack voltage under load


GRAVITY = 9.81  # m/s^2


class Vehicle:
    """`set_pwm` sets the servo/motor targets; `step` integrates one (small) time step."""

    def __init__(
        self, params: VehicleParams, battery_v: float | None = None, rng: np.random.Generator | None = None
    ) -> None:
        self.params = params
        v0 = params.battery_nominal_v if battery_v is None else battery_v
        self.state = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, battery_v=v0)
        self._rng = rng  # draws the wrinkles' deflection; None: a flat tarp
        self.target_steer_deg = 0.0
        self.target_speed = 0.0  # steady speed of the commanded duty at the nominal voltage, straight ahead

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

    def curvature(self, speed: float, steer_deg: float | None = None) -> float:
        """Path curvature (1/m, CCW positive) at this speed and wheel angle (default: the current one): the
        bicycle's tan(delta)/L, less understeer (steady state: kappa = tan(delta) / (L + K v^2 / g)), and never
        more than the tyres' grip allows."""
        p = self.params
        delta = self.effective_steer_deg if steer_deg is None else steer_deg
        k_rad = math.radians(p.understeer_deg_per_g)
        kappa = math.tan(math.radians(-delta)) / (p.wheelbase_m + k_rad * speed * speed / GRAVITY)
        a_max = p.grip_mu * GRAVITY
        if speed * speed * abs(kappa) > a_max:  # past the grip limit the front slides: the car runs wide
            kappa = math.copysign(a_max / (speed * speed), kappa)
        return kappa

    @property
    def effective_steer_deg(self) -> float:
        """The wheels' angle on the tarp: the linkage's, plus the wrinkles' deflection."""
        return self.state.steer_deg + self.state.wrinkle_deg

    @property
    def yaw_rate(self) -> float:
        """rad/s, CCW positive."""
        return self.state.speed * self.curvature(self.state.speed)

    @property
    def lateral_acceleration(self) -> float:
        """m/s^2, CCW (leftward) positive."""
        return self.state.speed * self.yaw_rate

    def steady_speed(self) -> float:
        """The speed the motor settles at for the commanded duty, with this battery voltage and this wheel angle."""
        p, s = self.params, self.state
        drag = p.cornering_drag * min(abs(s.steer_deg) / p.max_steer_deg, 1.0)
        return self.target_speed * (s.battery_v / p.battery_nominal_v) * (1.0 - drag)

    def step(self, dt: float) -> float:
        """Advance dt seconds (keep dt <= 5 ms); returns the distance the rear wheels rolled (m)."""
        p, s = self.params, self.state
        self._step_steering(dt)
        # motor: first-order lag towards the steady speed, no faster than the tyres' grip
        target = self.steady_speed()
        tau = p.motor_tau_s if target > s.speed else p.brake_tau_s
        v0 = s.speed
        v1 = target + (v0 - target) * math.exp(-dt / tau)
        max_dv = p.grip_mu * GRAVITY * dt
        s.speed = min(max(v1, v0 - max_dv), v0 + max_dv)
        if self.target_speed > 0.0:
            s.battery_v = max(0.0, s.battery_v - p.battery_sag_v_per_min * dt / 60.0)
        v = 0.5 * (v0 + s.speed)
        dist = v * dt
        self._roll_over_wrinkles(dist)
        # bicycle at the rear axle, midpoint heading
        omega = v * self.curvature(v)
        mid = s.heading + 0.5 * omega * dt
        s.x += dist * math.cos(mid)
        s.y += dist * math.sin(mid)
        s.heading = (s.heading + omega * dt + math.pi) % (2.0 * math.pi) - math.pi
        return dist

    def _step_steering(self, dt: float) -> None:
        """Servo: first-order lag, slew-limited, still inside its deadband; the wheels follow the horn through
        the linkage's backlash (they move only once the play is taken up)."""
        p, s = self.params, self.state
        error = self.target_steer_deg - s.servo_deg
        if abs(error) > p.servo_deadband_deg:
            want = error * (1.0 - math.exp(-dt / p.servo_tau_s))
            max_move = p.servo_rate_dps * dt
            s.servo_deg += min(max(want, -max_move), max_move)
        half_play = p.steering_backlash_deg / 2.0
        s.steer_deg = min(max(s.steer_deg, s.servo_deg - half_play), s.servo_deg + half_play)

    def _roll_over_wrinkles(self, dist: float) -> None:
        """The wrinkles' deflection: an Ornstein-Uhlenbeck process in distance rolled (rms wrinkle_steer_deg,
        decorrelating over wrinkle_length_m), so it changes as fast as the car drives over them."""
        p, s = self.params, self.state
        if self._rng is None or p.wrinkle_steer_deg <= 0.0 or dist <= 0.0:
            return
        keep = math.exp(-dist / p.wrinkle_length_m)
        s.wrinkle_deg = s.wrinkle_deg * keep + p.wrinkle_steer_deg * math.sqrt(1.0 - keep * keep) * float(
            self._rng.standard_normal()
        )
