"""The decision manager's pure logic: what each controller said this cycle, and the command that follows.

Strategies (deepnncar.simplex, deepnncar.rl.strategy; chosen by name in deepnncar.strategies) each turn one
cycle's ControllerOutputs into a Command.
Missing replies follow the simplex rules: no LEC -> safe controller alone; no safe controller -> stop;
no RL -> hold the last weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

# What the controllers say and the command, declared once with the messages that carry them (CvReply, RlReply and
# the `command` message add the label and the times).
from deepnncar.messages import Command, CvOutput, RlOutput

__all__ = ["Command", "ControllerOutputs", "CvOutput", "RlOutput", "Strategy"]


@dataclass(frozen=True)
class ControllerOutputs:
    """Everything the DMA has for one labelled cycle. None means that reply missed its deadline."""

    label: int
    speed_mps: float  # measured by the opto-coupler for this sample
    cv: CvOutput | None
    theta_lec: float | None = None
    rl: RlOutput | None = None


class Strategy(Protocol):
    """A blending rule run by the DMA. `controllers` names the actors it needs besides cv: "lec", "rl"."""

    name: str
    controllers: frozenset[str]

    def decide(self, outputs: ControllerOutputs) -> Command: ...
