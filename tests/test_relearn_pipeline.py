"""scripts/relearn_and_compare.py: the sweep's parts cover the issue-12 cells, goal cells first; the scheduler keeps
dw parts behind the exploration, runs two at a time, and stops at --stop-at."""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path

import pytest
from script_module import load_script


@pytest.fixture(scope="module")
def pipeline():
    return load_script("relearn_and_compare")


def _args(tmp_path: Path, **kw) -> argparse.Namespace:
    base = {
        "reduced": False,
        "laps": 10,
        "cache": tmp_path / "c",
        "work": tmp_path,
        "stop_at": None,
        "grace": 300.0,
        "slots": 2,
    }
    return argparse.Namespace(**{**base, **kw})


def _cells(tasks) -> list[tuple[str, str, str, int]]:
    cells = []
    for t in tasks:
        argv = t.argv
        value = {k: argv[argv.index(k) + 1] for k in ("--tracks", "--speed", "--strategy", "--seeds")}
        for s in value["--strategy"].split(","):
            for seed in value["--seeds"].split(","):
                cells.append((value["--tracks"], value["--speed"], s, int(seed)))
    return cells


def test_reduced_sweep_is_the_goal_cells_track1_first(pipeline, tmp_path):
    tasks = pipeline.sweep_parts(_args(tmp_path, reduced=True))
    cells = _cells(tasks)
    goal1 = {("track1", v, s, n) for v in ("0.55", "0.65") for s in ("cv", "lec", "fw", "dw") for n in (0, 1, 2)}
    speeds = ("0.25", "0.35", "0.45", "0.55", "0.65")
    goal3 = {("track3", v, s, n) for v in speeds for s in ("cv", "lec", "dw") for n in (0, 1, 2)}
    assert len(cells) == len(set(cells)) == 69 and set(cells) == goal1 | goal3
    first3 = next(i for i, c in enumerate(cells) if c[0] == "track3")
    assert set(cells[:first3]) == goal1  # goal (a) before goal (b)
    assert all(t.needs_qtable == ("dw" in t.argv) for t in tasks)


def test_full_sweep_is_the_issue_sweep_after_the_reduced_one(pipeline, tmp_path):
    reduced = _cells(pipeline.sweep_parts(_args(tmp_path, reduced=True)))
    cells = _cells(pipeline.sweep_parts(_args(tmp_path)))
    every = {
        (t, f"{v:g}", s, n)
        for t in ("track1", "track3")
        for v in (0.25, 0.35, 0.45, 0.55, 0.65)
        for s in ("cv", "lec", "fw", "dw", "simplex")
        for n in range(5)
    }
    assert len(cells) == len(set(cells)) == 250 and set(cells) == every
    assert cells[: len(reduced)] == reduced


def test_full_sweep_after_the_reduced_one_finishes_track1s_goal_cells_then_goes_down_in_speed(pipeline, tmp_path):
    reduced = _cells(pipeline.sweep_parts(_args(tmp_path, reduced=True)))
    rest = _cells(pipeline.sweep_parts(_args(tmp_path)))[len(reduced) :]
    goal1 = {("track1", v, s) for v in ("0.55", "0.65") for s in ("cv", "lec", "fw", "dw", "simplex")}
    first_other = next(i for i, c in enumerate(rest) if c[:3] not in goal1)
    assert {c[:3] for c in rest[:first_other]} == goal1 and len(rest[:first_other]) == 8 * 2 + 2 * 5
    speeds = [float(c[1]) for c in rest[first_other:]]
    assert speeds == sorted(speeds, reverse=True)  # the fast cells, which decide the goals, before the slow ones
    at_065 = [c for c in rest[first_other:] if c[1] == "0.65"]
    assert [c[2] for c in at_065[:6]] == ["cv", "cv", "lec", "lec", "dw", "dw"] and {c[3] for c in at_065[:6]} == {3, 4}


