"""Kinematic bicycle, servo/motor lag, throttle curve."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deepnncar.sim.vehicle import Vehicle, VehicleParams


def drive(v: Vehicle, seconds: float, dt: float = 0.005) -> list[tuple[float, float]]:
    pts = []
    for _ in range(round(seconds / dt)):
        v.step(dt)
        pts.append((v.state.x, v.state.y))
    return pts


@pytest.mark.parametrize(("duty", "sign"), [(20.0, -1.0), (10.0, 1.0), (17.5, -1.0)])
def test_turning_radius_is_wheelbase_over_tan_delta(duty: float, sign: float) -> None:
    p = VehicleParams()
    v = Vehicle(p)
    v.set_pwm(duty, 15.62)
    drive(v, 3.0)  # settle servo and motor
    h0 = v.state.heading
    drive(v, 0.2)
    turned = (v.state.heading - h0 + math.pi) % (2 * math.pi) - math.pi
    pts = np.array(drive(v, 4.0))
    # circle fit (algebraic) of the rear-axle path
    a = np.column_stack([2 * pts[:, 0], 2 * pts[:, 1], np.ones(len(pts))])
    b = (pts ** 2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(a, b, rcond=None)[0]
    radius = math.sqrt(c + cx * cx + cy * cy)
    delta = math.radians(abs((duty - 15.0) / 5.0 * 30.0))
    assert radius == pytest.approx(p.wheelbase_m / math.tan(delta), rel=0.01)
    assert math.copysign(1.0, turned) == sign  # 20 % = full right lowers the heading; 10 % = full left raises it


def test_paper_steering_convention() -> None:
    v = Vehicle(VehicleParams())
    v.set_pwm(20.0, 15.0)
    assert v.target_steer_deg == pytest.approx(30.0)
    v.set_pwm(10.0, 15.0)
    assert v.target_steer_deg == pytest.approx(-30.0)
    v.set_pwm(25.0, 15.0)  # out of range is clamped to the servo's travel
    assert v.target_steer_deg == pytest.approx(30.0)


@pytest.mark.parametrize(("duty", "speed"), [(15.0, 0.0), (15.50, 0.0), (15.58, 0.0), (15.60, 0.325),
                                             (15.62, 0.65), (15.66, 0.825), (15.70, 1.0)])
def test_throttle_curve(duty: float, speed: float) -> None:
    v = Vehicle(VehicleParams())
    v.set_pwm(15.0, duty)
    assert v.target_speed == pytest.approx(speed)
    drive(v, 4.0)
    assert v.state.speed == pytest.approx(speed, abs=1e-3)


def test_servo_and_motor_lag() -> None:
    p = VehicleParams()
    v = Vehicle(p)
    v.set_pwm(20.0, 15.62)
    v.step(0.005)
    assert 0.0 < v.state.steer_deg < 30.0 * 0.2  # not instant
    assert 0.0 < v.state.speed < 0.65 * 0.05
    drive(v, p.motor_tau_s - 0.005)
    assert v.state.speed == pytest.approx(0.65 * (1 - math.exp(-1.0)), rel=0.02)  # one time constant: 63 %
    drive(v, 2.0)
    v.set_pwm(15.0, 15.0)  # neutral brakes to a stop
    drive(v, 2.0)
    assert v.state.speed < 0.01
    assert v.state.steer_deg == pytest.approx(0.0, abs=0.1)


def test_distance_matches_speed() -> None:
    v = Vehicle(VehicleParams())
    v.set_pwm(15.0, 15.70)
    drive(v, 3.0)
    total = sum(v.step(0.005) for _ in range(200))
    assert total == pytest.approx(1.0, rel=1e-3)
    assert v.state.x > 1.0  # straight ahead along +x
    assert v.state.y == pytest.approx(0.0, abs=1e-9)
