"""The IR slot opto-coupler on the wheel: rising edges through pigpio callbacks.

Zero speed: the original code used pigpio's callback watchdog (level 2 = TIMEOUT). We do not use it: the `Tachometer`
protocol carries only pulse ticks, and the simulated tachometer has no watchdog. Instead the opto-coupler actor's
`deepnncar.speed.SpeedEstimator` reads 0 once `tick_us()` is `opto.timeout_s` past the last pulse, the same way
on the car and in the simulator. Watchdog reports (level 2), should another client set one, are ignored.

Debounce is two-stage: pigpiod's glitch filter (`glitch_filter_us`, level must be steady that long; it shifts every
edge by the same amount, so intervals are unchanged) drops chatter at the slot edge, and the estimator's
`opto.debounce_us` drops any pulse too close to the previous one.
"""

from __future__ import annotations

import logging
import threading

import pigpio

from deepnncar.hal.car.params import CarHalParams
from deepnncar.hal.car.pigpio_link import release_pigpio
from deepnncar.hal.interfaces import PulseCallback

_log = logging.getLogger(__name__)


class PigpioTachometer:
    """`Tachometer` on GPIO `tacho_pin`. on_pulse runs on pigpio's notification thread: keep it short."""

    def __init__(self, pi: pigpio.pi, params: CarHalParams, *, owns_pi: bool = True) -> None:
        self._pi = pi
        self._p = params
        self._owns_pi = owns_pi
        self._callback: pigpio._callback | None = None
        self._on_pulse: PulseCallback | None = None
        self._lock = threading.Lock()
        self._stopped = False
        pi.set_mode(params.tacho_pin, pigpio.INPUT)
        if params.glitch_filter_us > 0:
            pi.set_glitch_filter(params.tacho_pin, params.glitch_filter_us)

    def start(self, on_pulse: PulseCallback) -> None:
        with self._lock:
            if self._stopped:
                raise RuntimeError("PigpioTachometer is stopped")
            if self._callback is not None:
                raise RuntimeError("PigpioTachometer already started")
            self._on_pulse = on_pulse
            self._callback = self._pi.callback(self._p.tacho_pin, pigpio.RISING_EDGE, self._edge)

    def _edge(self, _gpio: int, level: int, tick: int) -> None:
        if level != 1 or self._on_pulse is None:
            return
        try:
            self._on_pulse(tick)
        except Exception:
            # An exception here would end pigpio's notification thread and every later pulse with it.
            _log.exception("tachometer pulse handler failed")

    def tick_us(self) -> int:
        return int(self._pi.get_current_tick())

    def stop(self) -> None:
        """Cancel the callback, clear the glitch filter and release the pi (if owned). Idempotent."""
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
            try:
                if self._callback is not None:
                    self._callback.cancel()
                if self._p.glitch_filter_us > 0:
                    self._pi.set_glitch_filter(self._p.tacho_pin, 0)
            except (OSError, AttributeError, pigpio.error) as err:
                _log.warning("tachometer stop: %s", err)
            self._callback = None
            self._on_pulse = None
            if self._owns_pi:
                release_pigpio(self._pi)
