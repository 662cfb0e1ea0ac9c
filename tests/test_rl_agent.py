"""The Q-table, its files, and the Q-learning agent — including that learning changes what the agent does."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from deepnncar.errors import UserError
from deepnncar.rl.agent import QLearningAgent, QLearningParams
from deepnncar.rl.qtable import Discretisation, QTable, load_qtable, save_qtable
from deepnncar.rl.report import (
    coverage,
    format_segment_table,
    format_steering_table,
    segment_weights,
    weights_over_steering,
)

D = Discretisation.paper()
NOP = D.nop_action


def greedy_params(**kw) -> QLearningParams:
    """Deterministic learning: no exploration, constant alpha, the paper's update on every visit."""
    base = {"epsilon_start": 0.0, "epsilon_end": 0.0, "alpha_decay": 0.0, "first_visit_target": False}
    base.update(kw)
    return QLearningParams(**base)


# ----- discretisation -----------------------------------------------------------------------------------------


def test_paper_discretisation_sizes_and_ends() -> None:
    assert D.shape == (21, 41, 11, 3, 9)
    assert (D.w_levels[0], D.w_levels[-1], D.w_levels[1]) == (0.0, 1.0, 0.05)
    assert (D.nu_levels[0], D.nu_levels[-1], D.nu_levels[1]) == (15.58, 15.62, 15.581)
    assert D.theta_lec_levels == tuple(float(x) for x in range(10, 21))
    assert D.theta_cv_levels == (10.0, 15.0, 20.0)
    assert set(D.actions) == {(dw, dn) for dw in (0.05, -0.05, 0.0) for dn in (0.001, -0.001, 0.0)}
    assert D.actions[NOP] == (0.0, 0.0)
    assert set(D.action_steps()) == {(a, b) for a in (1, -1, 0) for b in (1, -1, 0)}


def test_indices_round_trip_every_level() -> None:
    for i, w in enumerate(D.w_levels):
        assert D.w_index(w) == i
    for i, nu in enumerate(D.nu_levels):
        assert D.nu_index(nu) == i
    for i, t in enumerate(D.theta_lec_levels):
        assert D.theta_lec_index(t) == i
    for i, t in enumerate(D.theta_cv_levels):
        assert D.theta_cv_index(t) == i
    idx = D.state_index(0.35, 15.607, 13.0, 20.0)
    assert D.state_values(idx) == (0.35, 15.607, 13.0, 20.0)


def test_off_grid_values_go_to_the_nearest_level_and_clip() -> None:
    assert D.theta_lec_index(16.4) == 6 and D.theta_lec_index(16.6) == 7
    assert D.theta_lec_index(3.0) == 0 and D.theta_lec_index(24.0) == 10
    assert D.theta_cv_index(12.4) == 0 and D.theta_cv_index(17.6) == 2
    assert D.nu_index(15.6004) == 20 and D.nu_index(15.70) == 40 and D.nu_index(15.0) == 0
    assert D.w_index(0.5 + 1e-12) == 10 and D.w_index(0.5 - 1e-12) == 10


# ----- the Bellman update, transitions, schedules ----------------------------------------------------------------


def test_bellman_update_hand_computed() -> None:
    table = QTable.zeros()
    s0 = D.state_index(0.5, 15.60, 16.0, 15.0)
    s1 = D.state_index(0.5, 15.60, 17.0, 20.0)
    table.q[(*s0, NOP)] = 1.0  # greedy picks NOP in s0
    table.q[s1] = [0.5, 2.0, 0, 0, 0, 0, 0, 0, 0]
    agent = QLearningAgent(greedy_params(alpha=0.1, gamma=0.4), table, np.random.default_rng(0), learning=True)
    first = agent.decide(16.0, 15.0, 2)
    assert (first.w_lec, first.speed_pwm) == (0.5, 15.60)  # NOP taken, nothing updated yet
    assert agent.updates == 0
    agent.decide(17.0, 20.0, 1)  # one lane: t_hat = 1/2
    speed_mps = 0.65 * (15.60 - 15.58) / 0.04  # the default reward curve: 0.325 m/s
    reward = speed_mps * (1 - 0.5)
    expected = 1.0 + 0.1 * (reward + 0.4 * 2.0 - 1.0)
    assert table.q[(*s0, NOP)] == pytest.approx(expected)
    assert expected == pytest.approx(0.99625)
    assert table.visits[(*s0, NOP)] == 1
    assert int(table.visits.sum()) == 1 and agent.updates == 1


