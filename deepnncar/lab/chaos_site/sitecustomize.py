"""Message-level fault injection for the fault tests: dropped and delayed messages on chosen links.

Never imported by the runtime. `deepnncar.lab.faults` puts this directory first on PYTHONPATH of a test run,
so every process of that stack (supervisor and actors) imports it at start-up and patches its Bus:
  - streams (SUB/PULL) and replies (DEALER) may be dropped after they arrive: the receiver never sees them;
  - streams and requests (REP) may be delayed: the receiving process stalls before it sees them.
Settings come from DEEPNNCAR_CHAOS, e.g. "seed=3,drop=0.05,delay=0.05,delay_ms=20:300,links=all"; every injection
is appended as one line "<owner> <endpoint> drop|delay <ms>" to the file named by DEEPNNCAR_CHAOS_LOG.
"""

from __future__ import annotations

import os
import random
import time
from typing import Any


def _settings(text: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in text.split(","):
        key, _, value = item.partition("=")
        if key.strip():
            out[key.strip()] = value.strip()
    return out


def _install(text: str, log_path: str | None) -> None:
    from deepnncar.messaging import bus as bus_module

    cfg = _settings(text)
    seed = cfg.get("seed", "0")
    p_drop = float(cfg.get("drop", "0"))
    p_delay = float(cfg.get("delay", "0"))
    lo_ms, _, hi_ms = cfg.get("delay_ms", "20:300").partition(":")
    delay_range = (float(lo_ms), float(hi_ms or lo_ms))
    links = cfg.get("links", "all")
    chosen = None if links == "all" else set(links.split(":"))
    rngs: dict[str, random.Random] = {}

    def rng_for(owner: str) -> random.Random:
        if owner not in rngs:
            rngs[owner] = random.Random(f"{seed}:{owner}")
        return rngs[owner]

    def note(owner: str, name: str, what: str, ms: float = 0.0) -> None:
        if log_path:
            fd = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
            try:
                os.write(fd, f"{owner} {name} {what} {ms:.0f}\n".encode())
            finally:
                os.close(fd)

    def maybe_delay(sock: Any) -> None:
        if chosen is not None and sock.name not in chosen:
            return
        rng = rng_for(sock.bus.owner)
        if rng.random() < p_delay:
            ms = rng.uniform(*delay_range)
            note(sock.bus.owner, sock.name, "delay", ms)
            time.sleep(ms / 1000.0)

    def should_drop(sock: Any) -> bool:
        if chosen is not None and sock.name not in chosen:
            return False
        if rng_for(sock.bus.owner).random() < p_drop:
            note(sock.bus.owner, sock.name, "drop")
            return True
        return False

    waiting_take = bus_module._Waiting._take
    replier_take = bus_module.Replier._take
    handle_reply = bus_module.Requester._handle_reply

    def chaos_waiting_take(self: Any) -> tuple[bool, Any]:
        queued, msg = waiting_take(self)
        if msg is None:
            return queued, msg
        if should_drop(self):
            return True, None
        maybe_delay(self)
        return queued, msg

    def chaos_replier_take(self: Any) -> tuple[bool, Any]:
        queued, msg = replier_take(self)
        if msg is not None:
            maybe_delay(self)  # REP must answer every request, so requests are delayed, never dropped here
        return queued, msg

    def chaos_handle_reply(self: Any, label: Any) -> tuple[bool, Any]:
        finished, msg = handle_reply(self, label)
        if finished and msg is not None and should_drop(self):
            return False, None  # the reply is lost: the requester keeps waiting until its deadline
        return finished, msg

    setattr(bus_module._Waiting, "_take", chaos_waiting_take)  # noqa: B010 - setattr: patching methods is the point
    setattr(bus_module.Replier, "_take", chaos_replier_take)  # noqa: B010
    setattr(bus_module.Requester, "_handle_reply", chaos_handle_reply)  # noqa: B010


_text = os.environ.get("DEEPNNCAR_CHAOS")
if _text:
    _install(_text, os.environ.get("DEEPNNCAR_CHAOS_LOG"))
