"""The desk client program (pygame): input -> commands at >= 30 Hz; frames + telemetry -> live view with lanes.

Runs headless too (SDL_VIDEODRIVER=dummy): `--script` injects timed events with pygame.event.post, `--driver lanes`
is a scripted driver that steers from the lane detection it sees in the live view (like a person watching the
screen), and `--screenshot` saves the window.
"""

from __future__ import annotations

import functools
import json
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from deepnncar.atomic import atomic_path
from deepnncar.client.controls import (
    KEY_HELP,
    PAD_HELP,
    Calibration,
    ClientParams,
    DriverState,
    command_message,
    on_axis,
    on_button,
    on_hat,
    on_key,
)
from deepnncar.errors import UserError
from deepnncar.lane_detection import LaneDetection, LaneDetectionParams, LaneDetector, overlay
from deepnncar.link import link_addresses
from deepnncar.messages import ClientCommand, Telemetry, fields_of
from deepnncar.messaging.bus import Bus, TcpLink
from deepnncar.messaging.curve import CurveClient

VIEW_W, VIEW_H = 640, 480  # the 320x240 frame, doubled
PANEL_W = 330
WINDOW = (VIEW_W + PANEL_W, VIEW_H)


class Sender:
    """Sends the newest command at a fixed rate from its own thread (and its own Bus: zmq sockets are per
    thread), so decoding, lane detection, drawing or saving a screenshot never delays the heartbeat."""

    def __init__(self, link: TcpLink, rate_hz: float) -> None:
        self._link = link
        self._period = 1.0 / rate_hz
        self._lock = threading.Lock()
        self._make: Callable[[int, float], ClientCommand] | None = None
        self._stop = threading.Event()
        self.sent = 0
        self._thread = threading.Thread(target=self._run, name="client-sender", daemon=True)
        self._thread.start()

    def update(self, make: Callable[[int, float], ClientCommand]) -> None:
        """`make(seq, t)` builds the next command from the current input state."""
        with self._lock:
            self._make = make

    def _run(self) -> None:
        with Bus(None, "client.sender", tcp={"link.command": self._link}) as bus:
            push = bus.pusher("link.command", hwm=4)  # a stale command queued for later is no use
            next_send = time.monotonic()
            while not self._stop.is_set():
                with self._lock:
                    make = self._make
                if make is not None:
                    self.sent += 1
                    push.send(make(self.sent, time.monotonic()))
                next_send = max(next_send + self._period, time.monotonic() - self._period)
                self._stop.wait(max(0.0, next_send - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


class ClientLink:
    """The desk end: PUSH commands (Sender thread), SUB telemetry and frames, all CURVE clients of the car. Tcp
    only, so no runtime directory: a killed client leaves nothing behind."""

    def __init__(self, car: str, secret: Path, car_public: Path, rate_hz: float) -> None:
        curve = CurveClient(secret, car_public)
        cmd, tel, frames = link_addresses(car)
        self.bus = Bus(
            None,
            "client",
            tcp={"link.telemetry": TcpLink(tel, curve), "link.frames": TcpLink(frames, curve)},
        )
        self.telemetry = self.bus.subscriber("link.telemetry")
        self.frames = self.bus.subscriber("link.frames")
        self.sender = Sender(TcpLink(cmd, curve), rate_hz)

    def close(self) -> None:
        self.sender.close()
        self.bus.close()


@dataclass
class View:
    """The newest of what the car sent, and the lane detection on the newest frame."""

    telemetry: Telemetry | None = None
    frame: np.ndarray | None = None
    frame_id: int = -1
    frames: int = 0
    detection: LaneDetection | None = None
    t_telemetry: float = 0.0
    fps: list[float] = field(default_factory=list)


def receive(link: ClientLink, view: View, detector: LaneDetector, now: float) -> bool:
    """Take what arrived; True when there is a new frame."""
    tel = link.telemetry.recv_latest(0)
    if tel is not None:
        view.telemetry, view.t_telemetry = tel, now
    msg = link.frames.recv_latest(0)
    if msg is None:
        return False
    image = cv2.imdecode(msg.jpeg, cv2.IMREAD_COLOR)
    if image is None:
        return False
    view.frame, view.frame_id = image, msg.frame_id
    view.frames += 1
    view.detection = detector.detect(image)
    view.fps = [*view.fps[-29:], now]
    return True


def _fmt(value: Any, spec: str = ".2f", unit: str = "") -> str:
    return "-" if value is None else f"{value:{spec}}{unit}"


def panel_lines(view: View, state: DriverState, now: float, pad: bool) -> list[tuple[str, tuple[int, int, int]]]:
    t = view.telemetry
    white, grey, red, green = (235, 235, 235), (150, 150, 150), (255, 80, 80), (90, 230, 90)
    if t is None or now - view.t_telemetry > 1.0:
        head = [("NO LINK to the car", red)]
    else:
        head = [
            (f"mode  {t.mode}", white),
            ("E-STOP: " + t.reason if t.estop else "running", red if t.estop else green),
            (
                f"recording  {'ON' if t.recording else 'off'}  ({t.records} records)",
                red if t.recording else white,
            ),
        ]
    lines = list(head)
    if t is not None:
        lines += [
            (f"speed  {t.speed_mps:.2f} m/s   set nu {t.set_speed_mps:.2f} m/s", white),
            (f"theta_L {_fmt(t.theta_lec)}   theta_C {_fmt(t.theta_cv)} %", white),
            (f"W_L {_fmt(t.w_lec)}   W_C {_fmt(t.w_cv)}", white),
            (f"T_R {_fmt(t.pipeline_time_ms, '.0f', ' ms')}   temp {_fmt(t.temperature_c, '.1f', ' C')}", white),
            (f"PWM steer {t.steering_duty:.2f} %  throttle {t.throttle_duty:.3f} %", white),
        ]
    det = view.detection
    lanes = "-" if det is None else f"{'L' if det.left_lane else '.'}{'R' if det.right_lane else '.'}"
    fps = (len(view.fps) - 1) / (view.fps[-1] - view.fps[0]) if len(view.fps) > 1 else 0.0
    lines += [
        (f"lanes {lanes}   frames {view.frames}  {fps:.0f} fps", white),
        (f"stick {state.steer:+.2f}  throttle {state.throttle:.2f}  brake {state.brake:.2f}", grey),
        (f"throttle cap {state.throttle_cap_mps:.1f} m/s", grey),
        ("input: gamepad" if pad else "input: keyboard (no gamepad)", grey),
    ]
    help_text = PAD_HELP if pad else KEY_HELP
    words, line = help_text.split(), ""
    for word in words:  # wrap the help to the panel
        if len(line) + len(word) > 42:
            lines.append((line, grey))
            line = ""
        line = f"{line} {word}".strip()
    lines.append((line, grey))
    return lines


class Screen:
    def __init__(self, pygame: Any, lane_params: LaneDetectionParams) -> None:
        self.pg = pygame
        self.surface = pygame.display.set_mode(WINDOW)
        pygame.display.set_caption("DeepNNCar client")
        self.font = pygame.font.Font(None, 22)
        self.lane_params = lane_params

    def draw(self, view: View, state: DriverState, now: float, pad: bool) -> None:
        pg = self.pg
        self.surface.fill((25, 25, 30))
        if view.frame is not None:
            image = view.frame if view.detection is None else overlay(view.frame, view.detection, self.lane_params)
            rgb = cv2.cvtColor(cv2.resize(image, (VIEW_W, VIEW_H)), cv2.COLOR_BGR2RGB)
            self.surface.blit(pg.image.frombuffer(rgb.tobytes(), (VIEW_W, VIEW_H), "RGB"), (0, 0))
        else:
            self.surface.blit(self.font.render("waiting for frames...", True, (200, 200, 200)), (20, 20))
        y = 10
        for text, color in panel_lines(view, state, now, pad):
            self.surface.blit(self.font.render(text, True, color), (VIEW_W + 10, y))
            y += 22
        pg.display.flip()

    def save(self, path: Path) -> None:
        with atomic_path(path, durable=False) as tmp:
            self.pg.image.save(self.surface, str(tmp))


def load_script(path: Path) -> list[dict[str, Any]]:
    """Timed input events, one JSON object a line: {"t": 1.5, "key": "x"} | {"t": 2, "button": 1} |
    {"t": 2, "axis": 5, "value": 1.0} | {"t": 3, "hat": 1} | {"t": 9, "quit": true}."""
    events = []
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise UserError(str(path), f"cannot read the script ({exc.strerror})") from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            ev = json.loads(line)
            float(ev["t"])
        except (ValueError, KeyError, TypeError):
            raise UserError(f"{path}:{n}", "expected a JSON object with a numeric 't'") from None
        events.append(ev)
    return sorted(events, key=lambda e: float(e["t"]))


def post_scripted(pygame: Any, script: list[dict[str, Any]], elapsed: float) -> None:
    """Post the events that are due as real pygame events (so they go through the same handlers)."""
    while script and float(script[0]["t"]) <= elapsed:
        ev = script.pop(0)
        if "key" in ev:
            code = pygame.key.key_code(ev["key"])
            for kind in (pygame.KEYDOWN, pygame.KEYUP) if ev.get("tap", True) else (pygame.KEYDOWN,):
                pygame.event.post(pygame.event.Event(kind, key=code, mod=0, unicode="", scancode=0))
        elif "button" in ev:
            pygame.event.post(pygame.event.Event(pygame.JOYBUTTONDOWN, joy=0, instance_id=0, button=ev["button"]))
        elif "axis" in ev:
            pygame.event.post(
                pygame.event.Event(
                    pygame.JOYAXISMOTION, joy=0, instance_id=0, axis=ev["axis"], value=float(ev["value"])
                )
            )
        elif "hat" in ev:
            pygame.event.post(
                pygame.event.Event(pygame.JOYHATMOTION, joy=0, instance_id=0, hat=0, value=(0, int(ev["hat"])))
            )
        elif ev.get("quit"):
            pygame.event.post(pygame.event.Event(pygame.QUIT))


def lane_driver_events(pygame: Any, det: LaneDetection | None, p: ClientParams, throttle: float) -> None:
    """The scripted driver: holds the right trigger and pushes the stick from the lanes it sees (the paper's
    OpenCV rule: only the left lane -> right, only the right lane -> left)."""
    steer = 0.0
    if det is not None and det.left_lane != det.right_lane:
        steer = 1.0 if det.left_lane else -1.0
    for axis, value in ((p.axis_steer, steer), (p.axis_throttle, 2.0 * throttle - 1.0)):
        pygame.event.post(pygame.event.Event(pygame.JOYAXISMOTION, joy=0, instance_id=0, axis=axis, value=value))


def handle(pygame: Any, event: Any, state: DriverState, p: ClientParams) -> None:
    if event.type == pygame.QUIT:
        state.quit = True
    elif event.type == pygame.JOYAXISMOTION:
        on_axis(state, p, event.axis, event.value)
    elif event.type == pygame.JOYBUTTONDOWN:
        on_button(state, p, event.button)
    elif event.type == pygame.JOYHATMOTION:
        on_hat(state, p, event.value[1])
    elif event.type in (pygame.KEYDOWN, pygame.KEYUP):
        on_key(state, p, pygame.key.name(event.key), event.type == pygame.KEYDOWN)


@dataclass
class ClientOptions:
    car: str
    secret: Path
    car_public: Path
    params: ClientParams = field(default_factory=ClientParams)
    lane_params: LaneDetectionParams = field(default_factory=LaneDetectionParams)
    duration_s: float | None = None
    script: list[dict[str, Any]] = field(default_factory=list)
    driver: str | None = None  # "lanes": the scripted lane-following driver
    driver_throttle: float = 0.6
    screenshot: Path | None = None
    screenshot_at_s: float | None = None


def run_client(opts: ClientOptions) -> dict[str, Any]:
    """The client's main loop; returns what it saw (frames, commands, last telemetry)."""
    import pygame

    for path in (opts.secret, opts.car_public):
        if not Path(path).is_file():
            raise UserError(str(path), "key file not found (see `deepnncar keys` and docs/client.md)")
    pygame.display.init()
    pygame.font.init()
    pygame.joystick.init()
    pads = [pygame.joystick.Joystick(i) for i in range(pygame.joystick.get_count())]
    pad_seen = bool(pads)  # or scripted gamepad events: show the pad's help then
    link = ClientLink(opts.car, opts.secret, opts.car_public, opts.params.rate_hz)
    screen = Screen(pygame, opts.lane_params)
    detector = LaneDetector(opts.lane_params)
    state = DriverState(throttle_cap_mps=opts.params.throttle_cap_mps)
    view = View()
    cal = Calibration()
    session = secrets.randbits(32)
    script = list(opts.script)
    period = 1.0 / opts.params.rate_hz
    t0 = time.monotonic()
    saved = False
    try:
        while not state.quit:
            now = time.monotonic()
            elapsed = now - t0
            if opts.duration_s is not None and elapsed >= opts.duration_s:
                break
            post_scripted(pygame, script, elapsed)
            if opts.driver == "lanes":
                lane_driver_events(pygame, view.detection, opts.params, opts.driver_throttle)
            for event in pygame.event.get():
                handle(pygame, event, state, opts.params)
                pad_seen = pad_seen or event.type in (pygame.JOYAXISMOTION, pygame.JOYBUTTONDOWN, pygame.JOYHATMOTION)
            new_frame = receive(link, view, detector, now)
            if view.telemetry is not None and not cal.from_car:
                cal = Calibration.from_telemetry(view.telemetry)
            snapshot = replace(state, keys_held=set())
            link.sender.update(functools.partial(command_message, snapshot, cal, session))
            if new_frame or now - view.t_telemetry < period:
                screen.draw(view, state, now, pad_seen)
            if (
                opts.screenshot is not None
                and not saved
                and view.frame is not None
                and (opts.screenshot_at_s is None or elapsed >= opts.screenshot_at_s)
            ):
                screen.draw(view, state, now, pad_seen)
                screen.save(opts.screenshot)
                saved = True
            time.sleep(0.005)
    finally:
        commands = link.sender.sent
        link.close()
        pygame.quit()
    return {
        "frames": view.frames,
        "commands": commands,
        "telemetry": None if view.telemetry is None else fields_of(view.telemetry),
        "screenshot": saved,
        "session": session,
        "requests": state.request_id,
    }
