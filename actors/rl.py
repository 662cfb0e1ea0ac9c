"""The RL actor: the Q-learning agent's W_L, W_C and nu_SET for each cycle, from that cycle's theta_L and theta_C.

Two ways in, one agent:
- `rl.join` (the DMA's usual path while the task is on board): the DMA asks for label L together with the
  controllers; the actor takes theta_L and theta_C for L from what the LEC and the OpenCV controller publish
  (`lec.out`, `cv.out`) and answers as soon as both are in. Same decision as asking afterwards (paper, "System
  Integration": the RL decides on this cycle's outputs), without a second sequential hop through the DMA.
- `rl.decide`: a request carrying theta_L and theta_C (the failover path when the task was on a fog device).
With the resource manager on, it also answers `rl.control` (export / import the agent state when the task moves to
a fog device and back). It keeps answering `rl.decide` while the task is away: it is the DMA's failover path.
"""

from __future__ import annotations

import os
import time
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

from deepnncar.build import load_agent
from deepnncar.messages import CvReply, LecReply, RlJoin, RlRequest
from deepnncar.messaging.bus import Replier, Subscriber
from deepnncar.resources.rl_service import RlService

from .base import ActorContext

POLL_MS = 50
KEEP_LABELS = 8  # outputs kept per label: a join may come in after the outputs it needs


class Joins:
    """The controllers' outputs by label, and the one join waiting for them."""

    def __init__(self, give_up_s: float) -> None:
        self.outputs: OrderedDict[int, dict[str, Any]] = OrderedDict()
        self.pending: RlJoin | None = None
        self.since = 0.0
        self.give_up_s = give_up_s
        self.done = -1  # the newest label whose join was answered or given up

    def add(self, msg: CvReply | LecReply) -> None:
        self.outputs.setdefault(msg.label, {})[msg.type] = msg
        self.outputs.move_to_end(msg.label)
        while len(self.outputs) > KEEP_LABELS:
            self.outputs.popitem(last=False)

    def ready(self) -> RlRequest | None:
        """The pending join as a full request, once both outputs for its label are in."""
        if self.pending is None:
            return None
        got = self.outputs.get(self.pending.label, {})
        cv, lec = got.get("cv_reply"), got.get("lec_reply")
        if cv is None or lec is None:
            return None
        j = self.pending
        return RlRequest(
            label=j.label,
            theta_lec=lec.theta_lec,
            theta_cv=cv.theta_cv,
            lane_count=cv.lane_count,
            speed_mps=j.speed_mps,
            t_request=j.t_request,
        )

    def unclaimed(self) -> bool:
        """Both outputs for a label newer than the last join done are in, and no join is pending: its join is
        late (at a run's start the DMA's rl.join connection may come up after the controllers'), so the actor must
        wake for the join, not sleep until the next cycle's output."""
        if self.pending is not None or not self.outputs:
            return False
        newest = next(reversed(self.outputs))
        return newest > self.done and len(self.outputs[newest]) == 2

    def finish(self) -> None:
        assert self.pending is not None
        self.done = self.pending.label  # not the max: a restarted DMA counts its labels from 1 again
        self.pending = None

    def abandoned(self, now: float) -> bool:
        """The DMA has moved on: a newer label's output came, or the join waited past the DMA's deadlines."""
        if self.pending is None:
            return False
        newest = next(reversed(self.outputs), -1) if self.outputs else -1
        return newest > self.pending.label or now - self.since > self.give_up_s


def answer_join(join: Replier, joins: Joins, service: RlService) -> bool:
    """Answer the pending join once both outputs are in (True); give it up (an error) once the DMA has moved on."""
    full = joins.ready()
    if full is not None:
        reply = service.decide(full)
        assert reply is not None  # the local actor always serves
        join.reply(reply)
        joins.finish()
        return True
    if joins.pending is not None and joins.abandoned(time.monotonic()):
        join.reply_error(f"no controller outputs for label {joins.pending.label}")
        joins.finish()
    return False


def take_joins(join: Replier, joins: Joins, service: RlService) -> bool:
    """Answer or give up every queued join that can be (a backlog left by a stalled controller is worked off at
    once, not one per wake-up); True if one was answered."""
    answered = False
    while True:
        if joins.pending is None:
            joins.pending, joins.since = join.recv(0), time.monotonic()
            if joins.pending is None:
                return answered
        answered = answer_join(join, joins, service) or answered
        if joins.pending is not None:
            return answered  # still waiting for its outputs


def watched(joins: Joins, outputs: list[Subscriber], last: Subscriber, join: Replier) -> Sequence[Subscriber | Replier]:
    """The sockets to wake for: the output that came last in the previous cycle, while the pending join (or the
    next one) still lacks it, else the ones still missing. The join and the other output are drained without a
    wake-up of their own: one wake-up per cycle instead of three (docs/results.md, issue 13). Only when both
    outputs of a new label came before its join is the join waited on (no join is pending then, so the REP socket
    has answered and may be polled)."""
    if joins.unclaimed():
        return [join]
    have = joins.outputs.get(joins.pending.label, {}) if joins.pending is not None else {}
    missing = [s for s in outputs if s.endpoint.message not in have]
    return [last] if last in missing else missing


def main(ctx: ActorContext) -> None:
    cfg, bus = ctx.config, ctx.bus
    agent = load_agent(cfg, learning=cfg.rl.learning, seed=cfg.run.seed)
    agent.warm_up()  # before the first heartbeat: the greedy table was built inside the run's first cycle
    service = RlService(agent, os.getpid(), active=True, serve_inactive=True)
    requests = bus.replier("rl.decide")
    join = bus.replier("rl.join") if cfg.runtime.rl_join else None
    outputs = [bus.subscriber("cv.out"), bus.subscriber("lec.out")] if join is not None else []
    last = outputs[-1] if outputs else None  # the LEC is the slower controller here; learnt below
    control = bus.replier("rl.control") if cfg.rm.enabled else None
    joins = Joins(cfg.runtime.controller_deadline_s + cfg.runtime.rl_deadline_s)
    asks = [requests] if control is None else [requests, control]
    while not ctx.stopping:
        watch = watched(joins, outputs, last, join) if last is not None and join is not None else []
        ready = bus.poll([*asks, *watch], POLL_MS)
        for sock in ready:
            if sock in asks and (msg := sock.recv(0)) is not None:
                if sock is requests:
                    reply = service.decide(msg)
                    assert reply is not None  # the local actor always serves
                    requests.reply(reply)
                elif control is not None:
                    answer = service.control(msg)
                    control.reply(answer)
                    if answer.op != "ping":
                        ctx.log.info("%s: ok=%s active=%s", answer.op, answer.ok, answer.active)
        if join is not None:
            for sock in outputs:  # what came since the last wake-up, newest labels last
                while (out := sock.recv(0)) is not None:
                    joins.add(out)
            if take_joins(join, joins, service):
                woke = [s for s in ready if s in outputs]
                last = woke[0] if len(woke) == 1 else last
        ctx.heartbeat()
