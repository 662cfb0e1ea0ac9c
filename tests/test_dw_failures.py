"""deepnncar.report.failures and scripts/diagnose_dw.py: who steered before each out-of-track event, who was nearer
pure pursuit, how fast, and what the reward saw."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from deepnncar.config import load_config
from deepnncar.lab.evaluation import RunSpec
from deepnncar.report.failures import (
    Reading,
    describe_event,
    event_indices,
    hindsight_w_lec,
    reading_from_config,
    run_events,
    summarise_events,
)
from deepnncar.report.runs import run_one

ROOT = Path(__file__).resolve().parent.parent


def rec(w, th_l, th_c, ideal, oot, lanes=1, stop=False, nu=15.6):
    blend = w * th_l + (1 - w) * th_c
    return {
        "w_lec": w,
        "w_cv": 1 - w,
        "theta_lec": th_l,
        "theta_cv": th_c,
        "steering_duty": blend,
        "throttle_duty": nu,
        "ideal_duty": ideal,
        "speed_mps": 0.5,
        "segment": "in_curve",
        "stop": stop,
        "lane_count": lanes,
        "out_of_track": oot,
    }


def test_an_event_led_by_the_farther_controller_is_named_as_such():
    # CV leads (W_L 0.2) with 15 % ("straight") while pure pursuit and the LEC turn to 19-20 %: the blend under-steers
    recs = [rec(0.2, 19.0, 15.0, 19.5, 0)] * 6 + [rec(0.2, 19.0, 15.0, 19.5, 1, lanes=2)]
    how = Reading(before=5, speed_of_duty=lambda _duty: 0.6)
    assert event_indices(recs) == [6]
    ev = describe_event(recs, 6, how)
    assert ev is not None
    assert ev["led_by"] == "cv" and ev["nearer_pure_pursuit"] == "lec" and ev["under_steer"] is True
    assert ev["err_lec"] == pytest.approx(0.5) and ev["err_cv"] == pytest.approx(4.5)
    assert ev["err_blend"] == pytest.approx(abs(0.2 * 19 + 0.8 * 15 - 19.5))
    assert ev["hindsight_w_lec"] == 1.0  # pure pursuit lies past θ_L: clipped to all-LEC
    assert ev["t_hat_before"] == [0.5] * 5 and ev["reward_before"] == [pytest.approx(0.3)] * 5
    s = summarise_events([ev], {"1": 0.5, "2": 0.5})
    assert s["led_by_the_farther"] == 1 and s["under_steer"] == 1 and s["lanes_in_windows_share"] == {"1": 1.0}


def test_stops_are_not_part_of_the_window_and_an_all_stop_window_is_no_event():
    recs = [rec(0.9, 18.0, 18.0, 18.0, 0, stop=True)] * 5 + [rec(0.9, 18.0, 18.0, 18.0, 1)]
    assert describe_event(recs, 5, Reading()) is None
    recs[3] = rec(0.9, 18.0, 14.0, 18.0, 0)
    ev = describe_event(recs, 5, Reading())
    assert ev is not None and ev["led_by"] == "lec" and len(ev["lanes_before"]) == 1


def test_hindsight_weight_solves_the_blend_and_none_when_both_agree():
    window = [rec(0.5, 20.0, 10.0, 16.0, 0), rec(0.5, 18.0, 12.0, 15.6, 0)]
    assert hindsight_w_lec(window) == pytest.approx(0.6)
    assert hindsight_w_lec([rec(0.5, 15.0, 15.0, 18.0, 0)]) is None


def test_a_real_dw_run_records_the_blend_it_applied_and_pure_pursuit():
    cfg = load_config()
    out = run_one(cfg, RunSpec("dw", 0.65, "track1", 1))
    recs = out["blend_records"]
    assert recs and len(recs) == out["cycles"]
    lo, hi = sorted(cfg.actuation.steering_duty_range)
    driven = [r for r in recs if not r["stop"] and r["theta_lec"] is not None and r["theta_cv"] is not None]
    assert driven
    for r in driven:
        assert lo <= r["ideal_duty"] <= hi
        blend = r["w_lec"] * r["theta_lec"] + r["w_cv"] * r["theta_cv"]
        assert r["steering_duty"] == pytest.approx(min(hi, max(lo, blend)), abs=1e-3)
        assert r["throttle_duty"] <= out["speed_ceiling_pwm"] + 1e-9  # ν never above the ceiling
    events = run_events(out, reading_from_config(cfg))
    assert len(events) <= out["out_of_track"]
    json.dumps(events)


def test_the_script_says_in_one_line_when_the_cache_has_no_such_runs(tmp_path):
    cmd = [sys.executable, "scripts/diagnose_dw.py", "--cache", str(tmp_path), "--out", str(tmp_path / "d.json")]
    got = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert got.returncode == 2 and len(got.stderr.strip().splitlines()) == 1 and "no dw runs" in got.stderr
    got = subprocess.run([*cmd[:3], str(tmp_path / "nope"), *cmd[4:]], cwd=ROOT, capture_output=True, text=True)
    assert got.returncode == 2 and "is not a folder" in got.stderr


def test_the_report_pools_each_tracks_dw_events_and_leaves_other_strategies_out():
    from deepnncar.report.build import failure_diagnosis

    recs = [rec(0.7, 16.0, 19.0, 19.5, 0)] * 5 + [rec(0.7, 16.0, 19.0, 19.5, 1)]
    outcomes = [
        {"strategy": "dw", "track": "track1", "seed": 0, "blend_records": recs},
        {"strategy": "dw", "track": "track1", "seed": 1, "blend_records": recs},
        {"strategy": "fw", "track": "track1", "seed": 0, "blend_records": recs},
        {"strategy": "dw", "track": "track3", "seed": 0, "blend_records": recs[:5]},
    ]
    got = failure_diagnosis(outcomes, Reading())
    assert set(got) == {"track1", "track3"} and got["track3"]["events"] == 0
    t1 = got["track1"]
    assert t1["events"] == 2 and t1["led_by"] == {"lec": 2} and t1["nearer_pure_pursuit"] == {"cv": 2}
    assert t1["led_by_the_farther"] == 2 and t1["lanes_all_cycles_share"] == {"0": 0.0, "1": 1.0, "2": 0.0}


def test_warning_rates_count_the_cycles_before_events_by_lanes_seen():
    from deepnncar.report.failures import warning_rates

    recs = [rec(0.5, 15.0, 15.0, 15.0, 0, lanes=2)] * 4 + [rec(0.5, 15.0, 15.0, 15.0, 0, lanes=1)] * 2
    recs += [rec(0.5, 15.0, 15.0, 15.0, 1, lanes=2)]
    got = warning_rates([{"blend_records": recs}], before=2)["all"]
    assert got["1"] == {"cycles": 2, "before_an_event": 2, "share": 1.0}
    assert got["2"] == {"cycles": 5, "before_an_event": 0, "share": 0.0}
    assert set(warning_rates([{"blend_records": recs}], before=2)) == {"all", "in_curve"}


def test_steering_errors_over_all_cycles_are_the_base_rate():
    from deepnncar.report.failures import steering_errors

    recs = [rec(0.5, 16.0, 19.0, 18.0, 0), rec(0.5, 18.0, 14.0, 18.0, 0), rec(0.5, 10.0, 10.0, 18.0, 0, stop=True)]
    got = steering_errors([{"blend_records": recs}])
    assert got["cycles"] == 2 and got["cv_nearer_share"] == 0.5
    assert got["mean_err"] == {"lec": 1.0, "cv": 2.5, "blend": pytest.approx(1.25)}  # blends 17.5 and 16.0
    assert steering_errors([{"blend_records": []}]) == {}
