"""Exploration (paper section 'Exploration'): ε-greedy Q-learning runs of the dynamic-weighted strategy in the
lockstep simulator.

Each run: a fresh World at a seeded random arc length, the agent back at W_L = 0.5 (W_C = 0.5), learning, the DW
pipeline charged the paper's pipeline time for dw, exactly `steps` decisions, then `agent.finish(lane_count)`.

Episode rule (the paper gives none): when the OpenCV controller sees no lane (its STOP) or the world reports that
the car left the track, the action that led there gets a terminal update with t̂ = 10 (no bootstrap). While no lane
is seen the car stands at STOP and the agent makes no decision (nothing it does then affects the car); once lanes
are seen again (the supervisor put the car back, or it stopped within sight of them) it resumes from its current
W_L and ν, without bootstrapping across the gap. Those waiting cycles do not count as decisions. Stall
interventions (the car stopped at ν = 15.58 % for 2 s and was nudged on) are not terminal: their reward, 0, already
says "no progress". See docs/strategies.md.

Exploration drives what it credits: the agent has no ceiling but the grid's (the whole throttle band
[15.58, 15.62] %), the strategy applies its ν unchanged, and every decision's ν is checked against the throttle the
lockstep applied that cycle; a difference (a cap anywhere on the path) stops exploration with ThrottleMismatch,
because the reward r = ν·(1 − t̂) would credit a speed the car did not drive.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from deepnncar.build import build_cycle, build_world
from deepnncar.config import Config
from deepnncar.cycle import LocalControllers, SteeringModel
from deepnncar.decision import RlOutput
from deepnncar.lab.lockstep import CycleRecord, build_lockstep
from deepnncar.rl.agent import QLearningAgent, QLearningParams
from deepnncar.rl.qtable import QTable
from deepnncar.rl.report import Coverage, coverage
from deepnncar.sim.world import World

EXPLORE_STRATEGY = "dw"
# Bound on a run's simulated time (s per decision, plus slack): a decision takes one ~0.13 s cycle, and waiting for
# the supervisor after leaving the track takes a few seconds, so this only stops a run that can never finish.
MAX_SIM_S_PER_STEP = 1.0
MAX_SIM_SLACK_S = 60.0
THROTTLE_ATOL = 1e-9  # duty %: the applied throttle is the agent's ν itself, not an approximation of it


@dataclass
class RunStats:
    """One exploration run."""

    start_s: float  # arc length the run started at, m
    world_seed: int
    rewards: np.ndarray  # reward credited to each decision, r = ν·(1 − t̂), ν in m/s
    decisions: int
    updates: int  # Bellman updates in this run
    episodes_ended: int  # no lane seen or left the track (terminal updates)
    world_out_of_track: int  # the world's out-of-track count (respawns by the supervisor)
    interventions: int  # stall interventions by the supervisor
    waiting_cycles: int  # cycles at STOP with no lane seen (no decision)
    credited_nu_pwm: np.ndarray  # ν of each decision, duty % (what its reward is computed from)
    applied_throttle_pwm: np.ndarray  # throttle the lockstep applied in the cycle of each decision, duty %
    sim_time_s: float
    coverage: Coverage  # of the whole table after this run

    @property
    def total_reward(self) -> float:
        return float(self.rewards.sum())


@dataclass
class ExploreResult:
    table: QTable
    runs: list[RunStats] = field(default_factory=list)
    updates: int = 0  # Bellman updates over all runs

    def returns(self) -> list[float]:
        """Sum of rewards per run (undiscounted)."""
        return [r.total_reward for r in self.runs]

    def moving_reward(self, window: int = 50) -> list[np.ndarray]:
        """Trailing mean of the reward per decision step, one array per run (shorter windows at the start)."""
        return [_trailing_mean(r.rewards, window) for r in self.runs]

    def out_of_track(self) -> list[int]:
        """Episodes ended by no lane seen or leaving the track, per run."""
        return [r.episodes_ended for r in self.runs]


def _trailing_mean(values: np.ndarray, window: int) -> np.ndarray:
    if values.size == 0:
        return values.astype(np.float64)
    c = np.cumsum(np.insert(values.astype(np.float64), 0, 0.0))
    idx = np.arange(1, values.size + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


class ThrottleMismatch(RuntimeError):
    """The car drove a throttle other than the ν the agent is credited for."""


class _RunComplete(Exception):
    """Raised from the lockstep callback after the run's last decision (Lockstep.run has no cycle limit)."""


class EpisodeAgent:
    """The cycle's RL agent during exploration: the learning agent plus the episode rule in the module doc.

    `left_track` tells whether the world counted an out-of-track event since it was last asked.
    """

    def __init__(self, agent: QLearningAgent, left_track: Callable[[], bool]) -> None:
        self.agent = agent
        self.left_track = left_track
        self.rewards: list[float] = []
        self.pending = False  # the last decision awaits its reward
        self.episodes_ended = 0
        self.waiting_cycles = 0

    def decide(self, theta_lec: float, theta_cv: float, lane_count: int) -> RlOutput:
        if self.left_track() and self.pending:
            self.end_episode(0)
        if lane_count <= 0:
            if self.pending:
                self.end_episode(0)
            self.waiting_cycles += 1
            return self.hold()
        if self.pending:
            self.rewards.append(self.agent.reward(lane_count))
        out = self.agent.decide(theta_lec, theta_cv, lane_count)
        self.pending = True
        return out

    def end_episode(self, lane_count: int) -> None:
        """Terminal update of the pending decision with the lanes seen now."""
        self.rewards.append(self.agent.reward(lane_count))
        self.agent.finish(lane_count)
        self.pending = False
        if lane_count <= 0:
            self.episodes_ended += 1

    def hold(self) -> RlOutput:
        w = self.agent.w_lec
        return RlOutput(w_lec=w, w_cv=round(1.0 - w, 10), speed_pwm=self.agent.speed_pwm)


