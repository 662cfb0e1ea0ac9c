"""The shell shared by the controller actors (OpenCV, LEC): answer the DMA's request for label L with the
component's output on L's frame, which the request names and which is read in place from the camera's shared-memory
ring. A frame the camera overwrote before or while it was read is a skipped frame: an error reply, never an answer
from a torn image (deepnncar/messaging/frames.py)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from deepnncar.messages import Msg, SteerRequest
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


def serve(ctx: ActorContext, endpoint: str, compute: Compute, outputs: str) -> None:
    """Answer `endpoint`; with the RL agent in the run, also publish each answer on `outputs` for the RL actor,
    which decides label L from them (rl.join) while the DMA gets the same answers (docs/architecture.md)."""
    bus = ctx.bus
    joined = ctx.config.runtime.rl_join and "rl" in needed_controllers(ctx.config.run.strategy)
    published = bus.publisher(outputs) if joined else None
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
