"""Simulated stand-ins for the car's devices, backed by the world process over the registry's world.* links.

They keep the real drivers' contracts (hal.interfaces): the camera blocks for the next frame like
cv2.VideoCapture.read(); the tachometer calls back per pulse with a µs tick like pigpio; PWM takes duty percent.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from deepnncar.hal.interfaces import PulseCallback
from deepnncar.messages import Pwm
from deepnncar.messaging.bus import Bus
from deepnncar.sim.thermal import quantise_reading

TICK_WRAP = 1 << 32


def monotonic_tick_us() -> int:
    """The world's clock for tachometer ticks: system monotonic µs, wrapped like pigpio's 32-bit tick."""
    return (time.monotonic_ns() // 1000) % TICK_WRAP


class SimCamera:
    def __init__(self, bus: Bus, read_timeout_s: float = 1.0) -> None:
        self._frames = bus.subscriber("world.camera")
        self._timeout_ms = int(read_timeout_s * 1000)
        self.last_capture_s: float = 0.0

    def read(self) -> tuple[bool, np.ndarray | None]:
        msg = self._frames.recv_latest(self._timeout_ms)
        if msg is None:
            return False, None
        self.last_capture_s = msg.t_capture
        return True, msg.image

    def release(self) -> None:
        """The Bus owns the socket; nothing else to free."""


class SimTachometer:
    """Pulses arrive from the world; a thread with its own Bus (zmq sockets are not thread-safe) calls back."""

    def __init__(self, runtime_dir: object, owner: str) -> None:
        self._runtime_dir = runtime_dir
        self._owner = owner
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, on_pulse: PulseCallback) -> None:
        self._thread = threading.Thread(target=self._run, args=(on_pulse,), name="sim-tacho", daemon=True)
        self._thread.start()

    def _run(self, on_pulse: PulseCallback) -> None:
        bus = Bus(self._runtime_dir, f"{self._owner}.tacho")  # type: ignore[arg-type]
        pulses = bus.subscriber("world.tacho")
        try:
            while not self._stop.is_set():
                msg = pulses.recv(100)
                if msg is None:
                    continue
                for tick in msg.ticks:
                    on_pulse(int(tick))
        finally:
            bus.close()

    def tick_us(self) -> int:
        return monotonic_tick_us()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)


class SimPwm:
    def __init__(self, bus: Bus, neutral_steering: float, neutral_throttle: float) -> None:
        self._out = bus.pusher("world.pwm")
        self._neutral = (neutral_steering, neutral_throttle)

    def set_duty(self, steering_duty: float, throttle_duty: float) -> None:
        self._out.send(Pwm(steering_duty=steering_duty, throttle_duty=throttle_duty, t=time.monotonic()))

    def neutral(self) -> None:
        self.set_duty(*self._neutral)

    def close(self) -> None:
        self.neutral()


class SimThermometer:
    """The Pi's temperature from the world's RC thermal model (published with the ground truth), read in steps of
    step_c like the real Pi's sensor (docs/resource-manager.md)."""

    def __init__(self, bus: Bus, step_c: float = 0.0) -> None:
        self._truth = bus.subscriber("world.truth")
        self._step_c = step_c
        self._last: float | None = None

    def read_celsius(self) -> float | None:
        msg = self._truth.recv_latest(0)
        if msg is not None:
            self._last = quantise_reading(msg.temperature_c, self._step_c)
        return self._last
