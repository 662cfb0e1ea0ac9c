"""The shell shared by the controller actors (OpenCV, LEC): keep the last few labelled samples, and answer the
DMA's request for label L with the component's output on sample L."""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable

from deepnncar.messages import Msg, Sample, SteerRequest

from .base import ActorContext

KEEP_SAMPLES = 4
POLL_MS = 20

Compute = Callable[[Sample, SteerRequest], Msg | str]
"""(sample, request) -> the reply, labelled as the request and stamped t_done; or why there is none."""


def serve(ctx: ActorContext, endpoint: str, compute: Compute) -> None:
    bus = ctx.bus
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
                reply = compute(samples[label], pending)
                if isinstance(reply, str):
                    requests.reply_error(reply)
                else:
                    requests.reply(reply)
                pending = None
            elif now - pending_since > deadline_s:
                requests.reply_error(f"no sample for label {label}")
                pending = None
        ctx.heartbeat(now)
