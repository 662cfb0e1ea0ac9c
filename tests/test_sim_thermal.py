"""Lumped RC thermal model of the Pi 3."""

from __future__ import annotations

import math

import pytest

from deepnncar.sim.thermal import Thermal, ThermalParams


def test_steady_states_idle_and_full_load() -> None:
    p = ThermalParams()
    assert p.steady_state_c(0.0) == pytest.approx(46.0, abs=0.5)
    assert p.steady_state_c(1.0) == pytest.approx(81.0, abs=0.5)
    th = Thermal(p, 30.0)
    for _ in range(3000):
        th.step(1.0, 1.0)
    assert th.temperature_c == pytest.approx(81.0, abs=0.1)
    for _ in range(3000):
        th.step(1.0, 0.0)
    assert th.temperature_c == pytest.approx(46.0, abs=0.1)


def test_time_constant() -> None:
    p = ThermalParams()
    th = Thermal(p, 46.0)
    t = 0.0
    while th.temperature_c < 46.0 + 35.0 * (1 - math.exp(-1.0)):
        th.step(1.0, 1.0)
        t += 1.0
    assert t == pytest.approx(200.0, abs=2.0)


def test_time_scale_accelerates() -> None:
    fast = Thermal(ThermalParams(time_scale=100.0), 46.0)
    fast.step(2.0, 1.0)  # 2 s at x100 = 200 s of thermal time
    assert fast.temperature_c == pytest.approx(46.0 + 35.0 * (1 - math.exp(-1.0)), abs=0.05)


def test_load_is_clamped() -> None:
    th = Thermal(ThermalParams(), 46.0)
    for _ in range(3000):
        th.step(1.0, 5.0)
    assert th.temperature_c == pytest.approx(81.0, abs=0.1)
