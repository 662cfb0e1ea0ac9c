"""Every actor of every mode, and every fact about it, in one list (the model is openpilot's process_config.py).

An actor runs when its `when` predicate holds for the run: the HAL, the mode, and what the strategy needs.
The order is the start order; shutdown stops the `shutdown_first` actors in that order, then the rest in reverse.
The supervisor, `deepnncar up`'s pre-flight, the RM's load measure, fault injection and fuzzing read these specs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from deepnncar.config import Config
from deepnncar.link import link_runs
from deepnncar.strategies import needed_controllers

Check = Callable[[Config], None]  # raises UserError (one line, exit 2) when the file or device is unusable


@dataclass(frozen=True)
class ActorSpec:
    name: str
    module: str  # deepnncar.actors.<module>, whose main(ctx) runs the actor
    when: Callable[[Config], bool]
    doc: str = ""
    binds: tuple[str, ...] = ()  # registry endpoints it binds (pub / rep / pull)
    uses: tuple[str, ...] = ()  # endpoints it connects to (sub / req / push); every actor also pushes heartbeats
    shutdown_first: int | None = None  # stopped before the others, lowest first
    neutral_on_loss: bool = False  # losing it leaves the car without a safe command: throttle neutral within 0.25 s
    controller: bool = False  # asked by the DMA each cycle; a missed reply shows in the trace's `missed` list
    preflight: tuple[Check, ...] = ()  # what `deepnncar up` opens first, so a bad file fails there in one line
    on_car: bool = True  # software of the car: counted in the Pi's CPU load, the RM's offload input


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
        return controller in needed_controllers(cfg.run.strategy)

    return predicate


def _check_track(cfg: Config) -> None:
    from deepnncar.config import resolve_track
    from deepnncar.sim.track import load_track

    load_track(resolve_track(cfg.run.track))


def _check_camera(cfg: Config) -> None:
    if cfg.hal != "sim":
        from deepnncar.hal.car.preflight import check_camera

        check_camera(cfg.car)


def _check_lec(cfg: Config) -> None:
    from deepnncar.build import load_lec

    load_lec(cfg)


def _check_qtable(cfg: Config) -> None:
    from deepnncar.rl.qtable import load_qtable

    load_qtable(Path(cfg.rl.qtable))


_WORLD = ("world.camera", "world.tacho", "world.truth")  # what the simulated HAL's stand-ins read (world.pwm: gpio)
_FEEDS = ("dma.trace", "opto.speed", "gpio.actuation")
_DMA_ASKS = ("mba.tick", "cv.steer", "lec.steer", "rl.decide", "rl.join", "rl.control", "fog.rl.decide", "fog.control")

# shutdown_first: the DMA stops deciding (0), then GPIO goes neutral (1). neutral_on_loss: without frames (world,
# camera), samples (mba), the safe controller (cv) or the DMA no cycle is trusted.
ACTORS: tuple[ActorSpec, ...] = (
    ActorSpec("world", "world", _sim, "simulated car and track, real time (simulated HAL only)",
              binds=(*_WORLD, "world.pwm", "world.cpu_load"), neutral_on_loss=True, preflight=(_check_track,),
              on_car=False),
    # In start order. The LEC second: after the world's (track, renderer), its set-up is the longest (onnxruntime's
    # import and session, ~0.2 s) and the first cycle waits for both; started seventh, it was ready about when the
    # world's first frame came (docs/results.md, issue 13, "Sixth pass")
    ActorSpec("lec", "lec", _needs("lec"), "speed-aware DAVE-II: theta_L",
              binds=("lec.steer", "lec.out"), controller=True, preflight=(_check_lec,)),
    # The RL third, for the same reason: started eighth, it was sometimes ready after the run's first sample, whose
    # controller outputs it then never saw, and that first cycle missed the RL's deadline (docs/results.md, issue 13)
    ActorSpec("rl", "rl", _needs("rl"), "Q-learning agent: W_L, W_C, nu_SET",
              binds=("rl.decide", "rl.control", "rl.join"), uses=("cv.out", "lec.out"), controller=True,
              preflight=(_check_qtable,)),
    ActorSpec("gpio", "gpio", _always, "PWM outputs; neutral on STOP, shutdown and a quiet command path",
              binds=("gpio.actuation",), uses=("gpio.command", "world.pwm"), shutdown_first=1),
    ActorSpec("camera", "camera", _always, "publishes camera frames",
              binds=("camera.image",), uses=("world.camera",), neutral_on_loss=True, preflight=(_check_camera,)),
    ActorSpec("opto", "opto", _always, "publishes the measured speed from the opto-coupler",
              binds=("opto.speed",), uses=("world.tacho",)),
    ActorSpec("mba", "message_buffer", _always, "message buffer: one slot, labelled samples on the DMA's tick",
              binds=("mba.tick", "mba.sample"), uses=("camera.image", "opto.speed"), neutral_on_loss=True),
    ActorSpec("cv", "cv_controller", _needs("cv"), "OpenCV lane-detection controller: theta_C, M-hat, STOP",
              binds=("cv.steer", "cv.out"), neutral_on_loss=True, controller=True),
    ActorSpec("link", "link", _link, "desk-client link (CurveZMQ tcp): modes, e-stop, recording, live view",
              binds=("link.control", "web.command", "link.command", "link.telemetry", "link.frames"),
              uses=("camera.image", *_FEEDS, "world.truth")),
    ActorSpec("dma", "decision_manager", _always, "decision manager: runs the cycle and blends",
              binds=("gpio.command", "dma.trace"), uses=(*_DMA_ASKS, "rm.vmax", "rm.offload", "link.control"),
              shutdown_first=0, neutral_on_loss=True),
    ActorSpec("rm", "rm", _rm, "resource manager: temperature, forecast, fog selection, offload, nu_MAX",
              binds=("rm.vmax", "rm.offload"), uses=("dma.trace", "world.truth", "world.cpu_load", "fog.control")),
    ActorSpec("web", "web", _web, "web dashboard (aiohttp): live view, telemetry, map, browser driving",
              binds=("web.http",), uses=("camera.image", *_FEEDS, "link.control", "rm.offload", "rm.vmax",
                                         "supervisor.status", "world.truth", "web.command")),
)  # fmt: skip

ACTORS_BY_NAME: dict[str, ActorSpec] = {a.name: a for a in ACTORS}


def actors_for(cfg: Config) -> list[ActorSpec]:
    """The actors this run needs, in start order."""
    return [a for a in ACTORS if a.when(cfg)]


def shutdown_order(names: list[str]) -> list[str]:
    """The running actors in the order they stop: the `shutdown_first` ones, then the rest in reverse start order."""
    first = sorted((ACTORS_BY_NAME[n].shutdown_first, n) for n in names if ACTORS_BY_NAME[n].shutdown_first is not None)
    ordered = [n for _, n in first]
    return ordered + [n for n in reversed(names) if n not in ordered]


def names_where(flag: Callable[[ActorSpec], bool]) -> frozenset[str]:
    return frozenset(a.name for a in ACTORS if flag(a))
