"""ν_MAX = d_S / T_R, its robust T_R estimate and the throttle duty cap."""

from __future__ import annotations

import pytest

from deepnncar.resources.params import ResourceManagerParams
from deepnncar.resources.speed_cap import PipelineTimeWindow, throttle_duty_cap, v_max_mps
from deepnncar.units import throttle_duty_to_mps

CURVE = [(15.58, 0.0), (15.64, 0.5), (15.70, 1.0)]  # a monotone (duty %, m/s) curve like the paper's band


def test_v_max_formula() -> None:
    assert v_max_mps(0.09, 0.13) == pytest.approx(0.6923, abs=1e-4)  # paper: d_S 0.09 m, T_R ≈ 130 ms on board
    assert v_max_mps(0.09, 0.18) == pytest.approx(0.5)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            v_max_mps(0.09, bad)
    with pytest.raises(ValueError):
        v_max_mps(0.0, 0.1)


def test_duty_cap_inverts_the_curve_and_clamps() -> None:
    duty = throttle_duty_cap(0.09, 0.18, CURVE)  # 0.5 m/s
    assert duty == pytest.approx(15.64)
    assert throttle_duty_to_mps(duty, CURVE) == pytest.approx(0.5)
    assert throttle_duty_cap(0.09, 0.01, CURVE) == pytest.approx(15.70)  # 9 m/s clamps to the top of the band


def test_longer_pipeline_lowers_the_cap() -> None:
    assert throttle_duty_cap(0.09, 0.14, CURVE) < throttle_duty_cap(0.09, 0.13, CURVE)


def test_window_p90_ignores_an_isolated_spike_but_follows_a_slowdown() -> None:
    w = PipelineTimeWindow(n=20, percentile=90.0)
    assert w.estimate_s() is None and w.v_max_mps(0.09) is None and w.duty_cap(0.09, CURVE) is None
    for _ in range(19):
        w.add(0.130)
    w.add(2.0)  # one GC pause
    assert w.estimate_s() == pytest.approx(0.130)
    for _ in range(10):
        w.add(0.180)  # offloaded: network overhead on every cycle
    assert w.estimate_s() == pytest.approx(0.180)
    assert w.v_max_mps(0.09) == pytest.approx(0.5)
    assert w.duty_cap(0.09, CURVE) == pytest.approx(15.64)


def test_window_keeps_last_n_and_drops_garbage() -> None:
    w = PipelineTimeWindow(n=3, percentile=50.0)
    for v in (1.0, 1.0, 1.0, 0.1, 0.1, 0.1, float("nan"), -1.0, 0.0):
        w.add(v)
    assert len(w) == 3
    assert w.estimate_s() == pytest.approx(0.1)


def test_params_defaults_are_the_papers() -> None:
    p = ResourceManagerParams()
    assert (p.monitor_period_s, p.forecast_horizon_s, p.safe_distance_m) == (30.0, 30.0, 0.09)
    assert (p.fog_ping_period_s, p.fog_select_after_s, p.fog_window) == (10.0, 30.0, 3)
    assert p.offload.trigger_c == 70.0
    q = ResourceManagerParams.model_validate({"fog_devices": [{"name": "Fog1", "address": "tcp://h:1"}]})
    assert q.fog_devices[0].name == "Fog1"
