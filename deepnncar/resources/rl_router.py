"""The DMA's side of RL offloading: which RL server answers this cycle, the task moves, and the failover.

The RM decides where the task runs and publishes it on `rm.offload` (a new epoch per decision). The DMA's router
carries the decision out between two cycles, because only the DMA knows which cycle was the last one on the old
server: export the agent state from the old server, import it into the new one, then route the next cycle there.
So no cycle is lost and the state moves exactly. A fog reply that misses `fog_rl_deadline_s` (or an error reply)
sends the same cycle's request to the local RL actor, and later cycles stay local until the RM decides to offload
again (a new epoch, which it does once pings show the link healthy). Every move and failover becomes the
`rl_event` of the next trace, so the run report records it.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

from deepnncar.config import Config
from deepnncar.messages import AgentState, Msg, Offload, RlControl, RlControlReply, RlReply, RlRequest, fields_from
from deepnncar.messaging.bus import Bus, Requester
from deepnncar.resources.fog_link import device_bus

LOCAL = "local"


class RlRouter:
    def __init__(self, bus: Bus, cfg: Config, runtime_dir: Path, log: logging.Logger) -> None:
        self.bus = bus
        self.cfg = cfg
        self.log = log
        self.runtime_dir = runtime_dir
        self.local = bus.requester("rl.decide")
        rm = cfg.rm
        self.enabled = rm.enabled and bool(rm.fog_devices)
        self.local_ctl = bus.requester("rl.control") if self.enabled else None
        self.offload_sub = bus.subscriber("rm.offload") if self.enabled else None
        self.devices = {d.name: d for d in rm.fog_devices}
        self._links: dict[str, tuple[Bus, Requester, Requester]] = {}
        self.where = LOCAL
        self._epoch: int | None = None
        self._events: list[str] = []
        self._label = 0
        self.host = LOCAL

    # ---- per cycle --------------------------------------------------------------------------------------------
    def request(self, req: RlRequest) -> RlReply | None:
        """This cycle's RL reply (fog first when offloaded, local on a fog miss), or None if both missed."""
        rt = self.cfg.runtime
        if self.where != LOCAL:
            _, decide, _ = self._link(self.where)
            t0 = time.monotonic()
            reply = decide.request(req, self.cfg.rm.fog_rl_deadline_s)
            if isinstance(reply, RlReply):
                self.host = self.where
                return reply
            waited = (time.monotonic() - t0) * 1000.0
            self._event(
                f"failover: no RL reply from {self.where} in {waited:.0f} ms; served locally from label {req.label}"
            )
            self.where = LOCAL
        self.host = LOCAL
        reply = self.local.request(req, rt.rl_deadline_s)
        return reply if isinstance(reply, RlReply) else None

    def onboard(self) -> bool:
        """The task runs on the local RL actor (so the DMA may ask it on rl.join)."""
        return self.where == LOCAL

    def served_locally(self) -> None:
        """This cycle's reply came from the local actor's rl.join."""
        self.host = LOCAL

    def trace_fields(self, reply: RlReply | None) -> dict[str, Any]:
        """rl_host / rl_server_pid / rl_event for this cycle's trace (the event is reported once)."""
        out: dict[str, Any] = {}
        if reply is not None:
            out.update(rl_host=self.host, rl_server_pid=reply.server_pid)
        if self._events:
            out["rl_event"] = "; ".join(self._events)[:200]
            self._events.clear()
        return out

    def between_cycles(self) -> None:
        """Follow a new decision of the RM, if any (call after the cycle's command was sent)."""
        if self.offload_sub is None:
            return
        msg = self.offload_sub.recv_latest(0)
        if not isinstance(msg, Offload) or msg.epoch == self._epoch:
            return
        self._epoch = msg.epoch
        if msg.state == "offloaded" and msg.device is not None:
            if self.where != msg.device:
                self._move_out(msg.device, msg.reason)
        elif self.where != LOCAL:
            self._move_in(msg.reason)

    # ---- moves ------------------------------------------------------------------------------------------------
    def _move_out(self, device: str, reason: str) -> None:
        if device not in self.devices:
            self._event(f"offload to unknown device {device} refused")
            return
        if self.where != LOCAL:
            self._move_in(f"moving to {device}")
        assert self.local_ctl is not None
        state = self._control(self.local_ctl, "export")
        if state is None or not state.ok:
            self._event(f"offload to {device} failed: local export did not answer")
            return
        _, _, ctl = self._link(device)
        imported = self._control(ctl, "import", state)
        if imported is None or not imported.ok:
            why = "no answer" if imported is None else imported.reason
            self._control(self.local_ctl, "import", state)  # local owns the task again
            self._event(f"offload to {device} failed: {why}")
            return
        self.where = device
        self._event(
            f"offload to {device} (pid {state.server_pid} -> {imported.server_pid}, "
            f"{state.decisions} decisions): {reason}"
        )

    def _move_in(self, reason: str) -> None:
        device = self.where
        self.where = LOCAL  # from now on the local actor answers, whatever the fog says
        assert self.local_ctl is not None
        _, _, ctl = self._link(device)
        state = self._control(ctl, "export")
        if state is None or not state.ok:
            self._event(f"return from {device}: fog export did not answer, local agent state kept: {reason}")
            return
        imported = self._control(self.local_ctl, "import", state)
        ok = imported is not None and imported.ok
        self._event(
            f"return from {device} (pid {state.server_pid} -> "
            f"{imported.server_pid if imported is not None else '?'}"
            f"{'' if ok else ', state import failed'}): {reason}"
        )

    def _control(self, req: Requester, op: str, state: RlControlReply | None = None) -> RlControlReply | None:
        """One rl_control round trip; an import carries `state` (an export's reply) across."""
        self._label += 1
        moved = {} if state is None else fields_from(AgentState, state)
        body = RlControl(op=op, label=self._label, t_request=time.monotonic(), **moved)  # type: ignore[arg-type]
        reply: Msg | None = req.request(body, self.cfg.rm.handover_deadline_s)
        return reply if isinstance(reply, RlControlReply) else None

    def _link(self, device: str) -> tuple[Bus, Requester, Requester]:
        if device not in self._links:
            bus = device_bus(
                self.runtime_dir, self.bus.owner, self.log, self.devices[device], Path(self.cfg.rm.keys_dir)
            )
            self._links[device] = (bus, bus.requester("fog.rl.decide"), bus.requester("fog.control"))
        return self._links[device]

    def _event(self, text: str) -> None:
        self.log.info("rl router: %s", text)
        self._events.append(text)

    def close(self) -> None:
        for bus, _, _ in self._links.values():
            bus.close()
