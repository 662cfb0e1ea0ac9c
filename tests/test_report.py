"""`deepnncar report` building blocks on tiny runs, the data hooks, and that report.md has every section."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deepnncar import paths
from deepnncar.config import load_config
from deepnncar.errors import UserError
from deepnncar.lab.evaluation import RunSpec
from deepnncar.report import SECTIONS, build_report, hooks, make_plan
from deepnncar.report.build import NOT_AVAILABLE, check_inputs, fmt_cell, goals, oot_table, smoothness
from deepnncar.report.runs import for_json, run_one, steering_total_variation, summarise_seeds


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def tiny_run(cfg):
    return run_one(cfg, RunSpec("cv", 0.45, "track1", 1))


def test_run_outcome(tiny_run):
    assert tiny_run["strategy"] == "cv" and tiny_run["laps"] == 1
    assert len(tiny_run["speed_samples"]) == tiny_run["cycles"]
    assert tiny_run["blend_records"] == []  # cv does not blend
    assert tiny_run["steering_tv_deg_per_s"] >= 0.0
    slim = for_json(tiny_run)
    assert "speed_samples" not in slim and len(slim["speed_mps_quantiles"]) == 5
    json.dumps(slim)


def test_tables_from_runs(tiny_run):
    table = oot_table([tiny_run], ["cv", "lec"], [0.45, 0.65], "track1")
    n = tiny_run["out_of_track"]
    assert table["cv"][0] == {"mean": n, "min": n, "max": n, "n": 1}
    assert table["cv"][1] is None and table["lec"] == [None, None]  # not run -> no number
    curved = oot_table([tiny_run], ["cv"], [0.45], "track1", segments=("in_curve",))
    assert curved["cv"][0]["mean"] == tiny_run["out_of_track_by_segment"].get("in_curve", 0)
    sm = smoothness([tiny_run], "track1")
    assert sm["cv"]["steering_rate_rms_deg_s"] == pytest.approx(tiny_run["steering_rate_rms"])


def _row(strategy, speed, track, seed, out, v, curve=0, **kw):
    return {
        "strategy": strategy,
        "speed": speed,
        "track": track,
        "seed": seed,
        "laps": 10,
        "out_of_track": out,
        "interventions": 0,
        "mean_speed_mps": v,
        "out_of_track_by_segment": {"in_curve": curve},
        **kw,
    }


def test_seeds_fold_into_mean_and_min_max():
    rows = [
        _row("dw", 0.65, "track1", 0, 1, 0.40, curve=1, unvisited_share=0.1),
        _row("dw", 0.65, "track1", 1, 4, 0.50, curve=3, unvisited_share=0.3),
        _row("cv", 0.65, "track1", 0, 7, 0.45),
    ]
    dw, cv = summarise_seeds(rows)
    assert dw["seeds"] == [0, 1] and dw["out_of_track"] == {"mean": 2.5, "min": 1.0, "max": 4.0, "n": 2}
    assert dw["curved_out_of_track"] == {"mean": 2.0, "min": 1.0, "max": 3.0, "n": 2}
    assert dw["mean_speed_mps"]["mean"] == pytest.approx(0.45) and dw["unvisited_share"]["max"] == 0.3
    assert cv["out_of_track"]["mean"] == 7.0 and "unvisited_share" not in cv
    table = oot_table(rows, ["dw", "cv"], [0.65], "track1")
    assert fmt_cell(table["dw"][0]) == "2.5 [1-4]" and fmt_cell(table["cv"][0]) == "7.0"
    assert fmt_cell(table["cv"][0], seeds=2) == "7.0 (n=1)" and fmt_cell(None) == "-"


def test_goals_are_judged_on_the_means_and_never_met_vacuously(tmp_path):
    plan = make_plan(tmp_path, speeds=(0.55, 0.65))
    rows = []
    for v in (0.55, 0.65):
        for s, out, speed in (("dw", 1, 0.45), ("fw", 2, 0.40), ("cv", 5, 0.40), ("lec", 6, 0.42)):
            rows += [_row(s, v, "track1", 0, out, speed), _row(s, v, "track3", 0, out - 1, speed)]
    assert [x["met"] for x in goals(rows, plan)] == [True, True, True, True]
    slower = [dict(r, mean_speed_mps=0.30) if r["strategy"] == "dw" else r for r in rows]
    assert not goals(slower, plan)[0]["met"]  # DW safer but slower than LEC: the paper's ordering fails
    worse = [dict(r, out_of_track=3) if (r["strategy"], r["track"]) == ("dw", "track1") else r for r in rows]
    assert [x["met"] for x in goals(worse, plan)] == [False, True, False, True]
    assert not any(x["met"] for x in goals([r for r in rows if r["strategy"] != "dw"], plan))


def test_run_all_runs_every_seed_and_reuses_the_cache(cfg, tmp_path, monkeypatch):
    from deepnncar.report import runs as runs_mod

    cache = runs_mod.RunCache(tmp_path / "cache", cfg)
    spec = RunSpec("cv", 0.45, "track1", 1)
    runs = runs_mod.run_all(cfg, [spec], seeds=(3, 4), cache=cache)
    assert [r["seed"] for r in runs] == [3, 4] and len(list((tmp_path / "cache").glob("*.json"))) == 2
    calls = []
    real = runs_mod.run_one
    monkeypatch.setattr(runs_mod, "run_one", lambda *a: calls.append(a[2]) or real(*a))
    again = runs_mod.run_all(cfg, [spec], seeds=(3, 4, 5), cache=cache)
    assert calls == [5] and [r["seed"] for r in again] == [3, 4, 5]  # only the new seed ran
    assert again[0]["cycles"] == runs[0]["cycles"]
    other = cfg.model_copy(update={"lockstep": cfg.lockstep.model_copy(update={"frame_rate_hz": 20.0})})
    assert runs_mod.RunCache(tmp_path / "cache", other).get(spec, 3) is None  # another config: not reused
    rule = cfg.model_copy(update={"rl": cfg.rl.model_copy(update={"qtable": "elsewhere.npz"})})
    assert runs_mod.RunCache(tmp_path / "cache", rule).get(spec, 3) is not None  # cv does not read rl.*
    partial = runs_mod.run_all(
        cfg, [spec, RunSpec("cv", 0.25, "track1", 1)], seeds=(3, 9), cache=cache, cached_only=True
    )
    assert calls == [5] and [(r["speed"], r["seed"]) for r in partial] == [(0.45, 3)]  # nothing ran
    remeasured = tmp_path / "tracks"  # track1 re-measured: the same name, another file, not reused
    remeasured.mkdir()
    (remeasured / "track1.yaml").write_text((paths.tracks_dir() / "track1.yaml").read_text() + "# re-measured\n")
    monkeypatch.setattr(paths, "tracks_dir", lambda: remeasured)
    assert runs_mod.RunCache(tmp_path / "cache", cfg).get(spec, 3) is None


def test_a_run_key_does_not_name_the_checkout(cfg):
    """Two clones of one commit share a run cache: no path inside the checkout enters the key as an absolute path."""
    from deepnncar.paths import project_root
    from deepnncar.report import runs as runs_mod

    root = project_root().resolve()
    dump = cfg.model_dump(mode="json")
    assert str(root) in json.dumps(dump)  # the config does hold the checkout's paths (the LEC, the Q-table)
    portable = runs_mod.checkout_relative(dump, root)
    assert str(root) not in json.dumps(portable)
    assert portable["lec"]["model"] == Path(cfg.lec.model).resolve().relative_to(root).as_posix()
    assert runs_mod.checkout_relative({"a": ["/elsewhere/x", 1]}, root) == {"a": ["/elsewhere/x", 1]}
    moved = runs_mod.checkout_relative(
        json.loads(json.dumps(dump).replace(str(root), "/other/clone")), Path("/other/clone")
    )
    assert moved == portable  # the same config in another clone: the same dump, so the same key


def test_total_variation():
    assert steering_total_variation([0.0, 10.0, 0.0, 0.0], 2.0) == pytest.approx(10.0)
    assert steering_total_variation([5.0], 1.0) == 0.0


def test_missing_inputs_are_named(cfg, tmp_path):
    lec = cfg.lec.model_copy(update={"model": str(tmp_path / "none.onnx")})
    rl = cfg.rl.model_copy(update={"qtable": str(tmp_path / "none.npz")})
    inputs = check_inputs(cfg.model_copy(update={"lec": lec, "rl": rl}), ("cv", "lec", "fw", "dw"))
    assert inputs.runnable == ["cv"]
    assert any("none.onnx" in m and "dw" in m for m in inputs.missing)


def test_hooks_read_and_validate(tmp_path):
    f = tmp_path / "forecast.csv"
    f.write_text("t_s,actual_c,predicted_c\n0,50,51\n1,60,60\n")
    data = hooks.load_forecast(f)
    assert hooks.mape_percent(data["actual_c"], data["predicted_c"]) == pytest.approx(1.0)
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,actual_c\n0,50\n")
    with pytest.raises(UserError, match="predicted_c"):
        hooks.load_forecast(bad)
    runs = tmp_path / "off.jsonl"
    runs.write_text(
        '{"offloaded": true, "speed_mps": 0.3, "pipeline_time_ms": 140}\n{"offloaded": false, "speed_mps": 0.4}\n'
    )
    o = hooks.load_offload_runs(runs)
    assert o["offloaded"]["pipeline_time_ms"] == [140.0] and o["onboard"]["pipeline_time_ms"] == []
    up = tmp_path / "up.json"
    up.write_text(json.dumps({"strategy": "cv", "cycle_ms": {"p50": 80.0, "p99": 120.0}}))
    assert hooks.load_up_reports([up])["cv"]["p50"] == [80.0]
    up.write_text(json.dumps({"laps": 1}))
    with pytest.raises(UserError, match="strategy"):
        hooks.load_up_reports([up])


def test_report_mentions_every_section(cfg, tmp_path):
    f = tmp_path / "forecast.jsonl"
    f.write_text("".join(json.dumps({"actual_c": 60 + i % 3, "predicted_c": 60.5 + i % 3}) + "\n" for i in range(20)))
    plan = make_plan(
        tmp_path / "out",
        quick=True,
        speeds=(0.45,),
        strategies=("cv",),
        ld_frames=30,
        jobs=1,
        ld_tracks=("track1",),
        forecast=f,
    )
    results = build_report(cfg, plan, log=lambda _msg: None)
    text = (tmp_path / "out" / "report.md").read_text()
    for title in SECTIONS:
        assert f"## {title}" in text
    assert NOT_AVAILABLE in text  # no up runs, no monitor log given: said so, no numbers made up
    assert " (5) |" in text and " (10) |" in text  # the paper's CV at 0.45 m/s: curved 5, track 1 10
    assert results["experiments"]["resources"]["forecast"]["paper_mape_percent"] == 0.16
    assert json.loads((tmp_path / "out" / "results.json").read_text())["runs"][0]["strategy"] == "cv"
    for png in ("fig1_curved_oot.png", "fig2_oot_track1.png", "fig7_ld_precision_recall.png", "fig8a_forecast.png"):
        assert (tmp_path / "out" / png).stat().st_size > 1000
    assert "fig4_pipeline_time.png" not in {p.name for p in (tmp_path / "out").iterdir()}


def test_report_cli_rejects_missing_file(tmp_path, capsys):
    from deepnncar.cli import main

    code = main(["report", "--out", str(tmp_path), "--quick", "--forecast", str(tmp_path / "nope.csv")])
    assert code == 2
    assert "nope.csv" in capsys.readouterr().err


def test_quick_report_runs_from_the_command_line(tmp_path):
    """The CI-sized report, end to end, as a user runs it (all strategies whose inputs ship)."""
    import subprocess
    import sys

    out = tmp_path / "d"
    result = subprocess.run(
        [sys.executable, "-m", "deepnncar.cli", "report", "--quick", "--out", str(out), "--jobs", "2"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    text = (out / "report.md").read_text()
    for heading in ("## 1.", "## 2.", "## 5.", "## 7.", "## 9."):
        assert heading in text
    assert "Inputs missing:** none" in text
    assert (out / "results.json").stat().st_size > 0
    assert list(out.glob("*.png"))


def test_eval_summary_puts_the_mean_speed_beside_every_out_of_track_figure():
    from deepnncar.commands.eval import format_summary

    rows = [
        _row("dw", 0.65, "track1", 0, 1, 0.40),
        _row("dw", 0.65, "track1", 1, 3, 0.50),
        _row("cv", 0.65, "track1", 0, 7, 0.45),
    ]
    text = format_summary(summarise_seeds(rows))
    assert "dw" in text and "2.0 [1-3] @0.45" in text and "7.0 [7-7] @0.45" in text


def test_failure_inheritance_reads_who_steered_before_each_event():
    from deepnncar.report.build import failure_inheritance

    def rec(w, oot, lanes=2, stop=False):
        return {"w_lec": w, "w_cv": 1 - w, "stop": stop, "lane_count": lanes, "out_of_track": oot, "segment": "s"}

    recs = [rec(0.9, 0)] * 5 + [rec(0.9, 1)] + [rec(0.1, 1)] * 4 + [rec(0.1, 1, lanes=1), rec(0.1, 2)]
    got = failure_inheritance(
        [
            {"strategy": "dw", "track": "track3", "blend_records": recs},
            {"strategy": "fw", "track": "track3", "blend_records": recs},
        ]
    )
    assert got == {
        "track3": {
            "events": 2,
            "lec_led": 1,
            "mean_w_lec_before": pytest.approx(0.5),
            "lanes_seen_last_cycle": {"2": 1, "1": 1},
        }
    }
