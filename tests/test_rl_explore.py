"""Exploration on the real lockstep simulator (stand-in LEC), the episode rule, the per-cycle rows, and the CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest

from deepnncar.config import Config
from deepnncar.decision import Command, ControllerOutputs, CvOutput
from deepnncar.lab.explore import EpisodeAgent, ExploreResult, exploration_params, explore
from deepnncar.lab.lockstep import CycleRecord
from deepnncar.rl.agent import QLearningAgent, QLearningParams
from deepnncar.rl.qtable import Discretisation, QTable, load_qtable, save_qtable
from deepnncar.rl.report import (
    cycle_row,
    segment_table_from_records,
    steering_table_from_records,
    weights_from_table,
)

D = Discretisation.paper()
NOP = D.nop_action


class ConstantLec:
    """Stand-in steering model: always a little right of centre. Blended with θ_C it drives straights and misses
    corners at high W_L, which is something for the agent to learn."""

    def predict(self, _image_bgr: np.ndarray, _speed_pwm: float) -> float:
        return 16.0


@pytest.fixture(scope="module")
def cfg() -> Config:
    # The exploration mechanics on the world these tests were written on (the constant frame age): in 2 x 150
    # decisions how high nu climbs depends on the trajectory, and on the capture queue's world (seed 3) it stays
    # below the old cap + 0.005 (15.601 %; 15.614 % here). The default world's exploration is issue 12's.
    config = Config()
    config.sim.world.frame_age_model = "constant"
    return config


@pytest.fixture(scope="module")
def explored(cfg: Config) -> ExploreResult:
    return explore(cfg, "track1", runs=2, steps=150, seed=3, lec=ConstantLec(), progress=False)


def test_runs_make_exactly_the_asked_decisions_each_credited_once(explored: ExploreResult) -> None:
    assert len(explored.runs) == 2
    for run in explored.runs:
        assert run.decisions == 150
        assert run.rewards.shape == (150,)
        assert run.updates == 150
        assert 0.0 <= run.start_s < 8.0
        assert run.sim_time_s > 150 * 0.13 - 1e-6  # one 130 ms DW cycle per decision at least
    assert explored.updates == 300 == int(explored.table.visits.sum())
    assert explored.runs[0].start_s != explored.runs[1].start_s


def test_exploration_drives_the_nu_it_credits_across_the_whole_band(explored: ExploreResult, cfg: Config) -> None:
    duty_030 = cfg.actuation.speed_to_duty(0.30)  # the old hidden cap (the run's default set speed)
    for run in explored.runs:
        assert run.credited_nu_pwm.shape == run.applied_throttle_pwm.shape == (run.decisions,)
        np.testing.assert_array_equal(run.applied_throttle_pwm, run.credited_nu_pwm)
    applied = np.concatenate([r.applied_throttle_pwm for r in explored.runs])
    assert applied.max() > duty_030 + 0.005  # the car drove well above the old cap...
    assert applied.min() >= D.nu_levels[0] and applied.max() <= D.nu_levels[-1]  # ...within the throttle band


def test_a_cap_on_the_throttle_is_caught(cfg: Config, monkeypatch: pytest.MonkeyPatch) -> None:
    """Mutation check of the guard: put back the old cap (DW throttle <= the run's set speed, 0.30 m/s); exploration
    must refuse to credit the ν the car was not allowed to drive."""
    from deepnncar.lab.explore import ThrottleMismatch
    from deepnncar.rl.strategy import DynamicWeightedStrategy

    cap = cfg.actuation.speed_to_duty(0.30)
    original = DynamicWeightedStrategy.decide

    def capped(self: DynamicWeightedStrategy, outputs: ControllerOutputs) -> Command:
        cmd = original(self, outputs)
        return msgspec.structs.replace(cmd, throttle_duty=min(cmd.throttle_duty, cap))

    monkeypatch.setattr(DynamicWeightedStrategy, "decide", capped)
    with pytest.raises(ThrottleMismatch, match="the reward would credit a speed never driven"):
        explore(cfg, "track1", runs=1, steps=150, seed=3, lec=ConstantLec(), progress=False)


def test_coverage_grows_and_is_reported_per_run(explored: ExploreResult) -> None:
    c1, c2 = (r.coverage for r in explored.runs)
    assert 0 < c1.visited_pairs <= c2.visited_pairs <= 300
    assert c2.visited_pairs == int(np.count_nonzero(explored.table.visits))
    assert c2.total_pairs == 21 * 41 * 11 * 3 * 9


def test_learning_changes_the_greedy_policy(explored: ExploreResult, cfg: Config) -> None:
    params = exploration_params(cfg)
    untrained = QLearningAgent(params, QTable.zeros(), np.random.default_rng(0), learning=False)
    trained = QLearningAgent(params, explored.table, np.random.default_rng(0), learning=False)
    visited = np.argwhere(explored.table.visited_states())
    differ = 0
    for iw, inu, ithl, ithc in visited:
        state = D.state_values((int(iw), int(inu), int(ithl), int(ithc)))
        untrained.reset(state[0], state[1])
        trained.reset(state[0], state[1])
        a = untrained.decide(state[2], state[3], 2)
        b = trained.decide(state[2], state[3], 2)
        assert (a.w_lec, a.speed_pwm) == (state[0], state[1])  # the untrained table holds (NOP)
        differ += (b.w_lec, b.speed_pwm) != (a.w_lec, a.speed_pwm)
    assert differ > 0


def test_exploration_is_seeded(explored: ExploreResult, cfg: Config) -> None:
    again = explore(cfg, "track1", runs=2, steps=150, seed=3, lec=ConstantLec(), progress=False)
    np.testing.assert_array_equal(again.table.q, explored.table.q)
    np.testing.assert_array_equal(again.table.visits, explored.table.visits)


def test_resume_learns_into_a_copy(explored: ExploreResult, cfg: Config) -> None:
    before = explored.table.copy()
    more = explore(cfg, "track1", runs=1, steps=50, seed=9, lec=ConstantLec(), table=explored.table, progress=False)
    np.testing.assert_array_equal(explored.table.visits, before.visits)  # the input is untouched
    assert int(more.table.visits.sum()) == int(before.visits.sum()) + 50


def test_qtable_file_round_trips(explored: ExploreResult, tmp_path: Path) -> None:
    path = tmp_path / "t.npz"
    save_qtable(path, explored.table)
    back = load_qtable(path)
    np.testing.assert_array_equal(back.q, explored.table.q)
    np.testing.assert_array_equal(back.visits, explored.table.visits)


def test_learned_weights_table_marks_unvisited_cells(explored: ExploreResult, cfg: Config) -> None:
    grid = weights_from_table(explored.table, exploration_params(cfg))
    assert len(grid) == 33
    seen_thl = {D.theta_lec_levels[i] for i in np.argwhere(explored.table.visited_states())[:, 2]}
    assert seen_thl == {16.0}  # the stand-in LEC only ever says 16 %
    visited_cells = explored.table.visited_states().any(axis=(0, 1))
    for (thc, thl), w in grid.items():
        assert (w is None) == (not visited_cells[D.theta_lec_index(thl), D.theta_cv_index(thc)])
        if w is not None:
            assert w[0] in D.w_levels and abs(w[0] + w[1] - 1.0) < 1e-9
    assert any(w is not None for w in grid.values())


# ----- the episode rule -------------------------------------------------------------------------------------------


def _agent(**kw: object) -> QLearningAgent:
    params = QLearningParams(epsilon_start=0.0, epsilon_end=0.0, **kw)  # type: ignore[arg-type]
    return QLearningAgent(params, QTable.zeros(), np.random.default_rng(0), learning=True)


def test_no_lane_ends_the_episode_with_the_terminal_penalty() -> None:
    agent = _agent()
    left = [False]
    ep = EpisodeAgent(agent, lambda: left[0])
    ep.decide(15.0, 15.0, 2)
    nu_mps = agent.reward(2)  # 2 lanes: r = ν
    ep.decide(15.0, 15.0, 0)
    assert ep.episodes_ended == 1 and not ep.pending
    assert ep.rewards == [pytest.approx(nu_mps * (1 - 10.0))]
    assert int(agent.table.visits.sum()) == 1
    assert float(agent.table.q[agent.table.visits > 0][0]) == pytest.approx(nu_mps * (1 - 10.0))  # no bootstrap
    held = ep.decide(15.0, 15.0, 0)  # waiting at STOP: no decision
    assert ep.waiting_cycles == 2 and agent.run_steps == 1
    assert (held.w_lec, held.speed_pwm) == (agent.w_lec, agent.speed_pwm)
    ep.decide(15.0, 15.0, 2)  # resumes without crediting anything across the gap
    assert agent.run_steps == 2 and int(agent.table.visits.sum()) == 1 and ep.pending


def test_leaving_the_track_between_frames_is_terminal_even_when_lanes_are_seen_again() -> None:
    agent = _agent()
    left = [False]
    ep = EpisodeAgent(agent, lambda: left[0])
    ep.decide(15.0, 15.0, 2)
    left[0] = True  # the world respawned the car: the next frame shows both lanes again
    ep.decide(15.0, 15.0, 2)
    assert ep.episodes_ended == 1
    assert ep.rewards[0] < 0
    assert ep.pending and agent.run_steps == 2


# ----- per-cycle rows ---------------------------------------------------------------------------------------------


def test_cycle_rows_feed_the_paper_tables(cfg: Config) -> None:
    from deepnncar.lab.evaluation import RunSpec, evaluate

    agent = QLearningAgent(exploration_params(cfg), QTable.zeros(), np.random.default_rng(0), learning=False)
    _, result = evaluate(cfg, RunSpec("dw", 0.3, "track1", 1), lec=ConstantLec(), agent=agent)
    records = result.records[:200]
    row = cycle_row(records[0])
    assert set(row) >= {"w_lec", "w_cv", "speed_pwm", "theta_lec", "theta_cv", "lane_count", "segment", "t"}
    assert row["theta_lec"] == 16.0 and row["segment"] in ("straight", "near_curve", "in_curve")
    table = segment_table_from_records(records)
    counted = sum(r.cycles for r in table)
    assert counted == sum(1 for r in records if not r.command.stop)
    grid = steering_table_from_records(records)
    assert all(w is None for (thc, thl), w in grid.items() if thl != 16.0)


def test_cycle_row_of_a_stop() -> None:
    from deepnncar.sim.world import GroundTruth

    truth = GroundTruth(0.5, 0, 0, 0, 0.1, 0, 1.0, 0.0, "in_curve", None, 0, 0, 0, 1.0, 50.0)  # type: ignore[arg-type]
    out = ControllerOutputs(3, 0.1, CvOutput(15.0, 0, "out", True), 14.0, None)
    cmd = Command(15.0, 15.0, 0.0, 1.0, True, "stop")
    row = cycle_row(CycleRecord(0.5, 3, out, cmd, truth))
    assert row["stop"] is True and row["lane_count"] == 0 and row["segment"] == "in_curve"
    assert segment_table_from_records([CycleRecord(0.5, 3, out, cmd, truth)]) == []


# ----- the command line -------------------------------------------------------------------------------------------


def deepnncar(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "deepnncar.cli", "explore", *args], capture_output=True, text=True, timeout=120, cwd=cwd
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--out", "t.txt"], "must be an .npz"),
        (["--out", "missing/t.npz"], "folder does not exist"),
        (["--out", "t.npz", "--runs", "0"], "--runs"),
        (["--out", "t.npz", "--steps", "x"], "--steps"),
        (["--out", "t.npz", "--track", "track9"], "track track9: not found"),
        (["--out", "t.npz", "--resume", "nope.npz"], "nope.npz: Q-table file not found"),
        (["--out", "t.npz", "--hal", "car"], "lockstep simulator only"),
        (["--out", "exists.npz"], "exists (use --force to overwrite)"),
    ],
)
def test_bad_arguments_are_one_line_exit_2(args: list[str], needle: str, tmp_path: Path) -> None:
    (tmp_path / "exists.npz").write_bytes(b"x")
    result = deepnncar(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert (tmp_path / "exists.npz").read_bytes() == b"x"


def test_cli_writes_table_and_curve_and_refuses_to_overwrite(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from deepnncar.cli import main

    monkeypatch.setattr("deepnncar.build.load_lec", lambda _cfg: ConstantLec())
    out = tmp_path / "t.npz"
    args = ["explore", "--runs", "1", "--steps", "40", "--out", str(out), "--no-progress", "--seed", "1"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "coverage: " in printed and "/255717 state-action pairs" in printed and "| θ_C \\ θ_L |" in printed
    table = load_qtable(out)
    assert int(table.visits.sum()) == 40
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import json

    prov = json.loads(out.with_suffix(".json").read_text())
    assert (prov["runs"], prov["steps"], prov["seed"], prov["updates"]) == (1, 40, 1, 40)
    assert len(prov["lec_sha256"]) == 64 and len(prov["world_config_sha256"]) == 64
    assert prov["command"].startswith("deepnncar ") and len(prov["per_run"]) == 1
    stamp = out.stat().st_mtime_ns
    assert main(args) == 2
    assert "exists" in capsys.readouterr().err and out.stat().st_mtime_ns == stamp
    assert main([*args, "--force", "--resume", str(out)]) == 0
    assert int(load_qtable(out).visits.sum()) == 80
