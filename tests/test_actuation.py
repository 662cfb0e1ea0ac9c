from __future__ import annotations

import math

import pytest

from deepnncar.actuation import ActuationParams, CommandWatchdog, limit_command, neutral


@pytest.fixture
def params() -> ActuationParams:
    return ActuationParams()


def test_paper_maps(params: ActuationParams) -> None:
    assert params.steering_to_deg(10.0) == pytest.approx(-30.0)
    assert params.steering_to_deg(20.0) == pytest.approx(30.0)
    assert params.steering_to_deg(15.0) == pytest.approx(0.0)
    assert params.duty_to_speed(15.58) == pytest.approx(0.0)
    assert params.duty_to_speed(15.62) == pytest.approx(0.65)
    assert params.duty_to_speed(15.70) == pytest.approx(1.0)
    assert params.duty_to_speed(15.0) == 0.0
    assert params.speed_to_duty(params.duty_to_speed(15.60)) == pytest.approx(15.60)


def test_clamps_out_of_range(params: ActuationParams) -> None:
    act = limit_command(params, 25.0, 16.5)
    assert (act.steering_duty, act.throttle_duty, act.clamped) == (20.0, 15.70, True)
    act = limit_command(params, 5.0, 10.0)
    assert (act.steering_duty, act.throttle_duty, act.clamped) == (10.0, 15.0, True)
    act = limit_command(params, 12.0, 15.6)
    assert (act.steering_duty, act.throttle_duty, act.clamped) == (12.0, 15.6, False)


def test_non_finite_becomes_neutral(params: ActuationParams) -> None:
    act = limit_command(params, math.nan, math.inf)
    assert (act.steering_duty, act.throttle_duty, act.clamped) == (15.0, 15.0, True)
    assert neutral(params).throttle_duty == 15.0


def test_watchdog_expires_after_timeout() -> None:
    dog = CommandWatchdog(0.25)
    assert dog.expired(0.0)
    dog.feed(10.0)
    assert not dog.expired(10.2)
    assert dog.remaining(10.2) == pytest.approx(0.05)
    assert dog.expired(10.25)


def test_bad_throttle_curve_rejected() -> None:
    with pytest.raises(ValueError):
        ActuationParams(throttle_curve=[(15.6, 0.0), (15.59, 1.0)])
