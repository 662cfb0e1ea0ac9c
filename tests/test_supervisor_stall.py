"""The supervisor does not read a stall of its own loop (the whole machine starved) as every actor hung."""

from __future__ import annotations

import io

from deepnncar.config import load_config
from deepnncar.runtime.process_config import ACTORS_BY_NAME
from deepnncar.runtime.supervisor import STALL_S, ActorProcess, Supervisor


def supervisor_with_beats(t: float) -> Supervisor:
    sup = Supervisor(load_config(None), io.BytesIO(), status_out=None)
    for name in ("gpio", "dma"):
        sup.actors[name] = ActorProcess(ACTORS_BY_NAME[name], started_at=t - 10.0, last_beat=t)
    return sup


def test_a_stall_of_the_supervisor_moves_the_heartbeat_clocks_on() -> None:
    sup = supervisor_with_beats(100.0)
    sup._forgive_own_stall(100.0)
    sup._forgive_own_stall(103.0)  # 3 s without a turn of the loop: longer than heartbeat_timeout_s
    assert all(p.last_beat == 103.0 for p in sup.actors.values())
    assert [e["event"] for e in sup.events] == ["stall"] and sup.events[0]["gap_s"] == 3.0


def test_a_normal_turn_changes_nothing() -> None:
    sup = supervisor_with_beats(100.0)
    sup._forgive_own_stall(100.0)
    sup._forgive_own_stall(100.0 + STALL_S / 10)
    assert all(p.last_beat == 100.0 for p in sup.actors.values()) and sup.events == []
