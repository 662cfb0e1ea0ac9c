"""The car's PWM range and limits live once, in the `actuation` config: a changed range reaches every user."""

from __future__ import annotations

import pytest

from deepnncar.config import Config, load_config
from deepnncar.decision import ControllerOutputs, CvOutput, RlOutput
from deepnncar.strategies import make_strategy, strategy_classes

CHANGED = {
    "actuation.steering_duty_range": [11.0, 19.0],
    "actuation.neutral_steering_duty": 15.2,
    "actuation.neutral_throttle_duty": 14.9,
    "actuation.throttle_max_duty": 15.66,
    "actuation.pwm_frequency_hz": 50,
}


@pytest.fixture
def cfg() -> Config:
    return load_config(None, {"hal": "car", **CHANGED})


def outputs(theta_cv: float | None, theta_lec: float | None = None) -> ControllerOutputs:
    cv = None if theta_cv is None else CvOutput(theta_cv=theta_cv, lane_count=2, segment="straight", stop=False)
    return ControllerOutputs(label=1, speed_mps=0.3, cv=cv, theta_lec=theta_lec, rl=RlOutput(1.0, 0.0, 15.6))


@pytest.mark.parametrize("strategy", sorted(strategy_classes()))
def test_every_strategy_clips_to_the_configured_range_and_stops_at_its_neutral(cfg: Config, strategy: str) -> None:
    s = make_strategy(cfg.model_copy(update={"run": cfg.run.model_copy(update={"strategy": strategy})}))
    assert s.decide(outputs(25.0, 25.0)).steering_duty == 19.0
    assert s.decide(outputs(5.0, 5.0)).steering_duty == 11.0
    stop = s.decide(outputs(None))
    assert stop.stop and (stop.steering_duty, stop.throttle_duty) == (15.2, 14.9)


def test_the_car_pwm_driver_and_its_failsafe_get_the_configured_limits(
    cfg: Config, monkeypatch: pytest.MonkeyPatch
) -> None:
    from deepnncar.hal import factory
    from deepnncar.hal.car import factory as car_factory
    from deepnncar.hal.car import pwm
    from deepnncar.hal.car.pwm import duty_percent_to_hpwm, failsafe_script

    seen: list[object] = []
    monkeypatch.setattr(car_factory, "open_pwm", lambda _car, limits, **_: seen.append(limits))
    monkeypatch.setattr(pwm, "neutral_once", lambda _car, limits: seen.append(limits))
    monkeypatch.setattr(pwm, "install_neutral_on_exit", lambda *_, **__: None)
    factory.open_pwm(cfg, bus=None)  # type: ignore[arg-type]
    factory.set_neutral_once(cfg, bus=None)  # type: ignore[arg-type]
    assert seen == [cfg.actuation, cfg.actuation]
    script = failsafe_script(cfg.car, cfg.actuation, 0.2).decode()
    assert f"hp {cfg.car.throttle_pin} 50 {duty_percent_to_hpwm(14.9)}" in script
    assert f"hp {cfg.car.steering_pin} 50 {duty_percent_to_hpwm(15.2)}" in script


def test_range_checks_and_the_client_follow_the_config(cfg: Config) -> None:
    from deepnncar.web.control import calibration_of

    a = cfg.actuation
    assert a.in_range(11.0, 14.9) and a.in_range(19.0, 15.66)
    assert not a.in_range(10.5, 15.0) and not a.in_range(15.0, 15.68) and not a.in_range(15.0, 14.8)
    cal = calibration_of(a)
    assert (cal.steering_duty_range, cal.neutral_steering_duty, cal.neutral_throttle_duty) == ((11.0, 19.0), 15.2, 14.9)