def exploration_params(cfg: Config) -> QLearningParams:
    """The configured agent parameters, rewarding speed through the simulated car's throttle curve."""
    data = cfg.rl.agent.model_dump()
    data["reward_speed_curve"] = [list(p) for p in cfg.sim.vehicle.throttle_curve]
    return QLearningParams.model_validate(data)


def run_config(cfg: Config, track: str, world_seed: int) -> Config:
    run = cfg.run.model_copy(update={"strategy": EXPLORE_STRATEGY, "track": track, "seed": world_seed})
    return cfg.model_copy(update={"run": run})


def _world_counter(world: World) -> Callable[[], bool]:
    seen = [world.truth().out_of_track]

    def left_track() -> bool:
        now = world.truth().out_of_track
        left = now > seen[0]
        seen[0] = now
        return left

    return left_track


def explore(
    cfg: Config,
    track: str,
    runs: int,
    steps: int,
    seed: int,
    lec: SteeringModel,
    table: QTable | None = None,
    progress: bool = True,
) -> ExploreResult:
    """`runs` exploration runs of `steps` decisions each on `track`; learns into `table` (a copy; zeros if None).

    Seeded: start positions and ε-greedy choices come from `seed`; run i's world (camera noise) uses seed + i.
    """
    from tqdm import tqdm

    if runs < 1 or steps < 1:
        raise ValueError(f"runs and steps must be >= 1, got {runs}, {steps}")
    table = QTable.zeros() if table is None else table.copy()
    start_rng, agent_rng = np.random.default_rng(seed).spawn(2)
    agent = QLearningAgent(exploration_params(cfg), table, agent_rng, learning=True)
    result = ExploreResult(table=table)
    with tqdm(total=runs * steps, unit="step", desc="explore", disable=not progress) as bar:
        for i in range(runs):
            bar.set_postfix_str(f"run {i + 1}/{runs}")
            stats = _one_run(cfg, track, seed + i, start_rng, agent, lec, steps, bar.update)
            result.runs.append(stats)
            result.updates += stats.updates
            bar.set_postfix_str(f"run {i + 1}/{runs} coverage {stats.coverage.fraction:.1%}")
    return result


def _one_run(
    cfg: Config,
    track: str,
    world_seed: int,
    start_rng: np.random.Generator,
    agent: QLearningAgent,
    lec: SteeringModel,
    steps: int,
    advance: Callable[[int], object],
) -> RunStats:
    rcfg = run_config(cfg, track, world_seed)
    world = build_world(rcfg)
    start_s = float(start_rng.uniform(0.0, world.track.length_m))
    world.reset(start_s)
    agent.reset(w_lec=agent.params.w_lec_initial)
    episode = EpisodeAgent(agent, _world_counter(world))
    cycle = build_cycle(rcfg, lec=lec, agent=episode)
    lockstep = build_lockstep(rcfg, world, cycle)
    done = [0]
    credited: list[float] = []
    applied: list[float] = []
    neutral = cfg.actuation.neutral_throttle_duty

    def on_cycle(record: CycleRecord) -> None:
        n = agent.run_steps
        if n > done[0]:  # a decision this cycle: its ν must be what the car drove
            drove = neutral if record.command.stop else cycle.speed_pwm
            credited.append(agent.speed_pwm)
            applied.append(drove)
            if abs(drove - agent.speed_pwm) > THROTTLE_ATOL:
                raise ThrottleMismatch(
                    f"decision {n} of run seed {world_seed}: the agent's ν is {agent.speed_pwm:.3f} % but the car "
                    f"drove {drove:.3f} %; the reward would credit a speed never driven"
                )
            advance(n - done[0])
            done[0] = n
        if n >= steps:
            raise _RunComplete

    t0 = world.time_s
    with contextlib.suppress(_RunComplete):
        lockstep.run(None, MAX_SIM_S_PER_STEP * steps + MAX_SIM_SLACK_S, on_cycle, keep_records=False)
    if episode.pending:  # the last decision is credited with the lanes its command led to
        assert isinstance(cycle.controllers, LocalControllers)
        episode.end_episode(cycle.controllers.detector.steer(world.render()).lane_count)
    truth = world.truth()
    return RunStats(
        start_s=start_s,
        world_seed=world_seed,
        rewards=np.asarray(episode.rewards, dtype=np.float64),
        decisions=agent.run_steps,
        updates=agent.run_updates,
        episodes_ended=episode.episodes_ended,
        world_out_of_track=truth.out_of_track,
        interventions=truth.interventions,
        waiting_cycles=episode.waiting_cycles,
        credited_nu_pwm=np.asarray(credited, dtype=np.float64),
        applied_throttle_pwm=np.asarray(applied, dtype=np.float64),
        sim_time_s=world.time_s - t0,
        coverage=coverage(agent.table),
    )
