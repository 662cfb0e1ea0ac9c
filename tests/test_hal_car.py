"""The car's drivers against a protocol-level pigpiod stand-in (the real pigpio client), a written video file and
temp files. Asserts the exact commands sent to the daemon."""

from __future__ import annotations

import logging
import math
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pigpio
import pytest
from pigpio_standin import (
    BR1,
    FG,
    HP,
    MODES,
    NB,
    NC,
    NOIB,
    PI_NO_SCRIPT_ROOM,
    PI_NOT_PERMITTED,
    PROC,
    PROCR,
    PROCU,
    PigpioStandin,
    PwmChange,
    parse_script,
)  # fmt: skip

from deepnncar.config import OptoParams
from deepnncar.errors import UserError
from deepnncar.hal.car import factory
from deepnncar.hal.car.camera import VideoCaptureCamera
from deepnncar.hal.car.params import CarHalParams
from deepnncar.hal.car.pigpio_link import connect_pigpio
from deepnncar.hal.car.pwm import (
    FAILSAFE_MAGIC,
    PigpioPwm,
    duty_percent_to_hpwm,
    failsafe_script,
    neutral_once,
    remove_stale_failsafes,
)  # fmt: skip
from deepnncar.hal.car.tachometer import PigpioTachometer
from deepnncar.hal.car.thermometer import SysfsThermometer, parse_vcgencmd
from deepnncar.speed import SpeedEstimator, estimator_from

NEUTRAL = 150_000
WRAP = 1 << 32
ONE_MPS_US = round(math.pi * 0.080 * 1e6)  # 251327 µs between pulses at 1 m/s

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def standin() -> Iterator[PigpioStandin]:
    with PigpioStandin() as server:
        yield server


@pytest.fixture
def params(standin: PigpioStandin) -> CarHalParams:
    return CarHalParams(pigpio_host="127.0.0.1", pigpio_port=standin.port, esc_arm_s=0.0)


@pytest.fixture
def pi(standin: PigpioStandin) -> Iterator[pigpio.pi]:
    link = connect_pigpio("127.0.0.1", standin.port)
    yield link
    link.stop()  # before the stand-in closes (see pigpio_standin's docstring)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ---- params --------------------------------------------------------------------------------------------------------