def test_first_visit_sets_the_target_then_alpha_applies() -> None:
    table = QTable.zeros()
    s0 = D.state_index(0.5, 15.62, 15.0, 15.0)
    table.q[(*s0, NOP)] = 1.0  # greedy choice; never updated, so its first update takes the target
    agent = QLearningAgent(greedy_params(first_visit_target=True), table, np.random.default_rng(0), learning=True)
    agent.reset(0.5, 15.62)
    agent.decide(15.0, 15.0, 2)
    agent.decide(15.0, 15.0, 2)  # r = 0.65, s1 == s0, max Q(s1) = 1.0
    assert table.q[(*s0, NOP)] == pytest.approx(0.65 + 0.4 * 1.0)
    agent.decide(15.0, 15.0, 2)  # second update: the paper's alpha step
    assert table.q[(*s0, NOP)] == pytest.approx(1.05 + 0.1 * (0.65 + 0.4 * 1.05 - 1.05))


def test_terminal_update_has_no_bootstrap_and_out_of_track_penalty() -> None:
    table = QTable.zeros()
    s0 = D.state_index(0.5, 15.62, 15.0, 15.0)
    table.q[(*s0, NOP)] = 1.0
    agent = QLearningAgent(greedy_params(alpha=0.5), table, np.random.default_rng(0), learning=True)
    agent.reset(0.5, 15.62)
    agent.decide(15.0, 15.0, 2)
    agent.finish(lane_count=0)  # t_hat = 10: r = 0.65·(1 − 10) = −5.85
    assert table.q[(*s0, NOP)] == pytest.approx(1.0 + 0.5 * (-5.85 - 1.0))
    agent.finish(lane_count=0)  # nothing pending: no second update
    assert agent.updates == 1


def test_transition_steps_and_clips_at_the_ends() -> None:
    table = QTable.zeros()
    up_up = D.actions.index((0.05, 0.001))
    s = D.state_index(1.0, 15.62, 15.0, 15.0)
    table.q[(*s, up_up)] = 5.0
    agent = QLearningAgent(greedy_params(), table, np.random.default_rng(0), learning=True)
    agent.reset(1.0, 15.62)
    out = agent.decide(15.0, 15.0, 2)
    assert (out.w_lec, out.w_cv, out.speed_pwm) == (1.0, 0.0, 15.62)
    table.q[(*D.state_index(0.5, 15.6, 15.0, 15.0), up_up)] = 5.0
    agent.reset(0.5, 15.6)
    out = agent.decide(15.0, 15.0, 2)
    assert (out.w_lec, out.w_cv, out.speed_pwm) == (0.55, 0.45, 15.601)


def test_alpha_decays_within_a_run_and_epsilon_schedule() -> None:
    p = QLearningParams(
        alpha=0.1, alpha_decay=0.01, alpha_min=0.02, epsilon_start=1.0, epsilon_end=0.1, epsilon_decay_steps=100
    )
    agent = QLearningAgent(p, QTable.zeros(), np.random.default_rng(0), learning=True)
    assert agent.alpha() == pytest.approx(0.1) and agent.epsilon() == pytest.approx(1.0)
    for _ in range(101):
        agent.decide(15.0, 15.0, 2)
    assert agent.run_updates == 100
    assert agent.alpha() == pytest.approx(0.1 / 2.0)
    assert agent.epsilon() == pytest.approx(0.1)
    agent.reset()
    assert agent.alpha() == pytest.approx(0.1) and agent.epsilon() == pytest.approx(1.0)
    assert agent.updates == 100  # lifetime counter survives a reset


