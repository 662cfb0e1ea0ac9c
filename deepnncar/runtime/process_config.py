"""Every actor of every mode, in one list (the model is openpilot's process_config.py).

An actor runs when its `when` predicate holds for the run: the HAL, the mode, and what the strategy needs.
The order is the start order; shutdown goes in reverse, with the GPIO actor brought to neutral first.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from deepnncar.config import Config
from deepnncar.link import link_runs
from deepnncar.strategies import STRATEGY_CONTROLLERS


@dataclass(frozen=True)
class ActorSpec:
    name: str
    module: str  # deepnncar.actors.<module>, whose main(ctx) runs the actor
    when: Callable[[Config], bool]
    doc: str = ""


def _sim(cfg: Config) -> bool:
    return cfg.hal == "sim"


def _always(_cfg: Config) -> bool:
    return True


def _rm(cfg: Config) -> bool:
    return cfg.rm.enabled


def _link(cfg: Config) -> bool:
    return link_runs(cfg.run.mode, cfg.link, cfg.web.enabled)


def _web(cfg: Config) -> bool:
    return cfg.web.enabled


def _needs(controller: str) -> Callable[[Config], bool]:
    def predicate(cfg: Config) -> bool:
        return controller in STRATEGY_CONTROLLERS[cfg.run.strategy]

    return predicate


ACTORS: tuple[ActorSpec, ...] = (
    ActorSpec("world", "world", _sim, "simulated car and track, real time (simulated HAL only)"),
    ActorSpec("gpio", "gpio", _always, "PWM outputs; neutral on STOP, shutdown and a quiet command path"),
    ActorSpec("camera", "camera", _always, "publishes camera frames"),
    ActorSpec("opto", "opto", _always, "publishes the measured speed from the opto-coupler"),
    ActorSpec("mba", "message_buffer", _always, "message buffer: one slot, labelled samples on the DMA's tick"),
    ActorSpec("cv", "cv_controller", _needs("cv"), "OpenCV lane-detection controller: theta_C, M-hat, STOP"),
    ActorSpec("lec", "lec", _needs("lec"), "speed-aware DAVE-II: theta_L"),
    ActorSpec("rl", "rl", _needs("rl"), "Q-learning agent: W_L, W_C, nu_SET"),
    ActorSpec("link", "link", _link, "desk-client link (CurveZMQ tcp): modes, e-stop, recording, live view"),
    ActorSpec("dma", "decision_manager", _always, "decision manager: runs the cycle and blends"),
    ActorSpec("rm", "rm", _rm, "resource manager: temperature, forecast, fog selection, offload, nu_MAX"),
    ActorSpec("web", "web", _web, "web dashboard (aiohttp): live view, telemetry, map, browser driving"),
)

ACTORS_BY_NAME: dict[str, ActorSpec] = {a.name: a for a in ACTORS}


def actors_for(cfg: Config) -> list[ActorSpec]:
    """The actors this run needs, in start order."""
    return [a for a in ACTORS if a.when(cfg)]