def test_params_defaults_are_the_cars_wiring(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PIGPIO_ADDR", raising=False)
    monkeypatch.delenv("PIGPIO_PORT", raising=False)
    p = CarHalParams()
    assert (p.pigpio_host, p.pigpio_port) == ("localhost", 8888)
    assert (p.throttle_pin, p.steering_pin, p.pwm_frequency_hz) == (18, 19, 100)
    assert (p.steering_neutral_duty, p.throttle_neutral_duty) == (15.0, 15.0)
    assert p.tacho_pin == 21
    assert (p.camera_width, p.camera_height, p.camera_fps) == (320, 240, 30.0)
    assert p.thermal_zone == "/sys/class/thermal/thermal_zone0/temp"


def test_params_take_pigpio_address_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PIGPIO_ADDR", "car.local")
    monkeypatch.setenv("PIGPIO_PORT", "7777")
    p = CarHalParams()
    assert (p.pigpio_host, p.pigpio_port) == ("car.local", 7777)
    assert CarHalParams(pigpio_port=9999).pigpio_port == 9999  # config beats the environment


@pytest.mark.parametrize(
    "bad",
    [{"throttle_pin": 13}, {"steering_pin": 17}, {"steering_neutral_duty": 25.0}, {"no_such_key": 1}],
)
def test_params_reject_bad_values(bad: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        CarHalParams(**bad)


# ---- pigpiod not running -------------------------------------------------------------------------------------------


def test_pigpiod_not_running_is_one_line_user_error() -> None:
    port = free_port()
    with pytest.raises(UserError) as info:
        connect_pigpio("127.0.0.1", port)
    message = str(info.value)
    assert message == f"pigpiod at 127.0.0.1:{port}: not running; start it with: sudo pigpiod"
    assert "\n" not in message


def test_factory_reports_missing_pigpiod_for_pwm_and_tachometer() -> None:
    p = CarHalParams(pigpio_host="127.0.0.1", pigpio_port=free_port(), esc_arm_s=0.0)
    for opener in (factory.open_pwm, factory.open_tachometer):
        with pytest.raises(UserError, match="sudo pigpiod"):
            opener(p)


# ---- PWM -----------------------------------------------------------------------------------------------------------


def test_duty_percent_rounds_to_hardware_pwm_millionths() -> None:
    assert duty_percent_to_hpwm(15.0) == 150_000
    assert duty_percent_to_hpwm(15.6) == 156_000
    assert duty_percent_to_hpwm(15.58 + 0.001 + 0.001 + 0.001) == 155_830  # three RL steps; int() gives 155829
    assert duty_percent_to_hpwm(10.008) == 100_080  # int() would give 100079
    assert duty_percent_to_hpwm(15.581) == 155_810  # the paper's 0.001 % step survives
    assert duty_percent_to_hpwm(150.0) == 1_000_000


def test_open_arms_the_esc_by_holding_neutral(pi: pigpio.pi, standin: PigpioStandin) -> None:
    held: list[tuple[float, list[tuple[int, int, int]]]] = []
    p = CarHalParams(pigpio_host="127.0.0.1", pigpio_port=standin.port, esc_arm_s=1.5)
    pwm = PigpioPwm(pi, p, owns_pi=False, sleep=lambda s: held.append((s, standin.hardware_pwm_calls())))
    # Exactly one hold, of esc_arm_s, with both outputs already at neutral and nothing else sent.
    assert held == [(1.5, [(18, 100, NEUTRAL), (19, 100, NEUTRAL)])]
    pwm.set_duty(15.0, 15.6)
    assert standin.hardware_pwm_calls()[2:] == [(18, 100, 156_000), (19, 100, 150_000)]
    pwm.close()


def test_set_duty_sends_exact_hardware_pwm_commands(pi: pigpio.pi, standin: PigpioStandin) -> None:
    p = CarHalParams(pigpio_host="127.0.0.1", pigpio_port=standin.port, esc_arm_s=0.0)
    pwm = PigpioPwm(pi, p, owns_pi=False)
    standin.clear_commands()
    pwm.set_duty(10.0, 15.58)
    pwm.set_duty(20.0, 15.7)
    pwm.set_duty(15.6, 15.625)
    assert standin.hardware_pwm_calls() == [
        (18, 100, 155_800), (19, 100, 100_000),
        (18, 100, 157_000), (19, 100, 200_000),
        (18, 100, 156_250), (19, 100, 156_000),
    ]  # fmt: skip
    hp = standin.commands(HP)
    assert all(c.p3 == 4 and len(c.ext) == 4 for c in hp)  # hardware_PWM's 4-byte duty extension
    assert standin.pwm == {18: (100, 156_250), 19: (100, 156_000)}
    pwm.close()


def test_out_of_range_and_non_finite_duties_are_made_safe(pi: pigpio.pi, standin: PigpioStandin) -> None:
    pwm = PigpioPwm(pi, CarHalParams(pigpio_host="127.0.0.1", pigpio_port=standin.port, esc_arm_s=0.0), owns_pi=False)
    standin.clear_commands()
    pwm.set_duty(35.0, 19.0)
    pwm.set_duty(-1.0, 10.0)
    pwm.set_duty(math.nan, math.inf)
    assert standin.hardware_pwm_calls() == [
        (18, 100, 157_000), (19, 100, 200_000),
        (18, 100, 150_000), (19, 100, 100_000),
        (18, 100, NEUTRAL), (19, 100, NEUTRAL),
    ]  # fmt: skip
    pwm.close()


def test_close_goes_neutral_then_stops_pwm_and_releases_the_pi(standin: PigpioStandin, params: CarHalParams) -> None:
    pwm = factory.open_pwm(params)
    pwm.set_duty(18.0, 15.65)
    pwm.close()
    pwm.close()  # idempotent
    assert standin.hardware_pwm_calls()[-4:] == [(18, 100, NEUTRAL), (19, 100, NEUTRAL), (18, 0, 0), (19, 0, 0)]
    assert standin.wait_for(lambda cmds: any(c.cmd == NC for c in cmds))  # pi.stop() closed its notifications
    with pytest.raises(RuntimeError):
        pwm.set_duty(15.0, 15.0)


def test_neutral_after_sigterm_of_the_owning_process(standin: PigpioStandin, tmp_path: Path) -> None:
    script = textwrap.dedent(
        f"""
        import time
        from deepnncar.hal.car import factory
        from deepnncar.hal.car.params import CarHalParams
        from deepnncar.hal.car.pwm import install_neutral_on_exit

        pwm = factory.open_pwm(CarHalParams(pigpio_host="127.0.0.1", pigpio_port={standin.port}, esc_arm_s=0.0))
        install_neutral_on_exit(pwm)
        pwm.set_duty(17.0, 15.65)
        print("ready", flush=True)
        while True:
            time.sleep(0.05)
            pwm.set_duty(17.0, 15.65)
        """
    )
    child = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path
    )
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "ready", child.stderr.read() if child.stderr else ""
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=20) == 128 + signal.SIGTERM
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    calls = standin.hardware_pwm_calls()
    assert (18, 100, 156_500) in calls and (19, 100, 170_000) in calls
    assert calls[-4:] == [(18, 100, NEUTRAL), (19, 100, NEUTRAL), (18, 0, 0), (19, 0, 0)]
    assert standin.pwm == {18: (0, 0), 19: (0, 0)}


