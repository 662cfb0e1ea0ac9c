"""Hardware interfaces. Shapes follow the real drivers: cv2.VideoCapture, pigpio edge callbacks, pigpio hardware PWM."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

PulseCallback = Callable[[int], object]  # what it returns is ignored
"""Called with the pulse's tick in microseconds (pigpio style: wraps at 2**32)."""


class Camera(Protocol):
    """A frame source with cv2.VideoCapture's contract."""

    def read(self) -> tuple[bool, np.ndarray | None]:
        """Block until the next frame; return (ok, BGR uint8 image of shape (240, 320, 3))."""
        ...

    def release(self) -> None: ...


class Tachometer(Protocol):
    """The IR opto-coupler: one pulse per wheel revolution, delivered as pigpio-style edge callbacks."""

    def start(self, on_pulse: PulseCallback) -> None:
        """Begin calling on_pulse(tick_us) for every rising edge (from a driver thread)."""
        ...

    def tick_us(self) -> int:
        """The current tick on the same clock as the pulses (for the zero-speed timeout)."""
        ...

    def stop(self) -> None: ...


class PwmOutputs(Protocol):
    """The two hardware PWM channels at 100 Hz: steering servo and throttle ESC. Values are duty-cycle percent."""

    def set_duty(self, steering_duty: float, throttle_duty: float) -> None: ...

    def neutral(self) -> None:
        """Steering centred and throttle neutral (15 % / 15 %)."""
        ...

    def close(self) -> None:
        """Go neutral and release the hardware."""
        ...


class Thermometer(Protocol):
    """The computing unit's temperature sensor."""

    def read_celsius(self) -> float | None:
        """The temperature in °C, or None when the reading is unavailable."""
        ...
