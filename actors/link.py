"""The link actor: the car's end of the desk-client link (docs/client.md).

CurveZMQ over tcp, CURVE server with an allow-list of client public keys (an unknown client's handshake is refused
by the ZAP handler, so it can neither drive nor watch). Client commands come in on `link.command`; the mode, the
e-stop and the client's drive command go to the DMA on `link.control`; telemetry and JPEG frames go out to the
client. In data-collection mode it records image, steering and throttle duty and speed with the DatasetRecorder.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import msgspec
import numpy as np

from deepnncar.hal.factory import open_thermometer
from deepnncar.lec.dataset import DatasetRecorder
from deepnncar.link import LinkLogic, desk_link_on, key_paths, link_addresses
from deepnncar.messages import Actuation as ActuationMsg
from deepnncar.messages import FrameMsg, Jpeg, Msg, Trace
from deepnncar.messages import Speed as SpeedMsg
from deepnncar.messages import Telemetry as TelemetryMsg
from deepnncar.messaging.bus import Bus, Publisher, TcpLink
from deepnncar.messaging.curve import CurveServer
from deepnncar.messaging.frames import FrameReader

from .base import ActorContext

POLL_MS = 10
RECORD_QUEUE = 64  # frames waiting for the disk; beyond it frames are dropped (and counted), the loop never blocks


class RecorderThread:
    """The dataset recorder in its own thread: fsync per record must not delay the 30 Hz command path."""

    def __init__(self, directory: Path, log: Any) -> None:
        self.directory = directory
        self.log = log
        self.records = 0
        self.dropped = 0
        self._queue: queue.Queue[tuple[np.ndarray, float, float, float, float] | None] = queue.Queue(RECORD_QUEUE)
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    def put(self, image: np.ndarray, steering_duty: float, throttle_duty: float, speed_mps: float, t: float) -> None:
        try:
            self._queue.put_nowait((image, steering_duty, throttle_duty, speed_mps, t))
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        recorder: DatasetRecorder | None = None
        try:
            while (item := self._queue.get()) is not None:
                if recorder is None:
                    recorder = DatasetRecorder(self.directory)
                    self.records = recorder.count
                    self.log.info("recording to %s (%d records already)", self.directory, recorder.count)
                recorder.write(*item)
                self.records = recorder.count
        except Exception as exc:  # a full disk must not kill the link (and with it the e-stop path)
            self.log.error("recorder stopped: %s", exc)
        finally:
            if recorder is not None:
                recorder.close()

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=5.0)


def tcp_links(bind: str, keys_dir: str) -> dict[str, TcpLink]:
    secret, allowed = key_paths(keys_dir)
    server = CurveServer(secret, allowed)
    commands, telemetry, frames = link_addresses(bind)
    return {
        "link.command": TcpLink(commands, server),
        "link.telemetry": TcpLink(telemetry, server),
        "link.frames": TcpLink(frames, server),
    }


class Telemetry:
    """The newest of each on-car stream the client shows."""

    def __init__(self) -> None:
        self.speed_mps = 0.0
        self.trace: dict[str, Any] = {}
        self.steering_duty = 0.0
        self.throttle_duty = 0.0

    def on(self, msg: Msg) -> None:
        if isinstance(msg, SpeedMsg):
            self.speed_mps = msg.speed_mps
        elif isinstance(msg, Trace):
            self.trace = {k: getattr(msg, k) for k in ("theta_lec", "theta_cv", "w_lec", "w_cv")}
            self.trace["pipeline_time_ms"] = max(0.0, (msg.t_sent - msg.t_sample) * 1000.0)
        elif isinstance(msg, ActuationMsg):
            self.steering_duty = msg.steering_duty
            self.throttle_duty = msg.throttle_duty


def main(ctx: ActorContext) -> None:
    cfg = ctx.config
    p = cfg.link
    logic = LinkLogic(p, cfg.actuation, cfg.run.mode, cfg.run.speed_mps)
    if not desk_link_on(p, cfg.web.enabled):
        ctx.log.info("no desk keys in %s: desk link off, web commands only", p.keys_dir)
        run(ctx, logic, None)
        return
    remote = Bus(ctx.runtime_dir, "link.tcp", ctx.log, tcp=tcp_links(p.bind, p.keys_dir))
    try:
        run(ctx, logic, remote)
    finally:
        remote.close()


def run(ctx: ActorContext, logic: LinkLogic, remote: Bus | None) -> None:
    """The link's loop; `remote` is the desk side (None: web only). Desk and web commands go through the one
    LinkLogic, whose lease lets one client drive at a time (deepnncar/lease.py)."""
    cfg = ctx.config
    p = cfg.link
    a = cfg.actuation
    bus = ctx.bus
    sources = [bus.puller("web.command")] if cfg.web.enabled else []
    telemetry_out = frames_out = None
    if remote is not None:
        sources.append(remote.puller("link.command"))
        telemetry_out = remote.publisher("link.telemetry")
        frames_out = remote.publisher("link.frames")
        ctx.log.info("listening on %s (+1 telemetry, +2 frames)", sources[-1].address)
    control = bus.publisher("link.control")
    images = bus.subscriber("camera.image")
    frames = FrameReader(ctx.runtime_dir, bus.dims)
    feeds = [bus.subscriber("opto.speed"), bus.subscriber("dma.trace"), bus.subscriber("gpio.actuation")]
    thermometer = open_thermometer(cfg, bus, ctx.log)
    seen = Telemetry()
    recorder: RecorderThread | None = None
    latest: FrameMsg | None = None
    streamed_id = -1
    next_control = next_telemetry = next_stream = time.monotonic()
    last_control: tuple[Any, ...] = ()
    try:
        while not ctx.stopping:
            ready = bus.poll([images, *feeds], 0) + poll_commands(bus, remote, sources)
            now = time.monotonic()
            heard = False
            for source in sources:
                while (msg := source.recv(0)) is not None:
                    logic.on_command(msg, now)
                    heard = True
            for sock in ready:
                if sock is images:
                    latest = images.recv_latest(0) or latest
                elif sock not in sources:
                    while (m := sock.recv(0)) is not None:
                        seen.on(m)
            logic.tick(now)
            state = logic.control(now)
            key = (state.mode, state.estop, state.recording, state.client_alive)
            if key != last_control:
                ctx.log.info(
                    "mode %s, e-stop %s (%s), recording %s, client %s", *key[:2], state.reason or "-", *key[2:]
                )
            if heard or key != last_control or now >= next_control:  # changes reach the DMA at once
                control.send(state)
                last_control = key
                next_control = now + p.control_period_s
            if latest is not None and latest.frame_id != streamed_id:
                streamed_id = latest.frame_id
                image = frames.copy(latest)  # a copy: the recorder's thread writes it later; None if overwritten
                if image is not None and state.recording and logic.driving(now):
                    if recorder is None:
                        recorder = RecorderThread(Path(p.dataset_dir).expanduser(), ctx.log)
                    recorder.put(image, seen.steering_duty, seen.throttle_duty, seen.speed_mps, now)
                if image is not None and frames_out is not None and now >= next_stream:
                    send_frame(frames_out, latest, image, p.jpeg_quality)
                    next_stream = max(next_stream + 1.0 / p.stream_hz, now - 0.5 / p.stream_hz)
            if telemetry_out is not None and now >= next_telemetry:
                temperature = thermometer.read_celsius() if thermometer is not None else None
                records = recorder.records if recorder is not None else 0
                telemetry_out.send(telemetry_message(logic, seen, a, now, records, temperature))
                next_telemetry = now + 1.0 / p.telemetry_hz
            ctx.heartbeat(now)
    finally:
        control.send(msgspec.structs.replace(logic.control(time.monotonic()), estop=True, reason="link down"))
        if recorder is not None:
            recorder.close()


def poll_commands(bus: Bus, remote: Bus | None, sources: list[Any]) -> list[Any]:
    """Wait up to POLL_MS for a command from either side (desk sockets belong to the remote Bus)."""
    local = [s for s in sources if s.bus is bus]
    if remote is None:
        return bus.poll(local, POLL_MS)
    return bus.poll(local, 0) + remote.poll([s for s in sources if s.bus is remote], POLL_MS)


def send_frame(frames_out: Publisher, msg: FrameMsg, image: np.ndarray, quality: int) -> None:
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if ok:
        frames_out.send(Jpeg(frame_id=msg.frame_id, t_capture=msg.t_capture, jpeg=jpeg.reshape(-1)))


def telemetry_message(
    logic: LinkLogic, seen: Telemetry, a: Any, now: float, records: int, temperature: float | None
) -> TelemetryMsg:
    s = logic.state
    return TelemetryMsg(
        mode=s.mode,  # type: ignore[arg-type]  # LinkState.mode is one of MODES
        estop=s.estop,
        reason=s.reason,
        recording=s.recording,
        records=records,
        client_alive=logic.alive(now),
        last_seq=s.last_seq,
        speed_mps=min(10.0, seen.speed_mps),
        set_speed_mps=s.set_speed_mps,
        **seen.trace,
        temperature_c=temperature,
        steering_duty=seen.steering_duty,
        throttle_duty=seen.throttle_duty,
        steering_duty_range=list(a.steering_duty_range),
        neutral_steering_duty=a.neutral_steering_duty,
        neutral_throttle_duty=a.neutral_throttle_duty,
        throttle_curve_duty=[d for d, _ in a.throttle_curve],
        throttle_curve_mps=[v for _, v in a.throttle_curve],
        driver=logic.driver(now),
        t=now,
    )
