"""One bus hop between two processes over ipc: a small message and a 320x240x3 image, p50/p99 in µs.

A hop is encode + send + transfer + receive + decode, timed with CLOCK_MONOTONIC (shared by all processes on
Linux): the sender stamps the message, the receiver subtracts. Messages are paced (1 ms apart) so the figure is
latency, not queueing.

    .venv/bin/python scripts/bench_messaging.py --n 3000   (or `deepnncar bench`, which reuses measure_hops)
"""

from __future__ import annotations

import multiprocessing
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
import zmq

from deepnncar.messages import ImageMsg, Speed
from deepnncar.messaging.bus import Bus
from deepnncar.messaging.runtime_dir import create_runtime_dir, remove_runtime_dir

PACE_S = 0.001
RECV_TIMEOUT_MS = 5000
RAW_SOCKET = "bench-raw.sock"  # baseline: bare pyzmq, one 8-byte frame, no schema, same pacing


def _raw_address(runtime_dir: Path) -> str:
    return f"ipc://{runtime_dir / RAW_SOCKET}"


def _sender(runtime_dir: Path, n: int, ready: Any, stop: Any) -> None:
    with Bus(runtime_dir, "bench-sender") as bus:
        small = bus.publisher("opto.speed", hwm=n + 100)
        image = bus.publisher("world.camera", hwm=n + 100)  # the one stream that still carries pixels
        raw = bus.context.socket(zmq.PUB)
        raw.linger = 0
        raw.sndhwm = n + 100
        raw.bind(_raw_address(runtime_dir))
        frame = np.random.default_rng(0).integers(0, 255, size=(240, 320, 3)).astype(np.uint8)
        while not ready.is_set():  # slow joiner: warm up until the receiver has heard all streams
            small.send(Speed(speed_mps=0.0, t_measured=time.monotonic()))
            image.send(ImageMsg(frame_id=0, t_capture=time.monotonic(), image=frame))
            raw.send(struct.pack("<d", -1.0))
            time.sleep(0.01)
        for _ in range(n):
            raw.send(struct.pack("<d", time.monotonic()))
            time.sleep(PACE_S)
        for _ in range(n):
            small.send(Speed(speed_mps=1.0, t_measured=time.monotonic()))
            time.sleep(PACE_S)
        for i in range(n):
            image.send(ImageMsg(frame_id=i + 1, t_capture=time.monotonic(), image=frame))
            time.sleep(PACE_S)
        stop.wait(60)
        raw.close()


def _stats(hops_s: list[float], n: int) -> dict[str, float]:
    us = np.asarray(hops_s) * 1e6
    if us.size == 0:
        return {"n": 0, "lost": n, "p50_us": float("nan"), "p99_us": float("nan"), "mean_us": float("nan")}
    return {
        "n": int(us.size),
        "lost": n - int(us.size),
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(us.mean()),
    }


def _collect(sub: Any, n: int, is_measured: Any, stamp: str) -> list[float]:
    hops: list[float] = []
    while len(hops) < n:
        msg = sub.recv(RECV_TIMEOUT_MS)
        now = time.monotonic()
        if msg is None:
            break
        if is_measured(msg):
            hops.append(now - getattr(msg, stamp))
    return hops


def _collect_raw(sock: zmq.Socket, n: int) -> list[float]:
    hops: list[float] = []
    while len(hops) < n and sock.poll(RECV_TIMEOUT_MS):
        data = sock.recv()
        now = time.monotonic()
        (t_sent,) = struct.unpack("<d", data)
        if t_sent > 0:
            hops.append(now - t_sent)
    return hops


def measure_hops(n: int = 3000) -> dict[str, dict[str, float]]:
    """p50/p99/mean one-way hop latency (µs), n of each: bare pyzmq 8-byte frame (baseline), a small bus message,
    a 320x240x3 image on the bus."""
    ctx = multiprocessing.get_context("spawn")
    runtime_dir = create_runtime_dir()
    ready, stop = ctx.Event(), ctx.Event()
    try:
        with Bus(runtime_dir, "bench-receiver") as bus:
            small = bus.subscriber("opto.speed", hwm=n + 100)
            image = bus.subscriber("world.camera", hwm=n + 100)
            raw = bus.context.socket(zmq.SUB)
            raw.linger = 0
            raw.rcvhwm = n + 100
            raw.setsockopt(zmq.SUBSCRIBE, b"")
            raw.connect(_raw_address(runtime_dir))
            proc = ctx.Process(target=_sender, args=(runtime_dir, n, ready, stop))
            proc.start()
            try:
                if small.recv(30_000) is None or image.recv(30_000) is None or not raw.poll(30_000):
                    raise RuntimeError("sender never came up")
                ready.set()
                raw_hops = _collect_raw(raw, n)
                small_hops = _collect(small, n, lambda m: m.speed_mps > 0, "t_measured")
                image_hops = _collect(image, n, lambda m: m.frame_id > 0, "t_capture")
            finally:
                raw.close()
                stop.set()
                proc.join(30)
                if proc.is_alive():
                    proc.kill()
    finally:
        remove_runtime_dir(runtime_dir)
    return {
        "raw_pyzmq_8B": _stats(raw_hops, n),
        "small": _stats(small_hops, n),
        "image_320x240x3": _stats(image_hops, n),
    }
