"""Lumped RC thermal model of the Pi 3, fitted to the real car's log (docs/resource-manager.md)."""

from __future__ import annotations

import math

import pytest

from deepnncar.sim.thermal import Thermal, ThermalParams, quantise_reading

P = ThermalParams()
IDLE = P.ambient_c + P.r_k_per_w * P.p_idle_w
FULL = P.ambient_c + P.r_k_per_w * P.p_full_w


def test_defaults_are_the_fit_to_the_real_log() -> None:
    # docs/rm/thermal_fit.json: tau 434 s, R 21.7 K/W, T_amb 17.8 °C with P 1.5 / 4 W; 0.538 °C sensor steps
    assert (P.tau_s, P.r_k_per_w, P.ambient_c, P.sensor_step_c) == (434.0, 21.7, 17.8, 0.538)
    # the real car drove at 30-40 % CPU and read 66-73 °C
    assert 65.0 < P.steady_state_c(0.30) < 68.0
    assert 70.0 < P.steady_state_c(0.40) < 73.0


def test_steady_states_idle_and_full_load() -> None:
    assert P.steady_state_c(0.0) == pytest.approx(IDLE)
    assert P.steady_state_c(1.0) == pytest.approx(FULL)
    th = Thermal(P, 30.0)
    for _ in range(6000):
        th.step(1.0, 1.0)
    assert th.temperature_c == pytest.approx(FULL, abs=0.1)
    for _ in range(6000):
        th.step(1.0, 0.0)
    assert th.temperature_c == pytest.approx(IDLE, abs=0.1)


def test_time_constant() -> None:
    th = Thermal(P, IDLE)
    t = 0.0
    while th.temperature_c < IDLE + (FULL - IDLE) * (1 - math.exp(-1.0)):
        th.step(1.0, 1.0)
        t += 1.0
    assert t == pytest.approx(P.tau_s, abs=2.0)


def test_time_scale_accelerates() -> None:
    fast = Thermal(ThermalParams(time_scale=100.0), IDLE)
    fast.step(P.tau_s / 100.0, 1.0)  # one tau of thermal time
    assert fast.temperature_c == pytest.approx(IDLE + (FULL - IDLE) * (1 - math.exp(-1.0)), abs=0.05)


def test_load_is_clamped() -> None:
    th = Thermal(P, IDLE)
    for _ in range(6000):
        th.step(1.0, 5.0)
    assert th.temperature_c == pytest.approx(FULL, abs=0.1)


def test_quantised_reading() -> None:
    assert quantise_reading(66.70, 0.538) == pytest.approx(124 * 0.538)  # 66.712
    assert quantise_reading(66.40, 0.538) == pytest.approx(123 * 0.538)  # 66.174
    assert quantise_reading(66.4321, 0.0) == 66.4321
    readings = {quantise_reading(60.0 + i * 0.01, 0.538) for i in range(300)}
    assert len(readings) == 6  # 3 °C of true temperature show as six readings


def test_simulated_thermometer_reads_in_sensor_steps() -> None:
    """The world publishes the exact model temperature; the simulated thermometer quantises it like the Pi."""
    import time

    from deepnncar.actors.world import truth_message
    from deepnncar.config import load_config
    from deepnncar.hal.sim.standins import SimThermometer
    from deepnncar.messaging.bus import Bus
    from deepnncar.messaging.runtime_dir import create_runtime_dir, remove_runtime_dir
    from deepnncar.paths import tracks_dir
    from deepnncar.sim.track import load_track
    from deepnncar.sim.world import World

    cfg = load_config(None)
    world = World(load_track(tracks_dir() / "track1.yaml"), cfg.sim, seed=0)
    world.thermal.temperature_c = 66.70
    runtime = create_runtime_dir()
    try:
        with Bus(runtime, "world") as wbus, Bus(runtime, "rm") as rbus:
            pub = wbus.publisher("world.truth")
            thermometer = SimThermometer(rbus, cfg.sim.thermal.sensor_step_c)
            reading = None
            give_up = time.monotonic() + 10.0
            while reading is None and time.monotonic() < give_up:  # slow joiner: publish until it is heard
                pub.send(truth_message(world))
                time.sleep(0.02)
                reading = thermometer.read_celsius()
    finally:
        remove_runtime_dir(runtime)
    assert reading == pytest.approx(124 * 0.538)  # 66.712, not 66.70
