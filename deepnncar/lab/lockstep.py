"""The simulator's fast clock: the cycle and the world in one process, in lockstep, faster than real time.

Each cycle takes a camera frame, runs the cycle (deepnncar.cycle, in-process controllers) on it, and applies the
command T_R later: the on-car pipeline time is charged as actuation delay, and the next cycle starts only after it,
as the DMA does on the car. T_R comes from a sampler: by default each cycle's value is replayed from the real car's
measured log for the strategy (deepnncar.sim.latency). The frame is the world's: with sim.world.frame_age_model
capture_queue (the default) the one the paper's camera path holds for the cycle, taken at once (World.take_frame;
docs/simulator.md "Latency"); with the constant model, the camera's next fresh frame, frame_age_s old.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from deepnncar.actuation import ActuationParams, limit_command, neutral
from deepnncar.build import pipeline_time_sampler
from deepnncar.config import Config
from deepnncar.cycle import Cycle, Sample
from deepnncar.decision import Command, ControllerOutputs
from deepnncar.sim.world import GroundTruth, World
from deepnncar.speed import SpeedEstimator, estimator_from

TICK_WRAP = 1 << 32


class PipelineTime(Protocol):
    def next_s(self) -> float: ...


@dataclass(frozen=True)
class CycleRecord:
    """One lockstep cycle, for metrics and the paper's tables."""

    t_s: float
    label: int
    outputs: ControllerOutputs
    command: Command
    truth: GroundTruth  # at the frame's time
    pipeline_time_s: float = 0.0  # the T_R charged to this cycle (s)


@dataclass
class LockstepResult:
    records: list[CycleRecord] = field(default_factory=list)
    first: GroundTruth | None = None
    last: GroundTruth | None = None
    out_of_track_segments: list[str] = field(default_factory=list)  # ground-truth segment at each event


class Lockstep:
    def __init__(
        self,
        world: World,
        cycle: Cycle,
        actuation: ActuationParams,
        speed_estimator: SpeedEstimator,
        pipeline_time: PipelineTime,
        frame_rate_hz: float,
    ) -> None:
        self.world = world
        self.cycle = cycle
        self.actuation = actuation
        self.speed = speed_estimator
        self.pipeline_time = pipeline_time
        self.frame_period_s = 1.0 / frame_rate_hz
        self.label = 0
        cycle.speed_pwm = actuation.neutral_throttle_duty  # the car stands still before the first command

    def _advance(self, dt: float) -> None:
        if dt <= 0:
            return
        for tick in self.world.step(dt):
            self.speed.on_pulse(int(tick) % TICK_WRAP)

    def _next_frame_index(self, elapsed_s: float, last_index: int) -> int:
        """The camera's next frame at or after `elapsed_s`, and newer than the last one used."""
        return max(last_index + 1, math.ceil(elapsed_s / self.frame_period_s - 1e-9))

    def run(
        self,
        laps: int | None,
        max_time_s: float,
        on_cycle: Callable[[CycleRecord], None] | None = None,
        keep_records: bool = True,
    ) -> LockstepResult:
        first = previous = self.world.truth()
        result = LockstepResult(first=first)
        last_index = -1
        start = self.world.time_s
        oot_seen = first.out_of_track
        while True:
            now = self.world.time_s
            age: float | None = None
            if self.world.queues_frames:  # the paper's camera path holds a frame for the cycle: it starts at once
                age, wait = self.world.take_frame()
                t_frame = now + wait
            else:  # a cycle starts on the camera's next fresh frame
                last_index = self._next_frame_index(now - start, last_index)
                t_frame = start + last_index * self.frame_period_s
            self._advance(t_frame - now)
            truth = self.world.truth()
            if truth.out_of_track > oot_seen:
                result.out_of_track_segments.extend([previous.segment] * (truth.out_of_track - oot_seen))
                oot_seen = truth.out_of_track
            previous = truth
            if (laps is not None and truth.laps - first.laps >= laps) or truth.time_s - start >= max_time_s:
                break
            self.label += 1
            speed_mps = self.speed.speed_mps(self.world.time_us % TICK_WRAP)
            cmd, trace = self.cycle.step(self.label, Sample(speed_mps, self.world.render(age)))
            t_r = self.pipeline_time.next_s()
            self._advance(t_r)  # the car keeps going on the old command for T_R
            act = (
                neutral(self.actuation)
                if cmd.stop
                else limit_command(self.actuation, cmd.steering_duty, cmd.throttle_duty)
            )
            self.world.apply_pwm(act.steering_duty, act.throttle_duty)
            if not cmd.stop:
                self.cycle.speed_pwm = act.throttle_duty
            record = CycleRecord(t_frame - start, self.label, trace.outputs, cmd, truth, t_r)
            if keep_records:
                result.records.append(record)
            if on_cycle is not None:
                on_cycle(record)
        result.last = self.world.truth()
        return result


def build_lockstep(cfg: Config, world: World, cycle: Cycle) -> Lockstep:
    return Lockstep(
        world=world,
        cycle=cycle,
        actuation=cfg.actuation,
        speed_estimator=estimator_from(cfg.opto),
        pipeline_time=pipeline_time_sampler(cfg),
        frame_rate_hz=cfg.lockstep.frame_rate_hz,
    )