def test_hardware_pwm_refused_is_a_user_error(pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams) -> None:
    standin.fail_command(HP, PI_NOT_PERMITTED, p1=18)
    with pytest.raises(UserError, match=r"^pigpiod at 127\.0\.0\.1:\d+: hardware_PWM on GPIO18/GPIO19 refused"):
        PigpioPwm(pi, params, owns_pi=False)


# ---- fail-safe inside pigpiod --------------------------------------------------------------------------------------

FAILSAFE_S = 0.2  # actuation.watchdog_s, what the GPIO actor passes
NEUTRAL_WITHIN_S = 0.25  # issue 15: neutral throttle this long after the fault


def script_neutrals(standin: PigpioStandin, since: float = 0.0) -> list[PwmChange]:
    """Neutral throttle (GPIO18) set by a stored script, from `since` on."""
    return [
        c for c in standin.pwm_changes(18, since) if c.source.startswith("script") and c.duty == NEUTRAL
    ]  # fmt: skip


def wait_until(predicate: object, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():  # type: ignore[operator]
            return True
        time.sleep(0.01)
    return False


def test_failsafe_script_is_pigpio_script_language_the_standin_interprets(params: CarHalParams) -> None:
    text = failsafe_script(params, FAILSAFE_S).decode()
    program = parse_script(text)
    assert program is not None, text
    ops = [op for op, _ in program]
    # throttle neutral before steering centre, both with hardware PWM at the car's frequency
    hp = [[v for _, v in operands] for op, operands in program if op == "hp"]
    assert hp == [[18, 100, NEUTRAL], [19, 100, NEUTRAL]]
    assert ("mils", [("c", 5)]) in program and ("cmp", [("c", 200_000)]) in program  # 200 ms on the µs tick
    assert {"tag", "ld", "lda", "sta", "cmp", "sub", "tick", "jz", "jm", "jmp", "mils", "hp"} >= set(ops)
    assert parse_script("tag 1 w 22 1 jmp 1") is None  # outside the subset: PROC refuses it


def test_unsupported_script_is_refused(pi: pigpio.pi, standin: PigpioStandin) -> None:
    with pytest.raises(pigpio.error):
        pi.store_script(b"tag 1 w 22 1 mils 100 jmp 1")
    assert standin.scripts() == {}


def test_failsafe_is_stored_and_run_with_the_marker(
    pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams
) -> None:
    pwm = PigpioPwm(pi, params, owns_pi=False, failsafe_timeout_s=FAILSAFE_S)
    assert pwm.failsafe is not None
    scripts = standin.scripts()
    assert list(scripts) == [pwm.failsafe.script_id]
    status, pars = scripts[pwm.failsafe.script_id]
    assert status == pigpio.PI_SCRIPT_RUNNING and pars[9] == FAILSAFE_MAGIC
    assert pi.script_status(pwm.failsafe.script_id) == (pigpio.PI_SCRIPT_RUNNING, tuple(pars))  # PROCP's data
    pwm.set_duty(17.0, 15.6)
    pwm.set_duty(16.0, 15.6)
    # every write bumps p0 first (PROCU), then sets the duty
    cmds = [c.cmd for c in standin.commands() if c.cmd in (PROCU, HP)]
    assert cmds[-6:] == [PROCU, HP, HP, PROCU, HP, HP]
    assert standin.scripts()[pwm.failsafe.script_id][1][0] == 2
    pwm.close()


def test_fed_failsafe_never_trips(pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams) -> None:
    # a long timeout, so a loaded test machine cannot starve the feeding loop into a trip
    pwm = PigpioPwm(pi, params, owns_pi=False, failsafe_timeout_s=1.0)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.6:
        pwm.set_duty(17.0, 15.6)
        time.sleep(0.03)
    assert script_neutrals(standin) == []
    assert standin.pwm[18] == (100, 156_000)
    pwm.close()


def test_failsafe_trips_when_the_heartbeat_stops_and_rearms(
    pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams
) -> None:
    pwm = PigpioPwm(pi, params, owns_pi=False, failsafe_timeout_s=FAILSAFE_S)
    pwm.set_duty(18.0, 15.65)
    t_last = time.monotonic()
    assert wait_until(lambda: script_neutrals(standin)), standin.pwm_log[-4:]
    trip = script_neutrals(standin)[0]
    assert trip.t - t_last >= FAILSAFE_S  # not before 200 ms of silence
    assert standin.pwm == {18: (100, NEUTRAL), 19: (100, NEUTRAL)}  # and steering centred too
    steering = [c for c in standin.pwm_changes(19, t_last) if c.source.startswith("script")]
    assert steering and steering[0].t >= trip.t  # throttle first
    time.sleep(0.1)
    assert len(script_neutrals(standin)) == 1  # neutral once, not a stream of writes
    # a new heartbeat re-arms it: driving again, then a second trip after the next silence
    t_back = time.monotonic()
    pwm.set_duty(18.0, 15.65)
    assert standin.pwm[18] == (100, 156_500)
    assert wait_until(lambda: script_neutrals(standin, t_back))
    pwm.close()


def test_close_stops_and_deletes_the_failsafe(standin: PigpioStandin, params: CarHalParams) -> None:
    pwm = factory.open_pwm(params, failsafe_timeout_s=FAILSAFE_S)
    pwm.set_duty(18.0, 15.65)
    pwm.close()
    assert standin.scripts() == {}
    assert standin.hardware_pwm_calls()[-4:] == [(18, 100, NEUTRAL), (19, 100, NEUTRAL), (18, 0, 0), (19, 0, 0)]
    time.sleep(FAILSAFE_S + 0.1)
    assert script_neutrals(standin) == []  # a deleted script does not wake up


def test_new_owner_removes_the_script_a_killed_one_left(standin: PigpioStandin, params: CarHalParams) -> None:
    other = connect_pigpio("127.0.0.1", standin.port)
    try:
        foreign = other.store_script(b"tag 1 mils 1000 jmp 1")  # somebody else's script: left alone
        other.run_script(foreign, [7])
        first = factory.open_pwm(params, failsafe_timeout_s=FAILSAFE_S)
        assert first.failsafe is not None
        stale = first.failsafe.script_id
        first._pi.stop()  # dies without close(): its script keeps running in the daemon
        second = factory.open_pwm(params, failsafe_timeout_s=FAILSAFE_S)
        assert second.failsafe is not None
        assert set(standin.scripts()) == {foreign, second.failsafe.script_id}
        assert stale not in standin.scripts() or stale == second.failsafe.script_id
        assert remove_stale_failsafes(other) == [second.failsafe.script_id]
        second.close()
    finally:
        other.stop()


def test_failsafe_that_cannot_start_is_a_user_error(
    pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams
) -> None:
    standin.fail_command(PROC, PI_NO_SCRIPT_ROOM)
    with pytest.raises(UserError, match=r"^pigpiod at 127\.0\.0\.1:\d+: could not start the fail-safe script"):
        PigpioPwm(pi, params, owns_pi=False, failsafe_timeout_s=FAILSAFE_S)
    assert not standin.commands(PROCR)


def test_neutral_once_sets_neutral_over_its_own_connection(standin: PigpioStandin, params: CarHalParams) -> None:
    pwm = factory.open_pwm(params)
    pwm.set_duty(18.0, 15.65)
    neutral_once(params)
    assert standin.pwm == {18: (100, NEUTRAL), 19: (100, NEUTRAL)}
    last = standin.pwm_log[-2:]
    assert [c.gpio for c in last] == [18, 19] and last[0].source != standin.pwm_log[0].source
    pwm.close()


OWNER_SCRIPT = """
import time
from deepnncar.hal.car import factory
from deepnncar.hal.car.params import CarHalParams
from deepnncar.hal.car.pwm import install_neutral_on_exit

pwm = factory.open_pwm(
    CarHalParams(pigpio_host="127.0.0.1", pigpio_port={port}, esc_arm_s=0.0), failsafe_timeout_s={timeout}
)
install_neutral_on_exit(pwm)
pwm.set_duty(17.0, 15.65)
print("ready", flush=True)
while True:
    time.sleep(0.03)
    pwm.set_duty(17.0, 15.65)
"""


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP])
def test_failsafe_neutral_after_the_owner_is_killed_or_stopped(
    standin: PigpioStandin, tmp_path: Path, sig: signal.Signals
) -> None:
    """No Python process left to act (SIGKILL), or one that cannot run (SIGSTOP): the script in the daemon sets
    neutral throttle within 250 ms of the fault."""
    code = OWNER_SCRIPT.format(port=standin.port, timeout=FAILSAFE_S)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        time.sleep(0.3)  # driving, fed
        assert script_neutrals(standin) == [] and standin.pwm[18] == (100, 156_500)
        t_fault = time.monotonic()
        os.kill(child.pid, sig)
        assert wait_until(lambda: script_neutrals(standin, t_fault))
        assert script_neutrals(standin, t_fault)[0].t - t_fault <= NEUTRAL_WITHIN_S
        assert standin.pwm == {18: (100, NEUTRAL), 19: (100, NEUTRAL)}
        if sig == signal.SIGSTOP:  # it wakes up: drives again, and the script is armed for the next fault
            t_cont = time.monotonic()
            os.kill(child.pid, signal.SIGCONT)
            assert wait_until(lambda: standin.pwm[18] == (100, 156_500))
            t_again = time.monotonic()
            os.kill(child.pid, signal.SIGSTOP)
            assert wait_until(lambda: script_neutrals(standin, t_again))
            assert len(script_neutrals(standin, t_cont)) == 1
            os.kill(child.pid, signal.SIGCONT)
    finally:
        child.kill()
        child.wait()


