"""Kinematic bicycle, servo/motor lag, throttle curve; and the real car's effects (grip, understeer, deadband,
backlash, cornering drag, battery)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deepnncar.sim.vehicle import Vehicle, VehicleParams

# the kinematic car with every real-car effect switched off
IDEAL = VehicleParams(
    servo_deadband_deg=0.0,
    steering_backlash_deg=0.0,
    understeer_deg_per_g=0.0,
    cornering_drag=0.0,
    battery_sag_v_per_min=0.0,
)


def drive(v: Vehicle, seconds: float, dt: float = 0.005) -> list[tuple[float, float]]:
    pts = []
    for _ in range(round(seconds / dt)):
        v.step(dt)
        pts.append((v.state.x, v.state.y))
    return pts


@pytest.mark.parametrize(("duty", "sign"), [(20.0, -1.0), (10.0, 1.0), (17.5, -1.0)])
def test_turning_radius_is_wheelbase_over_tan_delta(duty: float, sign: float) -> None:
    p = IDEAL
    v = Vehicle(p)
    v.set_pwm(duty, 15.62)
    drive(v, 3.0)  # settle servo and motor
    h0 = v.state.heading
    drive(v, 0.2)
    turned = (v.state.heading - h0 + math.pi) % (2 * math.pi) - math.pi
    pts = np.array(drive(v, 4.0))
    # circle fit (algebraic) of the rear-axle path
    a = np.column_stack([2 * pts[:, 0], 2 * pts[:, 1], np.ones(len(pts))])
    b = (pts**2).sum(axis=1)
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


@pytest.mark.parametrize(
    ("duty", "speed"),
    [(15.0, 0.0), (15.50, 0.0), (15.58, 0.0), (15.60, 0.325), (15.62, 0.65), (15.66, 0.825), (15.70, 1.0)],
)
def test_throttle_curve(duty: float, speed: float) -> None:
    v = Vehicle(IDEAL)
    v.set_pwm(15.0, duty)
    assert v.target_speed == pytest.approx(speed)
    drive(v, 4.0)
    assert v.state.speed == pytest.approx(speed, abs=1e-3)


def test_servo_and_motor_lag() -> None:
    p = IDEAL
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
    v = Vehicle(IDEAL)
    v.set_pwm(15.0, 15.70)
    drive(v, 3.0)
    total = sum(v.step(0.005) for _ in range(200))
    assert total == pytest.approx(1.0, rel=1e-3)
    assert v.state.x > 1.0  # straight ahead along +x
    assert v.state.y == pytest.approx(0.0, abs=1e-9)


def circle_radius(pts: np.ndarray) -> float:
    a = np.column_stack([2 * pts[:, 0], 2 * pts[:, 1], np.ones(len(pts))])
    b = (pts**2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(a, b, rcond=None)[0]
    return math.sqrt(c + cx * cx + cy * cy)


def test_grip_limits_lateral_acceleration() -> None:
    # full lock at 1 m/s asks for v^2 / R = 1 / 0.58 = 1.7 m/s^2; a tarp with mu 0.1 gives at most 0.98
    p = IDEAL.model_copy(update={"grip_mu": 0.1})
    v = Vehicle(p)
    v.set_pwm(20.0, 15.70)
    drive(v, 4.0)
    speed = v.state.speed
    radius = circle_radius(np.array(drive(v, 3.0)))
    assert speed == pytest.approx(1.0, abs=0.01)
    assert speed * speed / radius == pytest.approx(0.1 * 9.81, rel=0.02)  # slides along the grip limit
    assert abs(v.lateral_acceleration) <= 0.1 * 9.81 + 1e-9
    grippy = Vehicle(IDEAL)
    grippy.set_pwm(20.0, 15.70)
    drive(grippy, 4.0)
    assert circle_radius(np.array(drive(grippy, 3.0))) == pytest.approx(
        p.wheelbase_m / math.tan(math.radians(p.max_steer_deg)), rel=0.01
    )


def test_understeer_widens_the_turn_with_speed() -> None:
    p = IDEAL.model_copy(update={"understeer_deg_per_g": 20.0})
    radii = {}
    for duty in (15.60, 15.70):
        v = Vehicle(p)
        v.set_pwm(17.5, duty)
        drive(v, 4.0)
        speed = v.state.speed
        radii[duty] = circle_radius(np.array(drive(v, 3.0)))
        k_rad = math.radians(20.0)
        want = (p.wheelbase_m + k_rad * speed**2 / 9.81) / math.tan(math.radians(15.0))
        assert radii[duty] == pytest.approx(want, rel=0.01)
    assert radii[15.70] > radii[15.60] * 1.05


def test_servo_deadband_ignores_small_steps() -> None:
    p = IDEAL.model_copy(update={"servo_deadband_deg": 0.5})
    v = Vehicle(p)
    v.set_pwm(15.0 + 0.4 / 6.0, 15.0)  # 0.4 deg, inside the deadband
    drive(v, 1.0)
    assert v.state.servo_deg == 0.0
    v.set_pwm(15.0 + 3.0 / 6.0, 15.0)  # 3 deg: moves, and stops within the deadband of the target
    drive(v, 1.0)
    assert 3.0 - 0.5 <= v.state.servo_deg < 3.0
    assert v.state.steer_deg == v.state.servo_deg  # no backlash here


def test_backlash_leaves_the_wheels_where_the_play_ends() -> None:
    p = IDEAL.model_copy(update={"steering_backlash_deg": 2.0})
    results = {}
    for side in (20.0, 10.0):
        v = Vehicle(p)
        v.set_pwm(side, 15.0)
        drive(v, 1.0)
        assert abs(v.state.steer_deg) == pytest.approx(30.0 - 1.0, abs=1e-3)  # lags the horn by half the play
        v.set_pwm(15.0, 15.0)  # back to centre: the horn reaches 0, the wheels stop half the play short
        drive(v, 1.0)
        assert v.state.servo_deg == pytest.approx(0.0, abs=1e-3)
        results[side] = v.state.steer_deg
    assert results[20.0] == pytest.approx(1.0, abs=1e-3)
    assert results[10.0] == pytest.approx(-1.0, abs=1e-3)


def test_reversing_inside_the_play_does_not_move_the_wheels() -> None:
    p = IDEAL.model_copy(update={"steering_backlash_deg": 2.0})
    v = Vehicle(p)
    v.set_pwm(15.0 + 6.0 / 6.0, 15.0)  # +6 deg
    drive(v, 1.0)
    wheels = v.state.steer_deg
    v.set_pwm(15.0 + 4.5 / 6.0, 15.0)  # the horn backs off 1.5 deg: within the 2 deg play
    drive(v, 1.0)
    assert v.state.steer_deg == pytest.approx(wheels)


def test_battery_voltage_changes_speed_at_a_fixed_pwm() -> None:
    speeds = {}
    for volts in (7.8, 8.4, 9.0):
        v = Vehicle(IDEAL, battery_v=volts)
        v.set_pwm(15.0, 15.60)
        drive(v, 4.0)
        speeds[volts] = v.state.speed
    assert speeds[8.4] == pytest.approx(0.325, abs=1e-3)  # the paper's map holds at the nominal voltage
    assert speeds[9.0] / speeds[7.8] == pytest.approx(9.0 / 7.8, rel=1e-3)


def test_battery_sags_while_driving() -> None:
    p = IDEAL.model_copy(update={"battery_sag_v_per_min": 0.5})
    v = Vehicle(p, battery_v=8.4)
    v.set_pwm(15.0, 15.60)
    drive(v, 3.0)
    early = v.state.speed
    drive(v, 60.0)
    assert v.state.battery_v == pytest.approx(8.4 - 0.5 * 63.0 / 60.0, abs=1e-3)
    assert v.state.speed == pytest.approx(early * v.state.battery_v / (8.4 - 0.5 * 3.0 / 60.0), rel=0.01)


def test_cornering_drag_slows_the_car_in_turns() -> None:
    p = IDEAL.model_copy(update={"cornering_drag": 0.4})
    v = Vehicle(p)
    v.set_pwm(20.0, 15.62)
    drive(v, 4.0)
    assert v.state.speed == pytest.approx(0.65 * 0.6, rel=1e-3)
    v.set_pwm(15.0, 15.62)
    drive(v, 4.0)
    assert v.state.speed == pytest.approx(0.65, rel=1e-3)


def test_grip_limits_acceleration() -> None:
    p = IDEAL.model_copy(update={"grip_mu": 0.05, "motor_tau_s": 0.01})
    v = Vehicle(p)
    v.set_pwm(15.0, 15.70)
    drive(v, 0.5)
    assert v.state.speed == pytest.approx(0.05 * 9.81 * 0.5, rel=0.02)


def test_wrinkles_deflect_the_wheels_by_their_rms_over_their_spacing() -> None:
    p = IDEAL.model_copy(update={"wrinkle_steer_deg": 1.0, "wrinkle_length_m": 0.3})
    v = Vehicle(p, rng=np.random.default_rng(0))
    v.set_pwm(15.0, 15.70)  # 1 m/s straight ahead
    drive(v, 2.0)
    samples = []
    for _ in range(4000):  # 200 m, sampled every 5 cm
        drive(v, 0.05)
        samples.append(v.state.wrinkle_deg)
    w = np.array(samples)
    assert w.std() == pytest.approx(1.0, rel=0.1)
    lag = 6  # 0.30 m apart: correlation e^-1
    corr = float(np.corrcoef(w[:-lag], w[lag:])[0, 1])
    assert corr == pytest.approx(math.exp(-1.0), abs=0.1)
    assert v.effective_steer_deg == pytest.approx(v.state.steer_deg + v.state.wrinkle_deg)


def test_wrinkles_need_motion_and_a_wrinkled_tarp() -> None:
    p = IDEAL.model_copy(update={"wrinkle_steer_deg": 1.0})
    parked = Vehicle(p, rng=np.random.default_rng(0))
    drive(parked, 1.0)  # standing still: nothing rolls over a wrinkle
    assert parked.state.wrinkle_deg == 0.0
    flat = Vehicle(IDEAL, rng=np.random.default_rng(0))  # wrinkle_steer_deg 0
    flat.set_pwm(15.0, 15.70)
    drive(flat, 2.0)
    assert flat.state.wrinkle_deg == 0.0
