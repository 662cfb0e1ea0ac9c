"""scripts/compare_unvisited_rules.py: runs on track 2 with a named Q-table, keeps its runs in a run cache, and
refuses a missing table in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from script_module import load_script

from deepnncar.report.runs import sha256_file

ROOT = Path(__file__).resolve().parent.parent
QTABLE = ROOT / "qtables" / "dw-track1.npz"


def _run(*extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "scripts/compare_unvisited_rules.py", "--speeds", "0.65", "--seeds", "0", "--laps", "1"]
    return subprocess.run([*cmd, "--jobs", "1", *extra], cwd=ROOT, capture_output=True, text=True)


def test_a_named_table_on_track2_and_the_cache_is_reused(tmp_path):
    cache = tmp_path / "cache"
    args = ["--rules", "hold,cautious", "--qtable", str(QTABLE), "--cache", str(cache)]
    got = _run("--out", str(tmp_path / "a.json"), *args)
    assert got.returncode == 0, got.stderr
    data = json.loads((tmp_path / "a.json").read_text())
    assert data["track"] == "track2" and data["qtable"] == str(QTABLE)
    assert data["qtable_sha256"] == sha256_file(QTABLE)
    assert {r["rule"] for r in data["ranking"]} == {"hold", "cautious"} and data["best"] == data["ranking"][0]["rule"]
    cached = sorted(p.name for p in cache.iterdir())
    assert len(cached) == 2  # one run per rule: the rule is part of the key
    again = _run("--out", str(tmp_path / "b.json"), *args)
    assert again.returncode == 0 and sorted(p.name for p in cache.iterdir()) == cached
    assert json.loads((tmp_path / "b.json").read_text())["runs"] == data["runs"]


def test_a_missing_table_is_one_line_and_exit_2(tmp_path):
    got = _run("--out", str(tmp_path / "a.json"), "--qtable", str(tmp_path / "none.npz"))
    assert got.returncode == 2 and len(got.stderr.strip().splitlines()) == 1 and "is not a file" in got.stderr
    assert not (tmp_path / "a.json").exists()


def test_a_rule_that_stalls_the_car_cannot_win():
    mod = load_script("compare_unvisited_rules")

    def entry(oot, interventions, v):
        return [
            {"out_of_track": {"mean": oot}, "interventions": {"mean": interventions}, "mean_speed_mps": {"mean": v}}
        ]

    summary = {"hold": entry(30, 1, 0.34), "cautious": entry(0, 203, 0.001), "nearest": entry(29, 0, 0.33)}
    runs = {"hold": [{"laps": 10, "laps_asked": 10}], "cautious": [{"laps": 4, "laps_asked": 10}]}
    runs["nearest"] = [{"laps": 10, "laps_asked": 10}]
    ranking = mod.rank(summary, runs)
    assert [r[0] for r in ranking] == ["nearest", "hold", "cautious"] and ranking[-1][4] is False