def test_params_validation() -> None:
    with pytest.raises(ValidationError):
        QLearningParams(gamma=1.5)
    with pytest.raises(ValidationError):
        QLearningParams(reward_speed_curve=[(15.6, 0.0), (15.58, 1.0)])
    with pytest.raises(ValidationError):
        QLearningParams(unknown=1)  # type: ignore[call-arg]


# ----- exploitation -------------------------------------------------------------------------------------------------


def test_greedy_ignores_untried_actions_in_a_visited_state() -> None:
    table = QTable.zeros()
    s = D.state_index(0.5, 15.60, 15.0, 15.0)
    down_down = D.actions.index((-0.05, -0.001))
    table.q[(*s, down_down)] = -1.0  # tried and bad, but the only tried action
    table.visits[(*s, down_down)] = 3
    agent = QLearningAgent(QLearningParams(), table, np.random.default_rng(0), learning=False)
    out = agent.decide(15.0, 15.0, 2)
    assert (out.w_lec, out.speed_pwm) == (0.45, 15.599)
    assert int(table.visits.sum()) == 3  # exploitation never writes


@pytest.mark.parametrize(
    ("rule", "expected"), [("hold", (0.5, 15.60)), ("cautious", (0.45, 15.599)), ("nearest", (0.55, 15.601))]
)
def test_unvisited_state_rules(rule: str, expected: tuple[float, float]) -> None:
    table = QTable.zeros()
    up_up = D.actions.index((0.05, 0.001))
    neighbour = D.state_index(0.5, 15.60, 16.0, 15.0)  # θ_L one step away from the query
    far = D.state_index(0.5, 15.60, 10.0, 10.0)
    table.q[(*neighbour, up_up)] = 1.0
    table.visits[(*neighbour, up_up)] = 1
    table.visits[(*far, NOP)] = 1
    agent = QLearningAgent(QLearningParams(unvisited_rule=rule), table, np.random.default_rng(0), learning=False)
    out = agent.decide(15.0, 15.0, 2)
    assert (out.w_lec, out.speed_pwm) == expected


def test_nearest_state_borrows_across_weights_and_speeds() -> None:
    """Only a state at another (W_L, ν) was visited: `nearest` (same W_L, ν only) holds, `nearest_state` borrows."""
    table = QTable.zeros()
    up_up = D.actions.index((0.05, 0.001))
    other = D.state_index(0.6, 15.605, 15.0, 15.0)  # 2 W_L steps and 5 ν steps from the query
    far = D.state_index(0.0, 15.58, 10.0, 10.0)
    table.q[(*other, up_up)] = 1.0
    table.visits[(*other, up_up)] = 1
    table.visits[(*far, NOP)] = 1
    for rule, expected in (("nearest", (0.5, 15.60)), ("nearest_state", (0.55, 15.601))):
        agent = QLearningAgent(QLearningParams(unvisited_rule=rule), table, np.random.default_rng(0), learning=False)
        agent.reset(0.5, 15.60)
        out = agent.decide(15.0, 15.0, 2)
        assert (out.w_lec, out.speed_pwm) == expected, rule


# ----- learning demonstrably changes decisions ------------------------------------------------------------------


