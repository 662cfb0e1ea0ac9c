"""The car's two PWM outputs (steering servo, throttle ESC) on pigpio hardware PWM.

Hardware PWM, not pigpio's software (DMA) PWM: at 100 Hz the DMA PWM has only 0.05 % duty resolution, too coarse
for the paper's 0.001 % speed steps; hardware PWM takes the duty in millionths (ANCHORS 'PWM').

pigpiod keeps generating the last duty after our process dies, so the process that owns the outputs must go neutral
on every way out. `install_neutral_on_exit` does that for normal exit, uncaught exceptions, Ctrl-C and SIGTERM
(not SIGKILL: nothing can).
"""

from __future__ import annotations

import atexit
import logging
import math
import signal
import threading
import time
from collections.abc import Callable
from types import FrameType

import pigpio

from deepnncar.errors import UserError
from deepnncar.hal.car.params import CarHalParams
from deepnncar.hal.car.pigpio_link import release_pigpio

_log = logging.getLogger(__name__)

HPWM_DUTY_FULL = 1_000_000
"""hardware_PWM's duty scale: 1e6 = 100 %."""


def duty_percent_to_hpwm(duty_percent: float) -> int:
    """Duty % to hardware_PWM's millionths, rounded: truncating would turn 15.58 + 3 × 0.001 into 155829."""
    return min(HPWM_DUTY_FULL, max(0, round(duty_percent * 10_000)))


def _clamp(value: float, lo: float, hi: float, fallback: float) -> float:
    if not math.isfinite(value):
        return fallback
    return min(hi, max(lo, value))


class PigpioPwm:
    """`PwmOutputs` over pigpio hardware PWM. Construction arms the ESC by holding neutral for `esc_arm_s`.

    Duties outside [steering_duty_min, steering_duty_max] / [throttle_duty_min, throttle_duty_max] are clamped and a
    non-finite duty becomes neutral: the driver is the last line of defence, whatever the caller sends.
    Writes are serialised by a lock (the GPIO actor's loop and its watchdog may both write).
    """

    def __init__(
        self,
        pi: pigpio.pi,
        params: CarHalParams,
        *,
        owns_pi: bool = True,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self._pi = pi
        self._p = params
        self._owns_pi = owns_pi
        self._lock = threading.RLock()
        self._closed = False
        try:
            self.neutral()
        except pigpio.error as err:
            raise UserError(
                f"pigpiod at {params.pigpio_host}:{params.pigpio_port}",
                f"hardware_PWM on GPIO{params.throttle_pin}/GPIO{params.steering_pin} refused: {err}",
            ) from err
        # ESCs arm only after seeing neutral for a while; commands before that are ignored or mis-calibrate.
        sleep(params.esc_arm_s)

    @property
    def closed(self) -> bool:
        return self._closed

    def set_duty(self, steering_duty: float, throttle_duty: float) -> None:
        p = self._p
        steering = _clamp(steering_duty, p.steering_duty_min, p.steering_duty_max, p.steering_neutral_duty)
        throttle = _clamp(throttle_duty, p.throttle_duty_min, p.throttle_duty_max, p.throttle_neutral_duty)
        self._write(steering, throttle)

    def neutral(self) -> None:
        self._write(self._p.steering_neutral_duty, self._p.throttle_neutral_duty)

    def close(self) -> None:
        """Neutral, then PWM off on both pins, then release the pi (if owned). Idempotent, never raises."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._hpwm(self._p.throttle_pin, self._p.throttle_neutral_duty)
                self._hpwm(self._p.steering_pin, self._p.steering_neutral_duty)
                for pin in (self._p.throttle_pin, self._p.steering_pin):
                    self._pi.hardware_PWM(pin, 0, 0)
            except (OSError, AttributeError, pigpio.error) as err:
                # AttributeError: pigpio's socket is already gone (pi.stop() ran first).
                _log.warning("PWM close: could not go neutral: %s", err)
            if self._owns_pi:
                release_pigpio(self._pi)

    def _write(self, steering_duty: float, throttle_duty: float) -> None:
        with self._lock:
            if self._closed:
                raise RuntimeError("PigpioPwm is closed")
            # Throttle first: when going neutral, stop the motor before anything else.
            self._hpwm(self._p.throttle_pin, throttle_duty)
            self._hpwm(self._p.steering_pin, steering_duty)

    def _hpwm(self, pin: int, duty_percent: float) -> None:
        self._pi.hardware_PWM(pin, self._p.pwm_frequency_hz, duty_percent_to_hpwm(duty_percent))


def install_neutral_on_exit(pwm: PigpioPwm, *, handle_sigterm: bool = True) -> None:
    """Make the owning process leave the outputs neutral on exit. Call once, from the main thread.

    - atexit: `pwm.close()` (registered after pigpio's own atexit `pi.stop`, so it runs first).
    - SIGTERM (if handle_sigterm): raise SystemExit(143) in the main thread. The stack unwinds, releasing pigpio's
      socket lock if the signal landed inside a pigpio call (going neutral inside the handler could deadlock on
      that lock), then atexit goes neutral. Further SIGTERMs during that shutdown are ignored.
    An actor with its own SIGTERM handling passes handle_sigterm=False and calls pwm.close() on its way out;
    the atexit hook stays as a backstop.
    """
    atexit.register(pwm.close)
    if not handle_sigterm:
        return
    exiting = threading.Event()

    def on_sigterm(signum: int, frame: FrameType | None) -> None:
        if exiting.is_set():
            return
        exiting.set()
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, on_sigterm)
