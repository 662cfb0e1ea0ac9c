"""The lockstep simulator charges the on-car pipeline time as actuation delay and paces cycles like the DMA."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deepnncar.build import build_world, pipeline_time_sampler
from deepnncar.config import Config, load_config
from deepnncar.cycle import Cycle, LocalControllers
from deepnncar.decision import Command, ControllerOutputs
from deepnncar.errors import UserError
from deepnncar.lab.lockstep import build_lockstep
from deepnncar.lane_detection import LaneDetector
from deepnncar.sim.latency import load_pipeline_times


class TurnRight:
    name = "test"
    controllers = frozenset()

    def decide(self, _outputs: ControllerOutputs) -> Command:
        return Command(20.0, 15.60, 0.0, 1.0, False, "cv")


def in_process(strategy: TurnRight, cfg: Config) -> Cycle:
    return Cycle(strategy, LocalControllers(LaneDetector(cfg.lane_detection)), cfg.actuation.neutral_throttle_duty)


def run(pipeline_ms: float, seconds: float, frame_age_model: str = "constant", capture_path: str = "direct"):
    cfg = load_config(
        overrides={
            "lockstep.pipeline_time_ms.cv": pipeline_ms,
            "lockstep.pipeline_time": "constant",
            "sim.world.frame_age_model": frame_age_model,
            "sim.world.capture_path": capture_path,
        }
    )
    world = build_world(cfg)
    seen: list[tuple[float, float]] = []
    lockstep = build_lockstep(cfg, world, in_process(TurnRight(), cfg))

    def on_cycle(record) -> None:
        seen.append((record.t_s, world.vehicle.target_steer_deg))

    result = lockstep.run(None, seconds, on_cycle)
    return result, seen


@pytest.mark.parametrize(("pipeline_ms", "cycles_per_s"), [(84.0, 10.0), (0.0, 30.0), (130.0, 7.5)])
def test_cycle_rate_follows_the_pipeline_time(pipeline_ms: float, cycles_per_s: float) -> None:
    # constant frame age: a cycle starts on the next fresh frame after the previous command was applied (30 Hz)
    result, _ = run(pipeline_ms, 6.0)
    assert len(result.records) == pytest.approx(6.0 * cycles_per_s, abs=2)


@pytest.mark.parametrize("capture_path", ["actors", "direct"])
@pytest.mark.parametrize(("pipeline_ms", "cycles_per_s"), [(84.0, 1000 / 84), (0.0, 30.0), (130.0, 1000 / 130)])
def test_with_the_capture_queue_a_cycle_starts_as_the_last_one_ends(
    pipeline_ms: float, cycles_per_s: float, capture_path: str
) -> None:
    # the buffer actor (actors) or the driver's filled buffers (direct) hold a frame for the next cycle, so it does
    # not wait for the camera, unless none is there (a pipeline faster than the camera runs at its 30 Hz)
    result, _ = run(pipeline_ms, 6.0, "capture_queue", capture_path)
    assert len(result.records) == pytest.approx(6.0 * cycles_per_s, abs=2)


def test_command_takes_effect_only_after_the_pipeline_time() -> None:
    cfg = load_config(overrides={"lockstep.pipeline_time": "constant"})
    world = build_world(cfg)
    at_decision: list[float] = []

    class Recording(TurnRight):
        def decide(self, outputs: ControllerOutputs) -> Command:
            at_decision.append(world.vehicle.target_steer_deg)
            return super().decide(outputs)

    applied: list[float] = []
    lockstep = build_lockstep(cfg, world, in_process(Recording(), cfg))
    lockstep.run(None, 1.0, lambda r: applied.append(world.time_s - r.t_s))
    assert at_decision[0] == 0.0  # the first frame is decided while the car still has the old (neutral) command
    assert at_decision[1] == pytest.approx(30.0)
    assert applied and all(dt == pytest.approx(0.084, abs=1e-6) for dt in applied)  # applied T_R after its frame


@pytest.mark.parametrize(
    ("strategy", "column"),
    [("cv", "SS"), ("lec", "CNN"), ("fw", "AMSimplex"), ("simplex", "AMSimplex"), ("dw", "RLSimplex")],
)
def test_measured_pipeline_times_follow_the_real_cars_log(strategy: str, column: str) -> None:
    cfg = load_config(overrides={"run.strategy": strategy})
    logged = load_pipeline_times(Path(cfg.lockstep.pipeline_time_file))[column]
    sampler = pipeline_time_sampler(cfg)
    drawn = np.array([sampler.next_s() for _ in range(3000)]) * 1000.0
    qs = [10, 25, 50, 75, 90, 99]
    assert np.percentile(drawn, qs) == pytest.approx(np.percentile(logged, qs), rel=0.03)
    assert drawn.mean() == pytest.approx(logged.mean(), rel=0.02)

    # a replay keeps the log's cycle-to-cycle correlation (0.5 at lag 1 for SS and CNN)
    def lag1(x: np.ndarray) -> float:
        d = x - x.mean()
        return float((d[:-1] * d[1:]).mean() / d.var())

    assert lag1(drawn) == pytest.approx(lag1(logged), abs=0.05)


def test_seeds_start_the_replay_at_different_cycles() -> None:
    firsts = set()
    for seed in range(5):
        cfg = load_config(overrides={"run.strategy": "lec", "run.seed": seed})
        firsts.add(tuple(pipeline_time_sampler(cfg).next_s() for _ in range(3)))
    assert len(firsts) == 5


def test_lockstep_charges_each_cycle_its_sampled_pipeline_time() -> None:
    cfg = load_config(overrides={"run.strategy": "cv"})
    world = build_world(cfg)
    expected = pipeline_time_sampler(cfg)
    lockstep = build_lockstep(cfg, world, in_process(TurnRight(), cfg))
    charged: list[float] = []
    lockstep.run(None, 3.0, lambda r: charged.append(world.time_s - r.t_s))
    assert len(charged) > 20
    assert charged == pytest.approx([expected.next_s() for _ in charged], abs=1e-6)
    assert len({round(c, 4) for c in charged}) > 10  # not a constant


def test_bad_pipeline_time_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "pipeline.csv"
    bad.write_text("SS,CNN\n80,x\n")
    cfg = load_config(overrides={"lockstep.pipeline_time_file": str(bad)})
    with pytest.raises(UserError, match="line 2, column CNN"):
        pipeline_time_sampler(cfg)


def test_command_hold_delays_each_command_by_its_sampled_pipeline_time() -> None:
    from deepnncar.sim.latency import CommandHold, ConstantPipelineTime, PipelineTimeSampler

    hold = CommandHold(ConstantPipelineTime(0.084))
    assert hold.release_time(10.0) == pytest.approx(10.084)
    assert hold.release_time(10.05) is None  # ticked while the held cycle would still run on the Pi
    assert hold.release_time(10.09) == pytest.approx(10.174)
    samples = [60.0, 120.0, 90.0]
    replay = CommandHold(PipelineTimeSampler(samples, np.random.default_rng(0)))
    t, delays = 0.0, []
    for _ in range(6):
        release = replay.release_time(t)
        assert release is not None
        delays.append(round((release - t) * 1000.0, 6))
        t = release + 0.001
    assert sorted(set(delays)) == sorted(samples)  # each command held for one logged T_R
    start = samples.index(delays[0])
    assert delays == [samples[(start + i) % 3] for i in range(6)]  # in the log's order, wrapping around


def test_a_strategy_can_replay_another_strategys_pipeline_time() -> None:
    # the diagnostic of docs/results.md (FW at the LEC's T_R): one dotted --set key swaps the column, nothing else
    seed = 3
    lec = pipeline_time_sampler(load_config(overrides={"run.strategy": "lec", "run.seed": seed}))
    fw_default = pipeline_time_sampler(load_config(overrides={"run.strategy": "fw", "run.seed": seed}))
    cfg = load_config(overrides={"run.strategy": "fw", "run.seed": seed, "lockstep.pipeline_time_columns.fw": "CNN"})
    assert cfg.lockstep.pipeline_time_columns["lec"] == "CNN" and cfg.lockstep.pipeline_time_columns["cv"] == "SS"
    fw_at_cnn = pipeline_time_sampler(cfg)
    lec_draws = [lec.next_s() for _ in range(200)]
    assert [fw_at_cnn.next_s() for _ in range(200)] == lec_draws
    assert [fw_default.next_s() for _ in range(200)] != lec_draws


def test_unknown_pipeline_time_column_is_one_line() -> None:
    cfg = load_config(overrides={"run.strategy": "fw", "lockstep.pipeline_time_columns.fw": "NoSuch"})
    with pytest.raises(UserError, match="no column 'NoSuch'"):
        pipeline_time_sampler(cfg)
