"""Open the devices of the configured body: the simulated stand-ins or the car's drivers."""

from __future__ import annotations

import logging
from pathlib import Path

from deepnncar.config import Config
from deepnncar.hal.interfaces import Camera, PwmOutputs, Tachometer, Thermometer
from deepnncar.messaging.bus import Bus


def open_camera(cfg: Config, bus: Bus) -> Camera:
    if cfg.hal == "sim":
        from deepnncar.hal.sim.standins import SimCamera

        return SimCamera(bus)
    from deepnncar.hal.car import factory

    return factory.open_camera(cfg.car)


def open_tachometer(cfg: Config, runtime_dir: Path, owner: str) -> Tachometer:
    if cfg.hal == "sim":
        from deepnncar.hal.sim.standins import SimTachometer

        return SimTachometer(runtime_dir, owner)
    from deepnncar.hal.car import factory

    return factory.open_tachometer(cfg.car)


def open_pwm(cfg: Config, bus: Bus) -> PwmOutputs:
    if cfg.hal == "sim":
        from deepnncar.hal.sim.standins import SimPwm

        a = cfg.actuation
        return SimPwm(bus, a.neutral_steering_duty, a.neutral_throttle_duty)
    from deepnncar.hal.car import factory
    from deepnncar.hal.car.pwm import install_neutral_on_exit

    # the fail-safe in pigpiod trips after the GPIO actor's own command watchdog time (docs/reliability.md)
    pwm = factory.open_pwm(cfg.car, failsafe_timeout_s=cfg.actuation.watchdog_s)
    # the actor's own SIGTERM stop (actors/base.py) closes the outputs; atexit is the backstop for any other way out
    install_neutral_on_exit(pwm, handle_sigterm=False)
    return pwm


def set_neutral_once(cfg: Config, bus: Bus) -> None:
    """Throttle neutral and steering centre now, from a process that does not own the outputs (the supervisor,
    on reaping a dead GPIO actor)."""
    if cfg.hal == "sim":
        open_pwm(cfg, bus).neutral()
        return
    from deepnncar.hal.car.pwm import neutral_once

    neutral_once(cfg.car)


def open_thermometer(cfg: Config, bus: Bus, log: logging.Logger) -> Thermometer | None:
    if cfg.hal == "sim":
        from deepnncar.hal.sim.standins import SimThermometer

        return SimThermometer(bus, cfg.sim.thermal.sensor_step_c)
    from deepnncar.hal.car import factory

    return factory.open_thermometer(cfg.car, log)