# ---- tachometer ----------------------------------------------------------------------------------------------------


class PulseSink:
    """Feeds a SpeedEstimator from the tachometer's callback thread and lets the test wait for n pulses."""

    def __init__(self, estimator: SpeedEstimator) -> None:
        self.estimator = estimator
        self.ticks: list[int] = []
        self._cond = threading.Condition()

    def __call__(self, tick: int) -> None:
        self.estimator.on_pulse(tick)
        with self._cond:
            self.ticks.append(tick)
            self._cond.notify_all()

    def wait(self, n: int) -> list[int]:
        with self._cond:
            assert self._cond.wait_for(lambda: len(self.ticks) >= n, timeout=5.0), self.ticks
            return list(self.ticks)


def estimator_for(_p: CarHalParams) -> SpeedEstimator:
    return estimator_from(OptoParams())


def test_tachometer_setup_commands(standin: PigpioStandin, params: CarHalParams) -> None:
    tacho = factory.open_tachometer(params)
    tacho.start(PulseSink(estimator_for(params)))
    cmds = [(c.cmd, c.p1, c.p2) for c in standin.commands() if c.cmd not in (BR1, NOIB)]
    assert cmds == [(MODES, 21, pigpio.INPUT), (FG, 21, 100), (NB, 0, 1 << 21)]
    assert standin.notify_bits() == 1 << 21
    tacho.stop()
    assert standin.wait_for(lambda cmds: any(c.cmd == NC for c in cmds))
    after = [(c.cmd, c.p1, c.p2) for c in standin.commands()][len(cmds) + 2 :]
    assert after[:2] == [(NB, 0, 0), (FG, 21, 0)]  # callback cancelled, glitch filter cleared
    assert standin.notify_bits() == 0
    assert standin.emit_edge(21, 1, 5_000_000) == 0  # nobody listens any more


