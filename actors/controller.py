"""The shell shared by the controller actors (OpenCV, LEC): keep the last few labelled samples, and answer the
DMA's request for label L with the component's output on sample L's frame, read in place from the camera's
shared-memory ring. A frame the camera overwrote before or while it was read is a skipped frame: an error reply,
never an answer from a torn image (deepnncar/messaging/frames.py)."""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable

import numpy as np

from deepnncar.messages import Msg, Sample, SteerRequest
from deepnncar.messaging.frames import FrameReader
from deepnncar.strategies import needed_controllers

from .base import ActorContext

KEEP_SAMPLES = 4
POLL_MS = 20

Compute = Callable[[np.ndarray, SteerRequest], Msg | str]
"""(sample's image, request) -> the reply, labelled as the request and stamped t_done; or why there is none."""


def answer(frames: FrameReader, sample: Sample, request: SteerRequest, compute: Compute) -> Msg | str:
    image = frames.view(sample)
    if image is None:
        return f"frame {sample.frame_id} of label {sample.label} is gone from the ring"
    reply = compute(image, request)
    if not frames.intact(sample):
        return f"frame {sample.frame_id} of label {sample.label} was overwritten while read"
    return reply


def serve(ctx: ActorContext, endpoint: str, compute: Compute, outputs: str) -> None:
    """Answer `endpoint`; with the RL agent in the run, also publish each answer on `outputs` for the RL actor,
    which decides label L from them (rl.join) while the DMA gets the same answers (docs/architecture.md)."""
    bus = ctx.bus
    published = bus.publisher(outputs) if "rl" in needed_controllers(ctx.config.run.strategy) else None
    frames = FrameReader(ctx.runtime_dir, bus.dims)
    samples_in = bus.subscriber("mba.sample")
    requests = bus.replier(endpoint)
    samples: OrderedDict[int, Sample] = OrderedDict()
    pending: SteerRequest | None = None
    pending_since = 0.0
    deadline_s = ctx.config.runtime.controller_deadline_s
    while not ctx.stopping:
        ready = bus.poll([samples_in] if pending is not None else [samples_in, requests], POLL_MS)
        now = time.monotonic()
        if samples_in in ready:
            while (msg := samples_in.recv(0)) is not None:
                samples[msg.label] = msg
                while len(samples) > KEEP_SAMPLES:
                    samples.popitem(last=False)
        if requests in ready and pending is None:
            pending = requests.recv(0)
            pending_since = now
        if pending is not None:
            label = pending.label
            if label in samples:
                reply = answer(frames, samples[label], pending, compute)
                if isinstance(reply, str):
                    bus._log_limited(f"{endpoint}/frame", f"{ctx.name}: {reply}")
                    requests.reply_error(reply)
                else:
                    if published is not None:
                        published.send(reply)  # first: the RL actor's answer waits for this, the DMA for both
                    requests.reply(reply)
                pending = None
            elif now - pending_since > deadline_s:
                requests.reply_error(f"no sample for label {label}")
                pending = None
        ctx.heartbeat(now)
