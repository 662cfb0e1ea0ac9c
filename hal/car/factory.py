"""Open the car's devices from `CarHalParams`. Each pigpio device gets its own daemon connection and owns it,
because each lives in its own actor process (GPIO actor: PWM; opto-coupler actor: tachometer)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from deepnncar.actuation import ActuationParams
from deepnncar.hal.car.params import CarHalParams
from deepnncar.hal.car.pigpio_link import connect_pigpio, release_pigpio
from deepnncar.hal.car.pwm import PigpioPwm
from deepnncar.hal.car.tachometer import PigpioTachometer
from deepnncar.hal.car.thermometer import SysfsThermometer

if TYPE_CHECKING:
    from deepnncar.hal.car.camera import VideoCaptureCamera


def open_camera(params: CarHalParams) -> VideoCaptureCamera:
    """The webcam; UserError("camera <source>: cannot open ...") when it cannot be opened."""
    from deepnncar.hal.car.camera import VideoCaptureCamera  # OpenCV only where a camera is opened

    return VideoCaptureCamera(params.camera_source, params.camera_width, params.camera_height, params.camera_fps)


def open_tachometer(params: CarHalParams) -> PigpioTachometer:
    """The opto-coupler; UserError("pigpiod at host:port: not running; ...") when the daemon is down."""
    pi = connect_pigpio(params.pigpio_host, params.pigpio_port)
    try:
        return PigpioTachometer(pi, params, owns_pi=True)
    except BaseException:
        release_pigpio(pi)
        raise


def open_pwm(params: CarHalParams, limits: ActuationParams, failsafe_timeout_s: float | None = None) -> PigpioPwm:
    """Both PWM outputs, neutral and with the ESC armed (blocks esc_arm_s); with failsafe_timeout_s, the fail-safe
    script runs in pigpiod. The caller should then call `deepnncar.hal.car.pwm.install_neutral_on_exit(pwm)` from
    its main thread."""
    pi = connect_pigpio(params.pigpio_host, params.pigpio_port)
    try:
        return PigpioPwm(pi, params, limits, owns_pi=True, failsafe_timeout_s=failsafe_timeout_s)
    except BaseException:
        release_pigpio(pi)
        raise


def open_thermometer(params: CarHalParams, log: logging.Logger) -> SysfsThermometer | None:
    """The thermometer, or None after ONE warning when there is no readable sensor (e.g. not on a Pi)."""
    thermometer = SysfsThermometer(params.thermal_zone, params.use_vcgencmd)
    if thermometer.read_celsius() is None:
        fallback = " nor vcgencmd" if params.use_vcgencmd else ""
        log.warning(
            "no temperature sensor (%s%s readable): temperature readings disabled", params.thermal_zone, fallback
        )
        return None
    return thermometer
