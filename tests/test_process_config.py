"""The actor specs say true things: every endpoint an actor's code names is in its spec, and every spec'd endpoint
has its binder in the list."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from deepnncar.messaging.registry import ENDPOINTS_BY_NAME
from deepnncar.runtime.process_config import ACTORS, ACTORS_BY_NAME, shutdown_order
from deepnncar.strategies import needed_controllers, strategy_classes

ROOT = Path(__file__).resolve().parents[1]
# the code an actor runs besides its own module: its helpers, and the simulated HAL's stand-ins for its devices
HELPERS = {
    "gpio": ["hal/sim/standins.py"],
    "camera": ["hal/sim/standins.py"],
    "opto": ["hal/sim/standins.py"],
    "cv": ["actors/controller.py"],
    "lec": ["actors/controller.py"],
    "dma": ["deepnncar/runtime/bus_controllers.py", "deepnncar/resources/rl_router.py"],
    "link": ["hal/sim/standins.py"],
    "rm": ["hal/sim/standins.py"],
    "web": ["hal/sim/standins.py"],
}
NAMED = re.compile(r"\b(?:subscriber|publisher|requester|replier|pusher|puller)\(\s*\"([a-z_.]+)\"")


def named_endpoints(path: Path) -> set[str]:
    text = path.read_text()
    found = set(NAMED.findall(text))
    found |= {name for name in re.findall(r"\"([a-z_]+\.[a-z_.]+)\"", text) if name in ENDPOINTS_BY_NAME}
    return found - {"supervisor.heartbeat"}


@pytest.mark.parametrize("spec", ACTORS, ids=lambda a: a.name)
def test_spec_names_every_endpoint_its_own_module_opens(spec) -> None:
    own = named_endpoints(ROOT / "actors" / f"{spec.module}.py")
    declared = set(spec.binds) | set(spec.uses)
    assert own <= declared, f"{spec.name} opens {sorted(own - declared)} but its ActorSpec does not say so"
    helpers = set().union(*(named_endpoints(ROOT / p) for p in HELPERS.get(spec.name, [])))
    declared -= {n for n in declared if ENDPOINTS_BY_NAME[n].transport == "http"}  # aiohttp, not a bus socket
    assert declared <= own | helpers, f"{spec.name}'s spec names {sorted(declared - own - helpers)}, its code none"


def test_every_endpoint_has_one_binder_of_the_right_side() -> None:
    binders: dict[str, list[str]] = {}
    for a in ACTORS:
        assert set(a.binds) | set(a.uses) <= set(ENDPOINTS_BY_NAME), a.name
        for name in a.binds:
            binders.setdefault(name, []).append(a.name)
    not_actors = {"supervisor.heartbeat", "supervisor.status", "fog.rl.decide", "fog.control"}  # supervisor, fog
    assert set(binders) | not_actors == set(ENDPOINTS_BY_NAME)
    assert all(len(b) == 1 for b in binders.values()), binders


def test_shutdown_stops_deciding_then_goes_neutral_then_the_rest_in_reverse() -> None:
    names = [a.name for a in ACTORS]
    order = shutdown_order(names)
    assert order[:2] == ["dma", "gpio"]
    assert order[2:] == [n for n in reversed(names) if n not in ("dma", "gpio")]
    assert shutdown_order(["camera", "gpio"]) == ["gpio", "camera"]


def test_controllers_per_strategy_come_from_the_strategies() -> None:
    for name, cls in strategy_classes().items():
        assert needed_controllers(name) == {"cv"} | cls.controllers
    assert needed_controllers("dw") == {"cv", "lec", "rl"} and needed_controllers("cv") == {"cv"}
    assert all(ACTORS_BY_NAME[c].controller for c in needed_controllers("dw"))