def test_injected_edges_give_the_estimators_speed(pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams) -> None:
    tacho = PigpioTachometer(pi, params, owns_pi=False)
    sink = PulseSink(estimator_for(params))
    tacho.start(sink)
    t0 = 2_000_000
    standin.emit_edge(21, 1, t0)
    standin.emit_edge(21, 0, t0 + 100_000)  # falling edges are not pulses
    standin.emit_watchdog(21, t0 + 150_000)  # nor are watchdog reports (level 2)
    standin.emit_edge(21, 1, t0 + ONE_MPS_US)
    standin.emit_edge(21, 0, t0 + ONE_MPS_US + 100_000)
    standin.emit_edge(21, 1, t0 + 3 * ONE_MPS_US)  # slowed to 0.5 m/s
    assert sink.wait(3) == [t0, t0 + ONE_MPS_US, t0 + 3 * ONE_MPS_US]
    standin.set_tick(t0 + 3 * ONE_MPS_US + 1000)
    assert tacho.tick_us() == t0 + 3 * ONE_MPS_US + 1000
    assert sink.estimator.speed_mps(tacho.tick_us()) == pytest.approx(0.5, rel=1e-4)
    tacho.stop()


def test_edges_across_the_tick_wrap(pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams) -> None:
    tacho = PigpioTachometer(pi, params, owns_pi=False)
    sink = PulseSink(estimator_for(params))
    tacho.start(sink)
    first = WRAP - 125_000
    standin.emit_edge(21, 1, first)
    standin.emit_edge(21, 0, WRAP - 1)
    standin.emit_edge(21, 1, (first + ONE_MPS_US) % WRAP)
    ticks = sink.wait(2)
    assert ticks[1] < ticks[0]
    assert sink.estimator.speed_mps(tacho.tick_us()) == pytest.approx(1.0, rel=1e-4)
    tacho.stop()


