"""The lockstep simulator charges the on-car pipeline time as actuation delay and paces cycles like the DMA."""

from __future__ import annotations

import pytest

from deepnncar.config import load_config
from deepnncar.decision import Command, ControllerOutputs
from deepnncar.lane_detection import LaneDetector
from deepnncar.runtime.build import build_lockstep, build_world
from deepnncar.runtime.pipeline import Pipeline


class TurnRight:
    name = "test"
    controllers = frozenset()

    def decide(self, outputs: ControllerOutputs) -> Command:
        return Command(20.0, 15.60, 0.0, 1.0, False, "cv")


def run(pipeline_ms: float, seconds: float):
    cfg = load_config(overrides={"lockstep.pipeline_time_ms.cv": pipeline_ms})
    world = build_world(cfg)
    seen: list[tuple[float, float]] = []
    lockstep = build_lockstep(cfg, world, Pipeline(TurnRight(), LaneDetector(cfg.lane_detection)))

    def on_cycle(record) -> None:
        seen.append((record.t_s, world.vehicle.target_steer_deg))

    result = lockstep.run(None, seconds, on_cycle)
    return result, seen


@pytest.mark.parametrize(("pipeline_ms", "cycles_per_s"), [(84.0, 10.0), (0.0, 30.0), (130.0, 7.5)])
def test_cycle_rate_follows_the_pipeline_time(pipeline_ms: float, cycles_per_s: float) -> None:
    # a cycle starts on the next fresh frame after the previous command was applied (30 Hz camera)
    result, _ = run(pipeline_ms, 6.0)
    assert len(result.records) == pytest.approx(6.0 * cycles_per_s, abs=2)


def test_command_takes_effect_only_after_the_pipeline_time() -> None:
    cfg = load_config()
    world = build_world(cfg)
    at_decision: list[float] = []

    class Recording(TurnRight):
        def decide(self, outputs: ControllerOutputs) -> Command:
            at_decision.append(world.vehicle.target_steer_deg)
            return super().decide(outputs)

    applied: list[float] = []
    lockstep = build_lockstep(cfg, world, Pipeline(Recording(), LaneDetector(cfg.lane_detection)))
    lockstep.run(None, 1.0, lambda r: applied.append(world.time_s - r.t_s))
    assert at_decision[0] == 0.0  # the first frame is decided while the car still has the old (neutral) command
    assert at_decision[1] == pytest.approx(30.0)
    assert applied and all(dt == pytest.approx(0.084, abs=1e-6) for dt in applied)  # applied T_R after its frame
