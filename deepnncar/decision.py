"""The decision manager's pure logic: what each controller said this cycle, and the command that follows.

Strategies (deepnncar.simplex, deepnncar.rl.strategy; chosen by name in deepnncar.strategies) each turn one
cycle's ControllerOutputs into a Command.
Missing replies follow the simplex rules: no LEC -> safe controller alone; no safe controller -> stop;
no RL -> hold the last weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class CvOutput:
    """The OpenCV controller's answer for one frame."""

    theta_cv: float  # steering duty %, one of {10, 15, 20}
    lane_count: int  # 0, 1 or 2
    segment: str  # M̂: "straight" | "left" | "right" | "out"
    stop: bool  # no lane seen


@dataclass(frozen=True)
class RlOutput:
    """The RL agent's answer: ensemble weights and the set speed."""

    w_lec: float
    w_cv: float
    speed_pwm: float  # nu_SET, throttle duty %


@dataclass(frozen=True)
class ControllerOutputs:
    """Everything the DMA has for one labelled cycle. None means that reply missed its deadline."""

    label: int
    speed_mps: float  # measured by the opto-coupler for this sample
    cv: CvOutput | None
    theta_lec: float | None = None
    rl: RlOutput | None = None


@dataclass(frozen=True)
class Command:
    """What goes to the GPIO actor."""

    steering_duty: float  # theta_D, %
    throttle_duty: float  # nu, %
    w_lec: float
    w_cv: float
    stop: bool
    source: str  # who drove: "cv", "lec", "blend", "stop"


class Strategy(Protocol):
    """A blending rule run by the DMA. `controllers` names the actors it needs besides cv: "lec", "rl"."""

    name: str
    controllers: frozenset[str]

    def decide(self, outputs: ControllerOutputs) -> Command: ...