class ToyTrack:
    """A synthetic MDP over the paper's state: straight (θ_L=15, θ_C=15) and curve (θ_L=17, θ_C=20) segments.

    Straight: both lanes always. Curve: both lanes if W_L <= 0.6, one lane if W_L <= 0.8, else off track; speed above
    15.61 % in a curve costs a lane. So the best policy leans on the CV in curves and speeds up on straights.
    """

    def __init__(self, segment_len: int = 15) -> None:
        self.segment_len = segment_len
        self.t = 0

    def observe(self) -> tuple[float, float]:
        curve = (self.t // self.segment_len) % 2 == 1
        return (17.0, 20.0) if curve else (15.0, 15.0)

    def lanes(self, w_lec: float, speed_pwm: float) -> int:
        _, theta_cv = self.observe()
        if theta_cv == 15.0:
            return 2
        lanes = 2 if w_lec <= 0.6 + 1e-9 else (1 if w_lec <= 0.8 + 1e-9 else 0)
        if speed_pwm > 15.61 + 1e-9:
            lanes = max(0, lanes - 1)
        return lanes


def run_episode(agent: QLearningAgent, track: ToyTrack, steps: int, w0: float, nu0: float) -> tuple[float, int]:
    """Drive `steps` cycles; returns (total reward-like score, off-track cycles). Lanes seen result from the command."""
    agent.reset(w0, nu0)
    track.t = 0
    lanes = 2
    score, off = 0.0, 0
    for _ in range(steps):
        theta_lec, theta_cv = track.observe()
        out = agent.decide(theta_lec, theta_cv, lanes)
        track.t += 1
        lanes = track.lanes(out.w_lec, out.speed_pwm)
        t_hat = {2: 0.0, 1: 0.5, 0: 10.0}[lanes]
        score += (out.speed_pwm - 15.58) * (1 - t_hat)
        off += lanes == 0
    return score, off


def train(table: QTable, episodes: int, steps: int, seed: int) -> QLearningAgent:
    rng = np.random.default_rng(seed)
    agent = QLearningAgent(QLearningParams(epsilon_decay_steps=steps), table, rng, learning=True)
    track = ToyTrack()
    for _ in range(episodes):
        w0 = float(rng.choice(D.w_levels))
        nu0 = float(rng.choice(D.nu_levels))
        run_episode(agent, track, steps, w0, nu0)
    return agent


@pytest.fixture(scope="module")
def trained_table() -> QTable:
    table = QTable.zeros()
    train(table, episodes=60, steps=300, seed=7)
    return table


# A small MDP with a known optimum. Grid: W_L in 5 levels, nu in 3, one theta cell per segment. The segment
# (straight / curve) persists with probability STAY each cycle. Straight: both lanes iff W_L >= 0.75 (the LEC is
# better there); curve: both lanes iff W_L <= 0.5, one iff W_L <= 0.75, else off track, and nu above 15.60 costs a
# lane. Value iteration on the exact model gives Q*; tabular Q-learning through the agent must reach its policy.
SMALL = Discretisation(
    w_levels=(0.0, 0.25, 0.5, 0.75, 1.0),
    nu_levels=(15.58, 15.60, 15.62),
    theta_lec_levels=(15.0, 17.0),
    theta_cv_levels=(15.0, 20.0),
    actions=tuple((dw, dn) for dw in (0.25, -0.25, 0.0) for dn in (0.02, -0.02, 0.0)),
)
STAY = 0.8
SEGMENT_OBS = ((15.0, 15.0), (17.0, 20.0))  # (theta_L, theta_C) per segment
T_HAT = {2: 0.0, 1: 0.5, 0: 10.0}


def small_lanes(w_lec: float, speed_pwm: float, segment: int) -> int:
    if segment == 0:
        return 2 if w_lec >= 0.75 - 1e-9 else 1
    lanes = 2 if w_lec <= 0.5 + 1e-9 else (1 if w_lec <= 0.75 + 1e-9 else 0)
    return max(0, lanes - 1) if speed_pwm > 15.60 + 1e-9 else lanes


def small_model_backup(values: np.ndarray, policy: np.ndarray | None, gamma: float = 0.4) -> np.ndarray:
    """One Bellman backup on the exact model: Q (5, 3, 2, 9) from V (5, 3, 2), or V^pi if a policy is given."""
    speed = {nu: 0.65 * (nu - 15.58) / 0.04 for nu in SMALL.nu_levels}  # the agent's default reward curve
    steps = SMALL.action_steps()
    q = np.zeros((5, 3, 2, 9))
    for iw, inu, seg, a in np.ndindex(q.shape):
        dw, dn = steps[a]
        w2, n2 = min(4, max(0, iw + dw)), min(2, max(0, inu + dn))
        w, nu = SMALL.w_levels[w2], SMALL.nu_levels[n2]
        for seg2, prob in ((seg, STAY), (1 - seg, 1 - STAY)):
            r = speed[nu] * (1 - T_HAT[small_lanes(w, nu, seg2)])
            q[iw, inu, seg, a] += prob * (r + gamma * values[w2, n2, seg2])
    if policy is None:
        return q
    return np.take_along_axis(q, policy[..., None], axis=-1)[..., 0]


def train_small(seed: int, steps: int) -> QTable:
    rng = np.random.default_rng(seed)
    table = QTable.zeros(SMALL)
    params = QLearningParams(alpha=0.5, alpha_decay=0.001, alpha_min=0.05, epsilon_end=0.3, epsilon_decay_steps=5000)
    agent = QLearningAgent(params, table, rng, learning=True)
    segment, lanes = 0, 2
    for _ in range(steps):
        out = agent.decide(*SEGMENT_OBS[segment], lanes)
        segment = segment if rng.random() < STAY else 1 - segment
        lanes = small_lanes(out.w_lec, out.speed_pwm, segment)
    return table


def policy_of(table: QTable) -> np.ndarray:
    greedy = table.greedy_actions()
    policy = np.stack([greedy[:, :, 0, 0], greedy[:, :, 1, 1]], axis=2).astype(np.int64)
    return np.where(policy < 0, SMALL.nop_action, policy)


def test_learning_reaches_the_optimal_policy_of_a_small_mdp() -> None:
    v_star = np.zeros((5, 3, 2))
    for _ in range(100):
        v_star = small_model_backup(v_star, None).max(axis=-1)

    def value(policy: np.ndarray) -> np.ndarray:
        v = np.zeros((5, 3, 2))
        for _ in range(100):
            v = small_model_backup(v, policy)
        return v

    untrained = policy_of(QTable.zeros(SMALL))
    trained = policy_of(train_small(seed=0, steps=20_000))
    v_untrained, v_trained = value(untrained), value(trained)
    assert (trained != untrained).sum() >= 20  # of 30 states: learning changed the greedy decisions
    assert v_trained.mean() > v_untrained.mean() + 0.8  # holding (the untrained table) leaves the track in curves
    assert v_trained.mean() >= v_star.mean() - 0.02  # and the learned policy is (near) optimal
    assert (v_star - v_trained).max() < 0.25


def test_learning_on_the_paper_grid_speeds_up_where_speed_is_free() -> None:
    """A bandit on the paper's grid: both lanes always, so r grows with nu; the learned policy raises nu."""
    rng = np.random.default_rng(0)
    table = QTable.zeros()
    agent = QLearningAgent(QLearningParams(epsilon_decay_steps=300), table, rng, learning=True)
    for _ in range(60):
        agent.reset(float(rng.choice(D.w_levels)), float(rng.choice(D.nu_levels)))
        for _ in range(300):
            agent.decide(15.0, 15.0, 2)
    steps = D.action_steps()
    dnu = np.array([step[1] for step in steps])
    visited = table.visited_states()
    assert (dnu[table.greedy_actions()[visited]] > 0).mean() > 0.65
    # Where both were tried, speeding up is valued above slowing down (same W_L step).
    ups, wins = 0, 0
    for dw in (1, -1, 0):
        up, down = steps.index((dw, 1)), steps.index((dw, -1))
        both = (table.visits[..., up] > 0) & (table.visits[..., down] > 0)
        ups += int(both.sum())
        wins += int((table.q[..., up] > table.q[..., down])[both].sum())
    assert ups > 100 and wins / ups > 0.7
    finals = []
    for t in (table, QTable.zeros()):
        greedy = QLearningAgent(QLearningParams(), t, np.random.default_rng(0), learning=False)
        greedy.reset(0.5, 15.60)
        for _ in range(60):
            out = greedy.decide(15.0, 15.0, 2)
        finals.append(out.speed_pwm)
    assert finals[1] == 15.60  # untrained: hold
    assert finals[0] > 15.60


def test_what_is_written_is_what_is_read(trained_table: QTable) -> None:
    """The original bug: updates under one key, reads under another. Here every greedy read hits the learned row."""
    agent = QLearningAgent(QLearningParams(), trained_table, np.random.default_rng(0), learning=False)
    visited = np.argwhere(trained_table.visited_states())
    assert len(visited) > 100
    changed = 0
    for iw, inu, ithl, ithc in visited[:: max(1, len(visited) // 200)]:
        w, nu, thl, thc = D.state_values((iw, inu, ithl, ithc))
        agent.reset(w, nu)
        out = agent.decide(thl, thc, 2)
        tried = trained_table.visits[iw, inu, ithl, ithc] > 0
        row = np.where(tried, trained_table.q[iw, inu, ithl, ithc], -np.inf)
        dw, dnu = D.action_steps()[int(np.argmax(row))]
        exp_w = D.w_levels[min(20, max(0, iw + dw))]
        exp_nu = D.nu_levels[min(40, max(0, inu + dnu))]
        assert (out.w_lec, out.speed_pwm) == (exp_w, exp_nu)
        changed += (out.w_lec, out.speed_pwm) != (w, nu)
    assert changed > 0  # and the learned action is not just NOP everywhere


def test_warm_up_builds_the_greedy_table_once_and_changes_no_decision(
    trained_table: QTable, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The RL actor warms its agent before it serves (the greedy table was built inside a run's first cycle):
    afterwards no decision builds it again, and the decisions and the agent's state are those of a cold agent."""
    cold = QLearningAgent(QLearningParams(), trained_table, np.random.default_rng(0), learning=False)
    warm = QLearningAgent(QLearningParams(), trained_table, np.random.default_rng(0), learning=False)
    warm.warm_up()
    assert warm.state() == cold.state()

    def built_again() -> np.ndarray:
        raise AssertionError("a decision built the greedy table again")

    monkeypatch.setattr(warm, "_build_greedy_cache", built_again)
    for theta_lec, theta_cv, lanes in [(15.0, 15.0, 2), (12.0, 18.0, 1), (18.0, 12.0, 0), (15.5, 14.5, 2)] * 5:
        assert warm.decide(theta_lec, theta_cv, lanes) == cold.decide(theta_lec, theta_cv, lanes)
    assert warm.state() == cold.state() and warm.unvisited_decisions == cold.unvisited_decisions


# ----- files ---------------------------------------------------------------------------------------------------


def test_save_load_round_trip_preserves_greedy_decisions(trained_table: QTable, tmp_path: Path) -> None:
    path = tmp_path / "sub" / "q.npz"
    save_qtable(path, trained_table)
    assert [p.name for p in path.parent.iterdir()] == ["q.npz"]  # no temp file left behind
    loaded = load_qtable(path)
    np.testing.assert_array_equal(loaded.q, trained_table.q)
    np.testing.assert_array_equal(loaded.visits, trained_table.visits)
    a = QLearningAgent(QLearningParams(), trained_table, np.random.default_rng(0), learning=False)
    b = QLearningAgent(QLearningParams(), loaded, np.random.default_rng(0), learning=False)
    track_a, track_b = ToyTrack(), ToyTrack()
    assert run_episode(a, track_a, 100, 0.5, 15.6) == run_episode(b, track_b, 100, 0.5, 15.6)


def test_wrong_discretisation_refused(tmp_path: Path) -> None:
    other = Discretisation(
        w_levels=D.w_levels,
        nu_levels=tuple(round(15.58 + 0.001 * i, 3) for i in range(51)),  # up to 15.63 like the original code
        theta_lec_levels=D.theta_lec_levels,
        theta_cv_levels=D.theta_cv_levels,
        actions=D.actions,
    )
    path = tmp_path / "other.npz"
    save_qtable(path, QTable.zeros(other))
    with pytest.raises(UserError, match="another discretisation") as err:
        load_qtable(path)
    assert str(path) in str(err.value)
    assert load_qtable(path, other).q.shape == other.shape


def test_wrong_shape_refused(tmp_path: Path) -> None:
    path = tmp_path / "shape.npz"
    arrays = D.arrays()
    np.savez(
        path,
        **arrays,
        q=np.zeros((21, 41, 11, 3, 8)),
        visits=np.zeros((21, 41, 11, 3, 8), dtype=np.int64),
        format_version=np.asarray(1),
    )
    with pytest.raises(UserError, match="shape"):
        load_qtable(path)


def test_truncated_and_corrupt_files_refused(trained_table: QTable, tmp_path: Path) -> None:
    good = tmp_path / "good.npz"
    save_qtable(good, trained_table)
    data = good.read_bytes()
    for name, content in [
        ("half.npz", data[: len(data) // 2]),
        ("tail.npz", data[:-40]),
        ("junk.npz", b"not a zip file at all"),
        ("empty.npz", b""),
    ]:
        bad = tmp_path / name
        bad.write_bytes(content)
        with pytest.raises(UserError) as err:
            load_qtable(bad)
        assert str(bad) in str(err.value)
    with pytest.raises(UserError, match="not found"):
        load_qtable(tmp_path / "missing.npz")


def test_pickled_and_incomplete_files_refused(tmp_path: Path) -> None:
    pickled = tmp_path / "pickled.npz"
    np.savez(
        pickled, **D.arrays(), q=np.array([{"x": 1}], dtype=object), visits=np.zeros(1), format_version=np.asarray(1)
    )
    with pytest.raises(UserError, match="corrupt"):
        load_qtable(pickled)
    partial = tmp_path / "partial.npz"
    np.savez(partial, q=np.zeros(D.shape))
    with pytest.raises(UserError, match="missing array"):
        load_qtable(partial)
    nan = tmp_path / "nan.npz"
    q = np.zeros(D.shape)
    q[0, 0, 0, 0, 0] = np.nan
    np.savez(nan, **D.arrays(), q=q, visits=np.zeros(D.shape, dtype=np.int64), format_version=np.asarray(1))
    with pytest.raises(UserError, match="non-finite"):
        load_qtable(nan)


# ----- moving the agent ------------------------------------------------------------------------------------------


def test_state_moves_to_another_agent_mid_run() -> None:
    table_a = QTable.zeros()
    a = QLearningAgent(greedy_params(), table_a, np.random.default_rng(0), learning=True)
    table_a.q[(*D.state_index(0.5, 15.6, 15.0, 15.0), 0)] = 1.0
    table_a.q[(*D.state_index(0.55, 15.601, 17.0, 20.0), 4)] = 1.0  # no tie next: the RNG does not travel
    a.decide(15.0, 15.0, 2)
    wire = json.loads(json.dumps(a.state()))  # plain types only
    table_b = table_a.copy()
    b = QLearningAgent(greedy_params(), table_b, np.random.default_rng(99), learning=False)
    b.load_state(wire)
    assert b.learning and (b.w_lec, b.speed_pwm) == (a.w_lec, a.speed_pwm)
    out_a = a.decide(17.0, 20.0, 1)
    out_b = b.decide(17.0, 20.0, 1)
    assert out_a == out_b
    np.testing.assert_array_equal(table_a.q, table_b.q)  # the pending update landed identically
    assert b.updates == a.updates == 1
    with pytest.raises(ValueError):
        b.load_state({**wire, "w_index": 99})
    with pytest.raises(ValueError):
        b.load_state({**wire, "shape": [1, 2, 3, 4, 5]})
    with pytest.raises(ValueError):
        b.load_state({"w_index": 1})


# ----- reports --------------------------------------------------------------------------------------------------


def test_report_tables_and_coverage() -> None:
    records = [
        {"w_lec": 0.95, "w_cv": 0.05, "theta_lec": 15.2, "theta_cv": 15.0, "segment": "straight"},
        {"w_lec": 0.95, "w_cv": 0.05, "theta_lec": 14.9, "theta_cv": 15.0, "segment": "straight"},
        {"w_lec": 0.9, "w_cv": 0.1, "theta_lec": 16.0, "theta_cv": 15.0, "segment": "straight"},
        {"w_lec": 0.8, "w_cv": 0.2, "theta_lec": 18.0, "theta_cv": 20.0, "segment": "in_curve"},
        {"w_lec": 0.0, "w_cv": 1.0, "theta_lec": 18.0, "theta_cv": 15.0, "segment": "in_curve", "stop": True},
    ]
    rows = segment_weights(records)
    assert [(r.segment, r.w_lec, r.w_cv, r.cycles) for r in rows] == [
        ("straight", 0.95, 0.05, 3),
        ("in_curve", 0.8, 0.2, 1),
    ]
    assert rows[0].share == pytest.approx(2 / 3)
    grid = weights_over_steering(records)
    assert grid[(15.0, 15.0)] == (0.95, 0.05)
    assert grid[(20.0, 18.0)] == (0.8, 0.2)
    assert grid[(15.0, 18.0)] is None  # only a stop cycle fell there
    text = format_steering_table(grid)
    assert "0.80/0.20" in text and text.count("-") > 20
    assert "straight | 0.95 | 0.05 | 67%" in format_segment_table(rows)
    table = QTable.zeros()
    table.visits[0, 0, 0, 0, :3] = 1
    cov = coverage(table)
    assert (cov.visited_pairs, cov.visited_states) == (3, 1)
    assert cov.fraction == pytest.approx(3 / table.visits.size)


# ----- the set speed as DW's ceiling nu_MAX ------------------------------------------------------------------------


def test_speed_ceiling_bounds_the_agents_nu_and_its_state() -> None:
    """Greedy 'faster' everywhere: ν climbs to the ceiling and stays there; the state ν is the ν returned."""
    table = QTable.zeros()
    faster = next(i for i, (dw, dnu) in enumerate(D.action_steps()) if dw == 0 and dnu > 0)
    table.q[..., faster] = 1.0
    table.visits[..., faster] = 1
    agent = QLearningAgent(QLearningParams(), table, np.random.default_rng(0), learning=False)
    agent.set_speed_ceiling(15.605)
    agent.reset(speed_pwm=15.60)
    seen = [agent.decide(15.0, 15.0, 2).speed_pwm for _ in range(20)]
    assert seen[0] == pytest.approx(15.601) and max(seen) == pytest.approx(15.605) == agent.speed_pwm
    agent.reset(speed_pwm=15.62)  # a start above the ceiling is clipped to it
    assert agent.speed_pwm == pytest.approx(15.605) == agent.speed_ceiling_pwm
    agent.set_speed_ceiling(None)  # the whole band
    assert max(agent.decide(15.0, 15.0, 2).speed_pwm for _ in range(30)) == pytest.approx(D.nu_levels[-1])


def test_ceiling_travels_with_the_agent_state() -> None:
    a = QLearningAgent(QLearningParams(), QTable.zeros(), np.random.default_rng(0), learning=False)
    a.set_speed_ceiling(15.59)
    b = QLearningAgent(QLearningParams(), QTable.zeros(), np.random.default_rng(0), learning=False)
    b.load_state(json.loads(json.dumps(a.state())))
    assert b.speed_ceiling_pwm == pytest.approx(15.59)
    bad = {**a.state(), "nu_max_index": 99}
    with pytest.raises(ValueError, match="out of range"):
        b.load_state(bad)


def test_unvisited_decisions_are_counted() -> None:
    table = QTable.zeros()
    state = (D.w_index(0.5), D.nu_index(15.60), D.theta_lec_index(15.0), D.theta_cv_index(15.0))
    table.visits[(*state, D.nop_action)] = 1
    agent = QLearningAgent(QLearningParams(), table, np.random.default_rng(0), learning=False)
    agent.reset(0.5, 15.60)
    agent.decide(15.0, 15.0, 2)  # visited
    agent.decide(10.0, 20.0, 1)  # never updated
    assert (agent.decisions, agent.unvisited_decisions) == (2, 1)
