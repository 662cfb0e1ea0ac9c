"""Build the pure components of a run from its config (shared by eval, explore, collect, the Gymnasium env and the
actors, so every path constructs them the same way)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from deepnncar.config import Config, resolve_track
from deepnncar.cycle import Cycle, LocalControllers
from deepnncar.lane_detection import LaneDetector
from deepnncar.sim.latency import ConstantPipelineTime, PipelineTimeSampler, sampler_from
from deepnncar.sim.track import Track, load_track
from deepnncar.sim.world import World
from deepnncar.speed import SpeedEstimator, estimator_from
from deepnncar.strategies import STRATEGY_CONTROLLERS, make_strategy

if TYPE_CHECKING:
    from deepnncar.lec.inference import LecModel
    from deepnncar.rl.agent import QLearningAgent


def speed_estimator(cfg: Config) -> SpeedEstimator:
    return estimator_from(cfg.opto)


def load_lec(cfg: Config) -> LecModel:
    from deepnncar.lec.inference import LecModel

    return LecModel.load(Path(cfg.lec.model), backend=cfg.lec.backend)


def load_agent(cfg: Config, learning: bool = False, seed: int = 0) -> QLearningAgent:
    import numpy as np

    from deepnncar.rl.agent import QLearningAgent
    from deepnncar.rl.qtable import load_qtable

    table = load_qtable(Path(cfg.rl.qtable))
    agent = QLearningAgent(cfg.rl.agent, table, np.random.default_rng(seed), learning=learning)
    # The supervisor's set speed is DW's ceiling ν_MAX; the agent starts where exploration runs start (below it).
    agent.set_speed_ceiling(cfg.actuation.speed_to_duty(cfg.run.speed_mps))
    agent.reset()
    return agent


def build_cycle(cfg: Config, lec: object | None = None, agent: object | None = None) -> Cycle:
    """The strategy's cycle over in-process controllers; the LEC model and RL agent are loaded from config unless
    given. The LEC is first told the set speed, as on the car."""
    needs = STRATEGY_CONTROLLERS[cfg.run.strategy]
    if "lec" in needs and lec is None:
        lec = load_lec(cfg)
    if "rl" in needs and agent is None:
        agent = load_agent(cfg)
    controllers = LocalControllers(
        LaneDetector(cfg.lane_detection),
        lec=lec if "lec" in needs else None,  # type: ignore[arg-type]
        agent=agent if "rl" in needs else None,  # type: ignore[arg-type]
    )
    return Cycle(make_strategy(cfg), controllers, cfg.actuation.speed_to_duty(cfg.run.speed_mps), needs)


def build_world(cfg: Config, track: Track | None = None) -> World:
    return World(track or load_track(resolve_track(cfg.run.track)), cfg.sim, seed=cfg.run.seed)


def pipeline_time_sampler(cfg: Config, seed: int | None = None) -> PipelineTimeSampler | ConstantPipelineTime:
    """The strategy's T_R per cycle: replayed from the real car's log, or the constant of pipeline_time_ms."""
    return sampler_from(cfg.lockstep, cfg.run.strategy, cfg.run.seed if seed is None else seed)
