"""The simulated opto-coupler end to end: the world's tachometer pulses through the configured speed estimator,
sampled like the opto actor, at known wheel speeds on both sides of distance_per_pulse / timeout_s (0.251 m/s)."""

from __future__ import annotations

import pytest
from sim_shapes import stadium

from deepnncar.config import OptoParams
from deepnncar.hal.sim.standins import TICK_WRAP
from deepnncar.sim.params import SimParams
from deepnncar.sim.track import Track
from deepnncar.sim.world import World
from deepnncar.speed import estimator_from


def opto_readings(wheel_speed_mps: float, seconds: float) -> tuple[list[float], list[float]]:
    """(readings just after each pulse, all readings) of a 20 Hz reader while the wheel turns at wheel_speed_mps."""
    track = Track.build("stadium", 0.70, 0.05, (8.0, 5.0), stadium(), 0)
    world = World(track, SimParams(), seed=0, t0_us=1_000_000)
    # a known wheel speed: the vehicle's distance per step, without its motor model
    world.vehicle.step = lambda dt: wheel_speed_mps * dt  # type: ignore[method-assign]
    opto = OptoParams()
    estimator = estimator_from(opto)
    after_pulse, every = [], []
    for _ in range(round(seconds * opto.publish_rate_hz)):
        ticks = world.step(1.0 / opto.publish_rate_hz)
        for tick in ticks:
            estimator.on_pulse(int(tick) % TICK_WRAP)
        reading = estimator.speed_mps(world.time_us % TICK_WRAP)
        every.append(reading)
        if ticks and estimator.pulse_count > 2:
            after_pulse.append(reading)
    return after_pulse, every


@pytest.mark.parametrize("wheel_speed_mps", [0.16, 0.2, 0.35, 0.6])
def test_the_sim_opto_reads_the_wheel_speed_after_each_pulse(wheel_speed_mps: float) -> None:
    after_pulse, _ = opto_readings(wheel_speed_mps, 30.0)
    assert len(after_pulse) >= 10
    assert all(r == pytest.approx(wheel_speed_mps, rel=0.01) for r in after_pulse)


@pytest.mark.parametrize("wheel_speed_mps", [0.16, 0.2, 0.35])
def test_the_sim_opto_mean_is_the_speed_less_the_time_past_the_timeout(wheel_speed_mps: float) -> None:
    """Below 0.251 m/s it reads 0 for the part of each pulse interval past opto.timeout_s (1 s), as on the car."""
    opto = OptoParams()
    _, every = opto_readings(wheel_speed_mps, 60.0)
    interval_s = estimator_from(opto).distance_per_pulse_m / wheel_speed_mps
    expected = wheel_speed_mps * min(1.0, opto.timeout_s / interval_s)
    steady = every[round(5 * opto.publish_rate_hz) :]  # after the first pulses
    assert sum(steady) / len(steady) == pytest.approx(expected, rel=0.05)