def test_speed_reads_zero_after_the_timeout(pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams) -> None:
    tacho = PigpioTachometer(pi, params, owns_pi=False)
    sink = PulseSink(estimator_for(params))
    tacho.start(sink)
    standin.emit_edge(21, 1, 10_000_000)
    standin.emit_edge(21, 0, 10_100_000)
    standin.emit_edge(21, 1, 10_250_000)
    sink.wait(2)
    standin.set_tick(10_250_000 + 999_000)
    assert sink.estimator.speed_mps(tacho.tick_us()) > 0.0
    standin.set_tick(10_250_000 + 1_000_001)
    assert sink.estimator.speed_mps(tacho.tick_us()) == 0.0
    tacho.stop()


def test_a_failing_pulse_handler_does_not_kill_the_callback_thread(
    pi: pigpio.pi, standin: PigpioStandin, params: CarHalParams
) -> None:
    tacho = PigpioTachometer(pi, params, owns_pi=False)
    sink = PulseSink(estimator_for(params))
    calls = {"n": 0}

    def flaky(tick: int) -> None:
        calls["n"] += 1
        if calls["n"] == 1:
            raise ValueError("boom")
        sink(tick)

    tacho.start(flaky)
    standin.emit_edge(21, 1, 1_000_000)
    standin.emit_edge(21, 0, 1_100_000)
    standin.emit_edge(21, 1, 1_300_000)
    assert sink.wait(1) == [1_300_000]
    tacho.stop()


# ---- camera --------------------------------------------------------------------------------------------------------


def write_video(path: Path, colours: list[tuple[int, int, int]], size: tuple[int, int], fps: float) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert writer.isOpened()
    for colour in colours:
        frame = np.zeros((size[1], size[0], 3), np.uint8)
        frame[:] = colour
        writer.write(frame)
    writer.release()


COLOURS = [(200, 30, 30), (30, 200, 30), (30, 30, 200), (120, 120, 120)]


