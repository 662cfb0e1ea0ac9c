"""The decision manager's cycle (paper, "System Integration"), once: a labelled sample in, a command and its trace out.

The controllers the strategy needs are asked through a `Controllers` port: the OpenCV controller and the LEC on the
sample (in parallel on the car), then the RL agent on this cycle's theta_L and theta_C. A reply that missed its
deadline is None and the strategy applies the simplex rules (deepnncar.simplex). The throttle is capped at nu_MAX
(paper, "Resource Manager"); the next cycle tells the LEC the throttle this one sent. `LocalControllers` calls the
components in-process (lockstep, eval, explore, bench); deepnncar.runtime.bus_controllers asks the actors over the bus.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from deepnncar.decision import Command, ControllerOutputs, CvOutput, RlOutput, Strategy
from deepnncar.lane_detection import LaneDetector


@dataclass(frozen=True)
class Sample:
    speed_mps: float  # measured by the opto-coupler
    image: np.ndarray | None = None  # in-process only
    frame: Any = None  # on the bus only: where the frame is in the camera's ring (the MBA's tick reply)


@dataclass(frozen=True)
class Steer:
    cv: CvOutput | None  # None: the reply missed its deadline
    theta_lec: float | None = None


@dataclass(frozen=True)
class CycleTrace:
    outputs: ControllerOutputs
    missed: tuple[str, ...] = ()  # the controllers whose reply missed its deadline


class Controllers(Protocol):
    def steer(self, label: int, sample: Sample, speed_pwm: float, lec: bool) -> Steer:
        """theta_C etc. and, when `lec`, the LEC's theta_L, told the throttle nu."""
        ...

    def weights(self, label: int, sample: Sample, theta_lec: float, cv: CvOutput) -> RlOutput | None: ...


class SteeringModel(Protocol):
    def predict(self, image_bgr: np.ndarray, speed_pwm: float) -> float: ...


class WeightAgent(Protocol):
    def decide(self, theta_lec: float, theta_cv: float, lane_count: int) -> RlOutput: ...


@dataclass
class LocalControllers:
    """The components called in-process, in order: nothing misses."""

    detector: LaneDetector
    lec: SteeringModel | None = None
    agent: WeightAgent | None = None

    def steer(self, _label: int, sample: Sample, speed_pwm: float, lec: bool) -> Steer:
        assert sample.image is not None, "in-process controllers need the frame"
        theta_lec = self.lec.predict(sample.image, speed_pwm) if lec and self.lec is not None else None
        return Steer(self.detector.steer(sample.image), theta_lec)

    def weights(self, _label: int, _sample: Sample, theta_lec: float, cv: CvOutput) -> RlOutput | None:
        return None if self.agent is None else self.agent.decide(theta_lec, cv.theta_cv, cv.lane_count)


def capped(cmd: Command, speed_pwm_max: float | None) -> Command:
    if speed_pwm_max is None or cmd.stop or cmd.throttle_duty <= speed_pwm_max:
        return cmd
    return Command(cmd.steering_duty, speed_pwm_max, cmd.w_lec, cmd.w_cv, cmd.stop, cmd.source)


class Cycle:
    """`needs`: the controllers the strategy uses besides cv ("lec", "rl"); `speed_pwm`: the nu the LEC is told."""

    def __init__(
        self, strategy: Strategy, controllers: Controllers, speed_pwm: float, needs: frozenset[str] = frozenset()
    ) -> None:
        self.strategy = strategy
        self.controllers = controllers
        self.speed_pwm = speed_pwm
        self.lec, self.rl = "lec" in needs, "rl" in needs
        self.speed_pwm_max: float | None = None  # nu_MAX, once the resource manager sent one

    def step(self, label: int, sample: Sample) -> tuple[Command, CycleTrace]:
        steer = self.controllers.steer(label, sample, self.speed_pwm, self.lec)
        missed = ["cv"] if steer.cv is None else []
        if self.lec and steer.theta_lec is None:
            missed.append("lec")
        rl = None
        if self.rl and steer.cv is not None and steer.theta_lec is not None:  # else the last weights hold
            rl = self.controllers.weights(label, sample, steer.theta_lec, steer.cv)
            missed += ["rl"] if rl is None else []
        outputs = ControllerOutputs(label, sample.speed_mps, steer.cv, steer.theta_lec, rl)
        cmd = capped(self.strategy.decide(outputs), self.speed_pwm_max)
        if not cmd.stop:
            self.speed_pwm = cmd.throttle_duty
        return cmd, CycleTrace(outputs, tuple(missed))
