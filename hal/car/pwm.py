"""The car's two PWM outputs (steering servo, throttle ESC) on pigpio hardware PWM.

Hardware PWM, not pigpio's software (DMA) PWM: at 100 Hz the DMA PWM has only 0.05 % duty resolution, too coarse
for the paper's 0.001 % speed steps; hardware PWM takes the duty in millionths (pigpio's hardware_PWM).

pigpiod keeps generating the last duty after our process dies, so the process that owns the outputs must go neutral
on every way out. `install_neutral_on_exit` does that for normal exit, uncaught exceptions, Ctrl-C and SIGTERM.
SIGKILL, a hung interpreter, or the death of the whole stack leave nothing in our processes to act: for those,
`DaemonFailsafe` stores a pigpio script inside pigpiod that watches a heartbeat parameter (bumped with every duty
written) and sets throttle neutral and steering centre itself when the heartbeat stops (docs/reliability.md,
"Fail-safe inside pigpiod"). pigpiod or the Pi dying is the one hole left: the ESC's own signal-loss fail-safe
covers it (docs/car-setup.md).
"""

from __future__ import annotations

import atexit
import contextlib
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
from deepnncar.hal.car.pigpio_link import connect_pigpio, release_pigpio

_log = logging.getLogger(__name__)

HPWM_DUTY_FULL = 1_000_000
"""hardware_PWM's duty scale: 1e6 = 100 %."""

FAILSAFE_MAGIC = 0x444E4E43  # "DNNC" in script parameter p9: marks our fail-safe among pigpiod's scripts
FAILSAFE_POLL_MS = 5  # the script's poll: neutral at most this late after the timeout
MAX_SCRIPTS = 32  # pigpiod's PI_MAX_SCRIPTS: script ids are 0..31
HEARTBEAT_WRAP = 1 << 31  # the script's registers are int32; only equality matters
SCRIPT_READY_S = 2.0  # pigpiod compiles a stored script in its own thread (status INITING until done)


def duty_percent_to_hpwm(duty_percent: float) -> int:
    """Duty % to hardware_PWM's millionths, rounded: truncating would turn 15.58 + 3 × 0.001 into 155829."""
    return min(HPWM_DUTY_FULL, max(0, round(duty_percent * 10_000)))


def _clamp(value: float, lo: float, hi: float, fallback: float) -> float:
    if not math.isfinite(value):
        return fallback
    return min(hi, max(lo, value))


def failsafe_script(params: CarHalParams, timeout_s: float, poll_ms: int = FAILSAFE_POLL_MS) -> bytes:
    """The fail-safe in pigpio's script language (pigs(1), "Scripts"). Every poll_ms: compare heartbeat p0 with the
    last value seen (v0); when it moved, note the time (v1, pigpio's microsecond tick: a command's result lands in
    the accumulator). Once timeout_s have passed since the last move, set throttle neutral, then steering centre,
    once, and wait for the heartbeat to move again (a new GPIO actor) before watching anew. Timing by the tick, not
    by counting polls, so a late wake-up of the script thread does not stretch the timeout."""
    timeout_us = round(timeout_s * 1e6)
    f = params.pwm_frequency_hz
    throttle, steering = (duty_percent_to_hpwm(d) for d in (params.throttle_neutral_duty, params.steering_neutral_duty))
    lines = [
        "ld v0 p0 tick sta v1",
        f"tag 1 mils {poll_ms} lda p0 cmp v0 jz 2",  # watching
        "sta v0 tick sta v1 jmp 1",  # the heartbeat moved: remember it and when
        f"tag 2 tick sub v1 cmp {timeout_us} jm 1",  # unchanged, but for less than the timeout (tick wraps: int32)
        f"hp {params.throttle_pin} {f} {throttle} hp {params.steering_pin} {f} {steering}",  # throttle first
        f"tag 3 mils {poll_ms} lda p0 cmp v0 jz 3",  # tripped: neutral once, then wait for a heartbeat
        "sta v0 tick sta v1 jmp 1",
    ]
    return " ".join(lines).encode()