@pytest.mark.parametrize("size", [(320, 240), (640, 480), (160, 120)])
def test_video_file_reads_back_as_320x240_bgr(tmp_path: Path, size: tuple[int, int]) -> None:
    path = tmp_path / "clip.avi"
    write_video(path, COLOURS, size, fps=30.0)
    camera = VideoCaptureCamera(str(path), 320, 240, 30, pace=False)
    for colour in COLOURS:
        ok, frame = camera.read()
        assert ok and frame is not None
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
        assert np.abs(frame.reshape(-1, 3).mean(axis=0) - np.array(colour)).max() < 12
    assert camera.read() == (False, None)
    camera.release()


def test_video_file_is_paced_at_its_own_frame_rate(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    write_video(path, COLOURS, (320, 240), fps=10.0)
    now = [100.0]
    sleeps: list[float] = []

    def sleep(s: float) -> None:
        sleeps.append(s)
        now[0] += s

    camera = VideoCaptureCamera(str(path), 320, 240, 30, clock=lambda: now[0], sleep=sleep)
    assert camera.fps == pytest.approx(10.0)
    for _ in COLOURS:
        assert camera.read()[0]
    assert sleeps == pytest.approx([0.1, 0.1, 0.1])
    now[0] += 5.0  # a stall: no burst of catch-up frames afterwards
    assert camera.read() == (False, None)
    assert len(sleeps) == 3
    camera.release()


def test_factory_opens_a_recording(tmp_path: Path) -> None:
    path = tmp_path / "run.avi"
    write_video(path, COLOURS[:1], (320, 240), fps=30.0)
    camera = factory.open_camera(CarHalParams(camera_source=str(path)))
    ok, frame = camera.read()
    assert ok and frame is not None and frame.shape == (240, 320, 3)
    camera.release()


@pytest.mark.parametrize("source", ["/dev/video97", "missing.avi", 97])
def test_missing_camera_is_a_user_error(source: int | str, tmp_path: Path) -> None:
    if source == "missing.avi":
        source = str(tmp_path / "missing.avi")
    with pytest.raises(UserError, match=rf"^camera {source}: cannot open"):
        VideoCaptureCamera(source)


def test_undecodable_file_is_a_user_error(tmp_path: Path) -> None:
    path = tmp_path / "notes.avi"
    path.write_text("not a video")
    with pytest.raises(UserError, match="cannot open"):
        VideoCaptureCamera(str(path))


# ---- thermometer ---------------------------------------------------------------------------------------------------


def test_thermometer_reads_milli_celsius(tmp_path: Path) -> None:
    zone = tmp_path / "temp"
    zone.write_text("48312\n")
    thermometer = SysfsThermometer(zone, use_vcgencmd=True)
    assert thermometer.read_celsius() == pytest.approx(48.312)
    assert thermometer.source == str(zone)
    zone.write_text("71000\n")
    assert thermometer.read_celsius() == pytest.approx(71.0)
    zone.write_text("garbage")
    assert thermometer.read_celsius() is None


def test_missing_sensor_is_none_and_one_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    missing = tmp_path / "no_zone" / "temp"
    assert SysfsThermometer(missing, use_vcgencmd=False).read_celsius() is None
    log = logging.getLogger("test.thermo")
    with caplog.at_level(logging.WARNING, logger="test.thermo"):
        assert factory.open_thermometer(CarHalParams(thermal_zone=str(missing), use_vcgencmd=False), log) is None
    assert len(caplog.records) == 1
    assert str(missing) in caplog.records[0].getMessage()


def test_vcgencmd_only_when_sysfs_is_missing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake = tmp_path / "bin" / "vcgencmd"
    fake.parent.mkdir()
    fake.write_text('#!/bin/sh\necho "temp=51.5\'C"\n')
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake.parent}{os.pathsep}{os.environ.get('PATH', '')}")
    missing = tmp_path / "temp"
    via_vcgencmd = SysfsThermometer(missing, use_vcgencmd=True)
    assert via_vcgencmd.source == "vcgencmd"
    assert via_vcgencmd.read_celsius() == pytest.approx(51.5)
    missing.write_text("40000")
    assert SysfsThermometer(missing, use_vcgencmd=True).read_celsius() == pytest.approx(40.0)
    assert parse_vcgencmd("temp=-3.0'C") == -3.0
    assert parse_vcgencmd("error") is None
