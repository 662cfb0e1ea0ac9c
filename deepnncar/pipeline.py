"""One control cycle of the paper's pipeline, in-process: the same components the actors run, called in order.

The lockstep simulator, `eval`, `explore`, the Gymnasium env and the equivalence test use this; the actor stack
runs the same calls split across processes (cv_controller, lec, rl, decision_manager).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from deepnncar.decision import Command, ControllerOutputs, CvOutput, RlOutput, Strategy
from deepnncar.lane_detection import LaneDetector


class SteeringModel(Protocol):
    def predict(self, image_bgr: np.ndarray, speed_pwm: float) -> float: ...


class WeightAgent(Protocol):
    def decide(self, theta_lec: float, theta_cv: float, lane_count: int) -> RlOutput: ...


@dataclass
class Pipeline:
    strategy: Strategy
    detector: LaneDetector
    lec: SteeringModel | None = None
    agent: WeightAgent | None = None

    def cycle(
        self, label: int, image: np.ndarray, speed_mps: float, speed_pwm: float
    ) -> tuple[ControllerOutputs, Command]:
        """Outputs of every controller the strategy needs on this frame, and the command that follows."""
        cv: CvOutput = self.detector.steer(image)
        theta_lec = self.lec.predict(image, speed_pwm) if self.lec is not None else None
        rl = None
        if self.agent is not None and theta_lec is not None:  # no theta_L: the strategy holds its last weights
            rl = self.agent.decide(theta_lec, cv.theta_cv, cv.lane_count)
        outputs = ControllerOutputs(label=label, speed_mps=speed_mps, cv=cv, theta_lec=theta_lec, rl=rl)
        return outputs, self.strategy.decide(outputs)
