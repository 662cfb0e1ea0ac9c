"""The RL actor: the Q-learning agent's W_L, W_C and nu_SET for each cycle, from that cycle's theta_L and theta_C.

With the resource manager on, it also answers `rl.control` (export / import the agent state when the task moves to
a fog device and back). It keeps answering `rl.decide` while the task is away: it is the DMA's failover path.
"""

from __future__ import annotations

import os

from deepnncar.build import load_agent
from deepnncar.resources.rl_service import RlService

from .base import ActorContext

POLL_MS = 50


def main(ctx: ActorContext) -> None:
    agent = load_agent(ctx.config, learning=ctx.config.rl.learning, seed=ctx.config.run.seed)
    service = RlService(agent, os.getpid(), active=True, serve_inactive=True)
    requests = ctx.bus.replier("rl.decide")
    control = ctx.bus.replier("rl.control") if ctx.config.rm.enabled else None
    sockets = [requests] if control is None else [requests, control]
    while not ctx.stopping:
        for sock in ctx.bus.poll(sockets, POLL_MS):
            msg = sock.recv(0)
            if msg is None:
                continue
            if sock is requests:
                reply = service.decide(msg)
                assert reply is not None  # the local actor always serves
                requests.reply(reply)
            elif control is not None:
                answer = service.control(msg)
                control.reply(answer)
                if answer.op != "ping":
                    ctx.log.info("%s: ok=%s active=%s", answer.op, answer.ok, answer.active)
        ctx.heartbeat()
