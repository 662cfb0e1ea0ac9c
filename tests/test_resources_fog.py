"""Fog-device selection (paper Table 'FogTable')."""

from __future__ import annotations

import pytest

from deepnncar.resources.fog import FogDevice, FogSelector, format_table

FOG1, FOG2 = (
    FogDevice(name="Fog1", address="tcp://10.0.0.2:5600"),
    FogDevice(name="Fog2", address="tcp://10.0.0.3:5600"),
)


def _feed(sel: FogSelector, t0: float, fog1: list[float | None], fog2: list[float | None]) -> None:
    for k, (a, b) in enumerate(zip(fog1, fog2, strict=True)):
        sel.record_ping("Fog1", a, t0 + 10.0 * k)
        sel.record_ping("Fog2", b, t0 + 10.0 * k)


def test_paper_table_two_periods() -> None:
    sel = FogSelector([FOG1, FOG2])
    _feed(sel, 0.0, [13.0, 11.4, 11.2], [10.8, 11.7, 14.0])
    assert sel.select(29.9) is None  # nothing before the first 30 s
    assert sel.select(30.0) == "Fog1"
    _feed(sel, 30.0, [11.7, 11.9, 10.1], [11.4, 10.6, 10.3])
    assert sel.select(45.0) == "Fog1"  # held until the period ends
    assert sel.select(60.0) == "Fog2"
    rows = sel.table()
    assert [r.selected for r in rows] == ["Fog1", "Fog2"]
    assert rows[0].averages_ms["Fog1"] == pytest.approx(11.87, abs=0.005)
    assert rows[0].averages_ms["Fog2"] == pytest.approx(12.17, abs=0.005)
    assert rows[1].averages_ms["Fog1"] == pytest.approx(11.23, abs=0.005)
    assert rows[1].averages_ms["Fog2"] == pytest.approx(10.77, abs=0.005)
    assert rows[1].latencies_ms["Fog2"] == (11.4, 10.6, 10.3)
    text = format_table(rows)
    assert "avg=11.87" in text and "selected=Fog2" in text


def test_unreachable_device_is_excluded() -> None:
    sel = FogSelector([FOG1, FOG2])
    _feed(sel, 0.0, [13.0, 11.4, 11.2], [10.8, None, 1.0])  # Fog2 faster on average but one ping timed out
    assert sel.select(30.0) == "Fog1"
    assert sel.table()[-1].averages_ms["Fog2"] is None


def test_all_unreachable_selects_nothing() -> None:
    sel = FogSelector([FOG1, FOG2])
    _feed(sel, 0.0, [None, None, None], [None, None, None])
    assert sel.select(30.0) is None


def test_selected_device_timing_out_is_dropped_at_once() -> None:
    sel = FogSelector([FOG1, FOG2])
    _feed(sel, 0.0, [10.0, 10.0, 10.0], [20.0, 20.0, 20.0])
    assert sel.select(30.0) == "Fog1"
    sel.record_ping("Fog1", None, 30.0)
    sel.record_ping("Fog2", 20.0, 30.0)
    assert sel.select(31.0) == "Fog2"  # mid-period, but the selected device no longer answers


def test_stale_pings_make_a_device_ineligible() -> None:
    sel = FogSelector([FOG1])
    _feed_one = [sel.record_ping("Fog1", 10.0, t) for t in (0.0, 10.0, 20.0)]
    assert len(_feed_one) == 3
    assert sel.select(30.0) == "Fog1"
    assert sel.select(90.0) is None  # no ping for 70 s


def test_too_few_pings_and_unknown_names() -> None:
    sel = FogSelector([FOG1, FOG2])
    sel.record_ping("Fog1", 5.0, 0.0)
    sel.record_ping("Fog2", 5.0, 0.0)
    assert sel.select(30.0) is None  # one ping each: no average of three yet
    with pytest.raises(KeyError):
        sel.record_ping("Fog3", 1.0, 0.0)
    with pytest.raises(ValueError):
        FogSelector([FOG1, FOG1])


def test_garbage_latency_counts_as_timeout() -> None:
    sel = FogSelector([FOG1, FOG2])
    _feed(sel, 0.0, [1.0, float("nan"), 1.0], [9.0, 9.0, 9.0])
    assert sel.select(30.0) == "Fog2"