class DaemonFailsafe:
    """The fail-safe script in pigpiod: stored and started by `start`, fed by `bump`, removed by `close`.

    One per car: `start` first removes any script an earlier (killed) GPIO actor left running, found by the
    FAILSAFE_MAGIC in its parameter p9, so restarts neither leak script slots nor leave two watchers.
    """

    def __init__(self, pi: pigpio.pi, script_id: int) -> None:
        self._pi = pi
        self.script_id = script_id
        self._beat = 0

    @classmethod
    def start(cls, pi: pigpio.pi, params: CarHalParams, timeout_s: float) -> DaemonFailsafe:
        removed = remove_stale_failsafes(pi)
        if removed:
            _log.info("removed %d fail-safe script(s) left by an earlier GPIO actor: %s", len(removed), removed)
        script_id = int(pi.store_script(failsafe_script(params, timeout_s)))
        deadline = time.monotonic() + SCRIPT_READY_S
        while pi.script_status(script_id)[0] == pigpio.PI_SCRIPT_INITING and time.monotonic() < deadline:
            time.sleep(0.005)
        pi.run_script(script_id, [0, 0, 0, 0, 0, 0, 0, 0, 0, FAILSAFE_MAGIC])
        return cls(pi, script_id)

    def bump(self) -> None:
        self._beat = (self._beat + 1) % HEARTBEAT_WRAP
        self._pi.update_script(self.script_id, [self._beat])

    def close(self) -> None:
        """Stop and delete the script (a clean shutdown; the caller has just gone neutral itself)."""
        with contextlib.suppress(pigpio.error, OSError, AttributeError):
            self._pi.stop_script(self.script_id)
        with contextlib.suppress(pigpio.error, OSError, AttributeError):
            self._pi.delete_script(self.script_id)


def remove_stale_failsafes(pi: pigpio.pi) -> list[int]:
    """Stop and delete every fail-safe script of ours in pigpiod (by FAILSAFE_MAGIC in p9); their ids."""
    removed = []
    for script_id in range(MAX_SCRIPTS):
        status, pars = pi.script_status(script_id)
        if status >= 0 and len(pars) == 10 and pars[9] == FAILSAFE_MAGIC:
            with contextlib.suppress(pigpio.error):
                pi.stop_script(script_id)
            with contextlib.suppress(pigpio.error):
                pi.delete_script(script_id)
            removed.append(script_id)
    return removed


class PigpioPwm:
    """`PwmOutputs` over pigpio hardware PWM. Construction arms the ESC by holding neutral for `esc_arm_s`.

    Duties outside [steering_duty_min, steering_duty_max] / [throttle_duty_min, throttle_duty_max] are clamped and a
    non-finite duty becomes neutral: the driver is the last line of defence, whatever the caller sends.
    Writes are serialised by a lock (the GPIO actor's loop and its watchdog may both write).

    With `failsafe_timeout_s`, a `DaemonFailsafe` script is started in pigpiod and every write bumps its heartbeat
    first, so the outputs go neutral failsafe_timeout_s after the last write even when this process is gone.
    """

    def __init__(
        self,
        pi: pigpio.pi,
        params: CarHalParams,
        *,
        owns_pi: bool = True,
        sleep: Callable[[float], None] = time.sleep,
        failsafe_timeout_s: float | None = None,
    ) -> None:
        self._pi = pi
        self._p = params
        self._owns_pi = owns_pi
        self._lock = threading.RLock()
        self._closed = False
        self.failsafe: DaemonFailsafe | None = None
        daemon = f"pigpiod at {params.pigpio_host}:{params.pigpio_port}"
        try:
            self.neutral()
        except pigpio.error as err:
            raise UserError(
                daemon, f"hardware_PWM on GPIO{params.throttle_pin}/GPIO{params.steering_pin} refused: {err}"
            ) from err
        if failsafe_timeout_s is not None:
            try:
                self.failsafe = DaemonFailsafe.start(pi, params, failsafe_timeout_s)
            except pigpio.error as err:  # no fail-safe, no driving: a car that cannot stop itself must not start
                raise UserError(daemon, f"could not start the fail-safe script: {err}") from err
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
                if self.failsafe is not None:  # neutral is set: the watcher can go before the PWM stops
                    self.failsafe.close()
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
            if self.failsafe is not None:
                self.failsafe.bump()  # before the duty: a tripped script never overwrites the duty that follows
            # Throttle first: when going neutral, stop the motor before anything else.
            self._hpwm(self._p.throttle_pin, throttle_duty)
            self._hpwm(self._p.steering_pin, steering_duty)

    def _hpwm(self, pin: int, duty_percent: float) -> None:
        self._pi.hardware_PWM(pin, self._p.pwm_frequency_hz, duty_percent_to_hpwm(duty_percent))


def neutral_once(params: CarHalParams) -> None:
    """Throttle neutral and steering centre over a fresh pigpiod connection, then release it: for the supervisor,
    the moment it reaps a dead GPIO actor (no ESC arming, no fail-safe script: the next GPIO actor does those)."""
    pi = connect_pigpio(params.pigpio_host, params.pigpio_port)
    try:
        for pin, duty in ((params.throttle_pin, params.throttle_neutral_duty),
                          (params.steering_pin, params.steering_neutral_duty)):  # fmt: skip
            pi.hardware_PWM(pin, params.pwm_frequency_hz, duty_percent_to_hpwm(duty))
    finally:
        release_pigpio(pi)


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

    def on_sigterm(signum: int, _frame: FrameType | None) -> None:
        if exiting.is_set():
            return
        exiting.set()
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, on_sigterm)
