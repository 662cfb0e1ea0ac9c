"""The pure wheel-speed estimator: intervals, debounce, 32-bit tick wrap, zero-speed timeout."""

from __future__ import annotations

import math
import threading

import pigpio
import pytest
from hypothesis import given
from hypothesis import strategies as st

from deepnncar.speed import SpeedEstimator, signed_tick_diff, tick_diff

WHEEL_M = 0.080
PER_PULSE_M = math.pi * WHEEL_M  # 0.2513 m
ONE_MPS_US = round(PER_PULSE_M * 1e6)  # pulse interval at 1 m/s: 251327 µs
WRAP = 1 << 32


def make(debounce_us: int = 5000, timeout_s: float = 1.0, window: int = 1) -> SpeedEstimator:
    return SpeedEstimator(WHEEL_M, 1, debounce_us, timeout_s, window=window)


@given(st.integers(0, WRAP - 1), st.integers(0, WRAP - 1))
def test_tick_diff_is_pigpios(t1: int, t2: int) -> None:
    assert tick_diff(t1, t2) == pigpio.tickDiff(t1, t2)


def test_signed_tick_diff_sees_slightly_earlier_ticks_as_negative() -> None:
    assert signed_tick_diff(1000, 900) == -100
    assert signed_tick_diff(WRAP - 50, 50) == 100


def test_no_speed_before_two_pulses() -> None:
    est = make()
    assert est.speed_mps(0) == 0.0
    assert est.on_pulse(1_000_000)
    assert est.speed_mps(1_000_000) == 0.0


def test_one_interval_gives_distance_over_time() -> None:
    est = make()
    est.on_pulse(1_000_000)
    est.on_pulse(1_000_000 + ONE_MPS_US)
    assert est.speed_mps(1_000_000 + ONE_MPS_US) == pytest.approx(1.0, rel=1e-5)
    assert est.distance_per_pulse_m == pytest.approx(0.2513274, rel=1e-6)


