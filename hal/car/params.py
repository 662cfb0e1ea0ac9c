"""Parameters of the real car's drivers (pigpio PWM, opto-coupler tachometer, webcam, thermometer)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

# GPIO -> hardware PWM channel (pigpio hardware_PWM docs). Pins on one channel share one duty.
HARDWARE_PWM_CHANNEL: Mapping[int, int] = MappingProxyType(
    {12: 0, 13: 1, 18: 0, 19: 1, 40: 0, 41: 1, 45: 1, 52: 0, 53: 1}
)


def _env_pigpio_host() -> str:
    # Same environment variable as the pigpio client library itself.
    return os.environ.get("PIGPIO_ADDR", "") or "localhost"


def _env_pigpio_port() -> int:
    value = os.environ.get("PIGPIO_PORT", "") or "8888"
    try:
        return int(value)
    except ValueError:
        return 8888


# the PWM keys this section had before the car's limits moved to `actuation` (one source), and where they went
MOVED_TO_ACTUATION = {
    "steering_neutral_duty": "neutral_steering_duty",
    "throttle_neutral_duty": "neutral_throttle_duty",
    "steering_duty_min": "steering_duty_range",
    "steering_duty_max": "steering_duty_range",
    "throttle_duty_min": "neutral_throttle_duty",
    "throttle_duty_max": "throttle_max_duty",
    "pwm_frequency_hz": "pwm_frequency_hz",
}


class CarHalParams(BaseModel):
    """The car's HAL. Defaults are the original DeepNNCar's wiring and the paper's figures (docs/car-setup.md)."""

    model_config = ConfigDict(extra="forbid")

    # pigpio daemon
    pigpio_host: str = Field(
        default_factory=_env_pigpio_host,
        min_length=1,
        description="pigpiod host; default PIGPIO_ADDR or localhost (pigpio's own default)",
    )
    pigpio_port: int = Field(
        default_factory=_env_pigpio_port,
        ge=1,
        le=65535,
        description="pigpiod port; default PIGPIO_PORT or 8888 (pigpio's own default)",
    )

    # PWM outputs; their duty ranges, neutral and frequency are the brain's `actuation` section (ActuationParams)
    throttle_pin: int = Field(18, ge=0, le=53, description="ESC on GPIO18, hardware PWM channel 0 (original code)")
    steering_pin: int = Field(19, ge=0, le=53, description="servo on GPIO19, hardware PWM channel 1 (original code)")
    esc_arm_s: float = Field(
        1.0, ge=0.0, le=10.0, description="hold neutral this long at start to arm the ESC; 0.5-2 s (original code)"
    )

    # opto-coupler tachometer (wheel size, debounce and zero-speed timeout: the shared `opto` section)
    tacho_pin: int = Field(21, ge=0, le=31, description="slot IR opto-coupler on GPIO21 (original code)")
    glitch_filter_us: int = Field(
        100,
        ge=0,
        le=300_000,
        description="pigpio set_glitch_filter steady time on the pin (µs), 0 = off; drops slot-edge chatter",
    )

    # webcam
    camera_source: int | str = Field(
        0, description="cv2.VideoCapture source: device index, /dev/videoN, a video file, or a stream URL"
    )
    camera_width: int = Field(320, ge=16, le=4096, description="frame width, 320 px (paper Sec. IV)")
    camera_height: int = Field(240, ge=16, le=4096, description="frame height, 240 px (paper Sec. IV)")
    camera_fps: float = Field(30.0, gt=0.0, le=240.0, description="frame rate, 30 fps (paper Sec. IV)")

    # thermometer
    thermal_zone: str = Field(
        "/sys/class/thermal/thermal_zone0/temp",
        min_length=1,
        description="sysfs file in milli-°C (Raspberry Pi OS)",
    )
    use_vcgencmd: bool = Field(
        True, description="fall back to `vcgencmd measure_temp` (costs a fork) only when the sysfs file is missing"
    )

    @model_validator(mode="before")
    @classmethod
    def _moved(cls, data: Any) -> Any:
        moved = sorted(set(data) & MOVED_TO_ACTUATION.keys()) if isinstance(data, dict) else []
        if moved:
            raise ValueError(
                f"{moved[0]} is now actuation.{MOVED_TO_ACTUATION[moved[0]]} (or run `deepnncar calibrate`)"
            )
        return data

    @model_validator(mode="after")
    def _check_ranges(self) -> CarHalParams:
        for name, pin in (("throttle_pin", self.throttle_pin), ("steering_pin", self.steering_pin)):
            if pin not in HARDWARE_PWM_CHANNEL:
                raise ValueError(f"{name} {pin} is not a hardware-PWM GPIO (one of {sorted(HARDWARE_PWM_CHANNEL)})")
        if HARDWARE_PWM_CHANNEL[self.throttle_pin] == HARDWARE_PWM_CHANNEL[self.steering_pin]:
            raise ValueError("throttle_pin and steering_pin share a hardware PWM channel (use e.g. 18 and 19)")
        return self
