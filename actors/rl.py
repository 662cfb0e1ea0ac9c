"""The RL actor: the Q-learning agent's W_L, W_C and nu_SET for each cycle, from that cycle's theta_L and theta_C."""

from __future__ import annotations

import os
import time

from deepnncar.runtime.build import load_agent

from .base import ActorContext

POLL_MS = 50


def main(ctx: ActorContext) -> None:
    agent = load_agent(ctx.config, learning=ctx.config.rl.learning, seed=ctx.config.run.seed)
    requests = ctx.bus.replier("rl.decide")
    pid = os.getpid()
    while not ctx.stopping:
        msg = requests.recv(POLL_MS)
        if msg is not None:
            f = msg.fields
            out = agent.decide(float(f["theta_lec"]), float(f["theta_cv"]), int(f["lane_count"]))
            requests.reply(
                "rl_reply",
                {
                    "label": f["label"],
                    "w_lec": out.w_lec,
                    "w_cv": out.w_cv,
                    "speed_pwm": out.speed_pwm,
                    "t_done": time.monotonic(),
                    "server_pid": pid,
                },
            )
        ctx.heartbeat()
