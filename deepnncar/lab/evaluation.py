"""Lockstep evaluation runs (`deepnncar eval`): one run per (strategy, speed, track), and its metrics."""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from deepnncar.build import build_cycle, build_world
from deepnncar.config import Config
from deepnncar.lab.lockstep import CycleRecord, LockstepResult, build_lockstep
from deepnncar.stats import rms_rate

SLOWEST_LAP_SPEED_MPS = 0.1  # bounds a run's simulated time when the car barely moves


@dataclass(frozen=True)
class RunSpec:
    strategy: str
    speed_mps: float
    track: str
    laps: int


def run_config(base: Config, spec: RunSpec) -> Config:
    run = base.run.model_copy(update={"strategy": spec.strategy, "speed_mps": spec.speed_mps, "track": spec.track})
    return base.model_copy(update={"run": run})


def max_sim_time_s(track_length_m: float, spec: RunSpec) -> float:
    return 3.0 * spec.laps * track_length_m / max(spec.speed_mps, SLOWEST_LAP_SPEED_MPS) + 60.0


def evaluate(
    base: Config,
    spec: RunSpec,
    lec: object | None = None,
    agent: object | None = None,
    on_cycle: Callable[[CycleRecord], None] | None = None,
) -> tuple[dict[str, Any], LockstepResult]:
    cfg = run_config(base, spec)
    world = build_world(cfg)
    lockstep = build_lockstep(cfg, world, build_cycle(cfg, lec=lec, agent=agent))
    result = lockstep.run(spec.laps, max_sim_time_s(world.track.length_m, spec), on_cycle)
    return metrics(cfg, spec, result), result


def switches(records: list[CycleRecord]) -> int:
    """How often the controller in charge changed (the command's source)."""
    sources = [r.command.source for r in records]
    return sum(1 for a, b in itertools.pairwise(sources) if a != b)


def metrics(cfg: Config, spec: RunSpec, result: LockstepResult) -> dict[str, Any]:
    first, last = result.first, result.last
    assert first is not None and last is not None
    elapsed = max(last.time_s - first.time_s, 1e-9)
    records = result.records
    steering_deg = [cfg.actuation.steering_to_deg(r.command.steering_duty) for r in records]
    times = [r.t_s for r in records]
    return {
        "strategy": spec.strategy,
        "speed": spec.speed_mps,
        "track": spec.track,
        "laps": last.laps - first.laps,
        "laps_asked": spec.laps,
        "out_of_track": last.out_of_track - first.out_of_track,
        "out_of_track_by_segment": dict(Counter(result.out_of_track_segments)),
        "interventions": last.interventions - first.interventions,
        "mean_speed_mps": (last.distance_m - first.distance_m) / elapsed,
        "steering_rate_rms": rms_rate(steering_deg, times),
        "switches_per_min": switches(records) * 60.0 / elapsed,
        "cycles": len(records),
        "sim_time_s": elapsed,
        **pipeline_time_stats(records),
    }


def pipeline_time_stats(records: list[CycleRecord]) -> dict[str, float | None]:
    """The T_R charged to the run's cycles (ms): mean and p99."""
    if not records:
        return {"pipeline_time_ms": None, "pipeline_time_p99_ms": None}
    ms = np.array([r.pipeline_time_s for r in records]) * 1000.0
    return {"pipeline_time_ms": float(ms.mean()), "pipeline_time_p99_ms": float(np.percentile(ms, 99))}