def test_rules_first_queues_the_rules_comparison_before_the_sweep(pipeline, tmp_path):
    more = {"runs": 20, "steps": 1000, "seed": 0, "skip_explore": True, "skip_sweep": False, "ld_frames": 300}
    paths = {"out": tmp_path / "r", "rules_out": tmp_path / "u.json", "diagnose_out": tmp_path / "d.json"}
    args = _args(tmp_path, rules_seeds="0,1,2", rules_speeds="0.65", rules_first=True, **more, **paths)
    queue, _ = pipeline.plan(args)
    assert queue[0].name == "unvisited-rules" and queue[0].needs_qtable
    assert [t.name for t in queue].count("unvisited-rules") == 1 and len(queue) == 1 + len(pipeline.sweep_parts(args))


def _sleeper(pipeline, name: str, seconds: float, needs_qtable: bool = False):
    return pipeline.Task(name, [sys.executable, "-c", f"import time; time.sleep({seconds})"], needs_qtable=needs_qtable)


def test_dw_parts_wait_for_explore_and_two_run_at_once(pipeline, tmp_path, monkeypatch):
    monkeypatch.setattr(pipeline, "POLL_S", 0.05)
    queue = [
        _sleeper(pipeline, "explore", 8),
        _sleeper(pipeline, "dw", 0.1, needs_qtable=True),
        _sleeper(pipeline, "cv1", 0.1),
        _sleeper(pipeline, "cv2", 0.1),
    ]
    records: list[dict] = []
    assert pipeline.run_sweep(queue, _args(tmp_path), records)
    at = {r["name"]: dt.datetime.fromisoformat(r["start_utc"]) for r in records}
    end = {r["name"]: at[r["name"]] + dt.timedelta(seconds=r["wall_s"]) for r in records}
    assert set(at) == {"explore", "dw", "cv1", "cv2"} and all(r["returncode"] == 0 for r in records)
    assert at["dw"] >= end["explore"] - dt.timedelta(seconds=0.1)  # waited for the table
    assert at["cv1"] < end["explore"] and at["cv2"] < end["explore"]  # ran beside it, one after the other
    assert at["cv2"] >= end["cv1"] - dt.timedelta(seconds=0.1)


def test_stop_at_stops_a_running_part_and_starts_no_other(pipeline, tmp_path, monkeypatch):
    soon = pipeline.utc_now() + dt.timedelta(seconds=1)
    monkeypatch.setattr(pipeline, "stop_time", lambda _text: soon)
    monkeypatch.setattr(pipeline, "POLL_S", 0.05)
    queue = [_sleeper(pipeline, "long", 60), _sleeper(pipeline, "long2", 60), _sleeper(pipeline, "never", 0.1)]
    records: list[dict] = []
    pipeline.run_sweep(queue, _args(tmp_path, stop_at="x", grace=0.5), records)
    finished = [r for r in records if "name" in r]
    assert sorted(r["name"] for r in finished) == ["long", "long2"]
    assert all(r["stopped_at_deadline"] and r["returncode"] == -15 for r in finished)  # SIGTERM, not the sleep's end
    assert {"not_started_at_deadline": ["never"]} in records


def test_the_rules_comparison_waits_for_the_table_and_the_diagnosis_follows_the_report(pipeline, tmp_path):
    more = {"runs": 20, "steps": 1000, "seed": 0, "skip_explore": False, "skip_sweep": False, "ld_frames": 300}
    paths = {"out": tmp_path / "r", "rules_out": tmp_path / "u.json", "diagnose_out": tmp_path / "d.json"}
    args = _args(tmp_path, reduced=True, rules_seeds="0,1,2", rules_speeds="0.65", rules_first=False, **more, **paths)
    queue, final = pipeline.plan(args)
    assert queue[0].name == "explore" and queue[-1].name == "unvisited-rules" and queue[-1].needs_qtable
    rules = queue[-1].argv
    assert rules[rules.index("--track") + 1] == "track2" and rules[rules.index("--seeds") + 1] == "0,1,2"
    assert rules[rules.index("--qtable") + 1] == str(pipeline.QTABLE)
    assert rules[rules.index("--cache") + 1] == str(args.cache)
    assert [t.name for t in final] == ["forecast", "report", "diagnose-dw"]
    diag = final[-1].argv
    assert diag[diag.index("--cache") + 1] == str(args.cache) and diag[diag.index("--seeds") + 1] == "0,1,2"
    args.rules_seeds = None
    assert "unvisited-rules" not in [t.name for t in pipeline.plan(args)[0]]