def test_pulses_per_rev_divides_the_distance() -> None:
    est = SpeedEstimator(WHEEL_M, 4, 0, 1.0)
    est.on_pulse(0)
    est.on_pulse(ONE_MPS_US // 4)
    assert est.speed_mps(ONE_MPS_US // 4) == pytest.approx(1.0, rel=1e-4)


def test_pulses_inside_the_debounce_time_are_ignored() -> None:
    est = make(debounce_us=5000)
    est.on_pulse(1_000_000)
    assert not est.on_pulse(1_004_999)  # bounce
    assert not est.on_pulse(1_000_000)  # duplicate tick
    assert est.on_pulse(1_000_000 + 500_000)
    assert est.pulse_count == 2
    assert est.speed_mps(1_500_000) == pytest.approx(PER_PULSE_M / 0.5, rel=1e-6)


def test_zero_debounce_still_ignores_a_zero_interval() -> None:
    est = make(debounce_us=0)
    est.on_pulse(10)
    assert not est.on_pulse(10)
    assert est.speed_mps(10) == 0.0


def test_interval_across_the_tick_wrap() -> None:
    est = make()
    first = WRAP - 125_000
    second = (first + ONE_MPS_US) % WRAP  # 126327, after the wrap
    est.on_pulse(first)
    est.on_pulse(second)
    assert second < first
    assert est.speed_mps(second + 10) == pytest.approx(1.0, rel=1e-4)


def test_speed_is_zero_after_the_timeout() -> None:
    est = make(timeout_s=1.0)
    est.on_pulse(0)
    est.on_pulse(ONE_MPS_US)
    assert est.speed_mps(ONE_MPS_US + 1_000_000) > 0.0
    assert est.speed_mps(ONE_MPS_US + 1_000_001) == 0.0


def test_timeout_across_the_wrap() -> None:
    est = make(timeout_s=1.0)
    est.on_pulse(WRAP - 2 * ONE_MPS_US)
    est.on_pulse(WRAP - ONE_MPS_US)
    assert est.speed_mps(700_000) > 0.0  # 0.95 s since the last pulse
    assert est.speed_mps(800_000) == 0.0  # 1.05 s since the last pulse, counted across the wrap


def test_no_pulse_for_longer_than_the_interval_caps_the_speed() -> None:
    est = make()
    est.on_pulse(0)
    est.on_pulse(250_000)  # ~1 m/s
    # 0.5 s without a pulse: the car has covered less than one pulse distance in 0.5 s.
    assert est.speed_mps(750_000) == pytest.approx(PER_PULSE_M / 0.5, rel=1e-6)
    # Before the next expected pulse the last interval rules.
    assert est.speed_mps(400_000) == pytest.approx(PER_PULSE_M / 0.25, rel=1e-6)


def test_reader_tick_just_before_the_latest_pulse_is_not_a_timeout() -> None:
    # The reader sampled `now`, then the callback thread recorded a pulse with a later tick.
    est = make()
    est.on_pulse(1_000_000)
    est.on_pulse(1_250_000)
    assert est.speed_mps(1_249_990) == pytest.approx(PER_PULSE_M / 0.25, rel=1e-6)


def test_a_stop_gap_reads_its_mean_speed_once_and_is_not_averaged_into_the_window() -> None:
    est = make(timeout_s=1.0, window=4)
    est.on_pulse(0)
    est.on_pulse(250_000)
    est.on_pulse(250_000 + 10_000_000)  # moving again after 10 s stopped
    # the mean speed over the gap, far below the sensor's 0.251 m/s in 1 s
    assert est.speed_mps(250_000 + 10_000_000) == pytest.approx(PER_PULSE_M / 10.0, rel=1e-6)
    est.on_pulse(250_000 + 10_000_000 + 500_000)
    # the 10 s gap is dropped, not averaged with the 0.5 s interval
    assert est.speed_mps(250_000 + 10_500_000) == pytest.approx(PER_PULSE_M / 0.5, rel=1e-6)
    est.on_pulse(250_000 + 10_500_000 + 250_000)
    assert est.speed_mps(250_000 + 10_750_000) == pytest.approx(2 * PER_PULSE_M / 0.75, rel=1e-6)


@pytest.mark.parametrize("speed_mps", [0.13, 0.16, 0.2, 0.24])
def test_steady_driving_below_distance_per_timeout_reads_its_speed_after_each_pulse(speed_mps: float) -> None:
    # one pulse per 0.251 m: below 0.251 m/s every interval is longer than the 1 s timeout
    est = make(timeout_s=1.0)
    interval_us = round(PER_PULSE_M / speed_mps * 1e6)
    ticks = [i * interval_us for i in range(6)]
    for tick in ticks:
        est.on_pulse(tick)
    last = ticks[-1]
    assert est.speed_mps(last) == pytest.approx(speed_mps, rel=1e-3)
    assert est.speed_mps(last + 900_000) == pytest.approx(speed_mps, rel=1e-3)
    assert est.speed_mps(last + 1_000_001) == 0.0  # still 0 after the timeout without a pulse


def test_time_average_of_a_20_hz_reader_at_a_steady_slow_speed() -> None:
    """Sampled like the opto actor (20 Hz), the mean reading is speed x timeout / interval: it reads 0 for the part
    of each interval past the timeout (a one-pulse-per-revolution sensor cannot tell slow from stopped sooner)."""
    speed, timeout_s = 0.2, 1.0
    est = make(timeout_s=timeout_s)
    interval_us = round(PER_PULSE_M / speed * 1e6)
    readings, next_pulse = [], 0
    for k in range(20 * 60):
        now = 5_000_000 + k * 50_000
        while next_pulse <= now:
            est.on_pulse(next_pulse)
            next_pulse += interval_us
        readings.append(est.speed_mps(now))
    expected = speed * timeout_s / (interval_us / 1e6)
    assert sum(readings) / len(readings) == pytest.approx(expected, rel=0.05)


def test_a_timed_out_speed_does_not_come_back_after_half_a_wrap() -> None:
    est = make(timeout_s=1.0)
    est.on_pulse(0)
    est.on_pulse(250_000)
    assert est.speed_mps(2_000_000) == 0.0
    # ~71.6 min later the unsigned tick is "just after" the last pulse again.
    assert est.speed_mps(250_000 + WRAP + 10) == 0.0


def test_window_averages_the_last_intervals() -> None:
    est = make(window=2)
    for tick in (0, 200_000, 500_000, 900_000):
        est.on_pulse(tick)
    # last two intervals: 300 ms and 400 ms
    assert est.speed_mps(900_000) == pytest.approx(2 * PER_PULSE_M / 0.7, rel=1e-6)


def test_reset_forgets_pulses() -> None:
    est = make()
    est.on_pulse(0)
    est.on_pulse(250_000)
    est.reset()
    assert est.speed_mps(250_000) == 0.0


@pytest.mark.parametrize(
    "args",
    [(0.0, 1, 0, 1.0), (0.08, 0, 0, 1.0), (0.08, 1, -1, 1.0), (0.08, 1, 0, 0.0)],
)
def test_bad_arguments_are_rejected(args: tuple[float, int, int, float]) -> None:
    with pytest.raises(ValueError):
        SpeedEstimator(*args)


def test_pulses_from_one_thread_while_another_reads() -> None:
    est = make(debounce_us=0)
    n = 5000
    ticks = [i * 100_000 for i in range(n)]

    def writer() -> None:
        for tick in ticks:
            est.on_pulse(tick)

    thread = threading.Thread(target=writer)
    thread.start()
    readings = [est.speed_mps(ticks[-1]) for _ in range(2000)]
    thread.join()
    assert est.pulse_count == n
    assert all(r >= 0.0 and math.isfinite(r) for r in readings)
    assert est.speed_mps(ticks[-1]) == pytest.approx(PER_PULSE_M / 0.1, rel=1e-6)
