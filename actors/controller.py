"""The shell shared by the controller actors (OpenCV, LEC): answer the DMA's request for label L with the
component's output on L's frame, which the request names and which is read in place from the camera's shared-memory
ring. A frame the camera overwrote before or while it was read is a skipped frame: an error reply, never an answer
from a torn image (deepnncar/messaging/frames.py)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from deepnncar.messages import Msg, SteerRequest
from deepnncar.messaging.bus import Publisher
from deepnncar.messaging.frames import FrameReader
from deepnncar.strategies import needed_controllers

from .base import ActorContext

POLL_MS = 50

Compute = Callable[[np.ndarray, SteerRequest], Msg | str]
"""(sample's image, request) -> the reply, labelled as the request and stamped t_done; or why there is none."""


def answer(frames: FrameReader, request: SteerRequest, compute: Compute) -> Msg | str:
    image = frames.view(request)
    if image is None:
        return f"frame {request.frame_id} of label {request.label} is gone from the ring"
    reply = compute(image, request)
    if not frames.intact(request):
        return f"frame {request.frame_id} of label {request.label} was overwritten while read"
    return reply


def outputs_publisher(ctx: ActorContext, outputs: str) -> Publisher | None:
    """With the RL agent in the run, the socket each answer is also published on for the RL actor (`outputs`),
    which decides label L from them (rl.join) while the DMA gets the same answers (docs/architecture.md).

    Bind it first thing, before the component loads: a PUB drops what it sends before a subscriber's connect
    reached it, and the RL actor's connect is retried only every 5-20 ms (messaging/bus.py). Bound after the
    LEC's model load, the first answer went out before the RL actor was subscribed, and the run's first cycle
    missed the RL's deadline (docs/results.md, issue 13)."""
    joined = ctx.config.runtime.rl_join and "rl" in needed_controllers(ctx.config.run.strategy)
    return ctx.bus.publisher(outputs) if joined else None


def serve(ctx: ActorContext, endpoint: str, compute: Compute, published: Publisher | None) -> None:
    """Answer `endpoint`, publishing each answer on `published` too (outputs_publisher)."""
    bus = ctx.bus
    frames = FrameReader(ctx.runtime_dir, bus.dims)
    requests = bus.replier(endpoint)
    while not ctx.stopping:
        if bus.poll([requests], POLL_MS) and (request := requests.recv(0)) is not None:
            reply = answer(frames, request, compute)
            if isinstance(reply, str):
                bus._log_limited(f"{endpoint}/frame", f"{ctx.name}: {reply}")
                requests.reply_error(reply)
            else:
                if published is not None:
                    published.send(reply)  # first: the RL actor's answer waits for this, the DMA for both
                requests.reply(reply)
        ctx.heartbeat()
