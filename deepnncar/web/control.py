"""Browsers as drivers, pure: their key and pad events -> the desk client's driver state -> client_command fields.

The mapping is the desk client's own code (deepnncar/client/controls.py): a browser key is turned into the pygame
key name and a pad's state (the Gamepad API's "standard" layout) into the SDL axis and button events of an Xbox pad,
then `on_key` / `on_axis` / `on_button` / `on_hat` apply them. One browser drives at a time (deepnncar/lease.py):
the first to press a drive key, a pad control or a control button takes the lease; others watch. Anyone may press
the e-stop. Commands are forwarded to the link actor, which holds the car-wide lease (desk clients and the web).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec

from deepnncar.actuation import ActuationParams
from deepnncar.client.controls import (
    Calibration,
    ClientParams,
    DriverState,
    command_message,
    on_axis,
    on_button,
    on_hat,
    on_key,
)
from deepnncar.lease import Lease
from deepnncar.messages import ClientCommand, WebInput

# KeyboardEvent.key -> pygame.key.name(), for the keys the desk client knows
BROWSER_KEYS = {
    "ArrowLeft": "left",
    "ArrowRight": "right",
    "ArrowUp": "up",
    "ArrowDown": "down",
    " ": "space",
    "Enter": "return",
    "a": "a",
    "b": "b",
    "x": "x",
    "y": "y",
    "A": "a",
    "B": "b",
    "X": "x",
    "Y": "y",
    "+": "+",
    "=": "=",
    "-": "-",
    "]": "]",
    "[": "[",
}
# Gamepad API "standard" layout: buttons 6/7 are the triggers (0..1), 12/13 the D-pad up/down
PAD_TRIGGER_LEFT, PAD_TRIGGER_RIGHT, PAD_DPAD_UP, PAD_DPAD_DOWN = 6, 7, 12, 13
PAD_FACE = {
    0: "button_a",
    1: "button_b",
    2: "button_x",
    3: "button_y",
    4: "button_lb",
    5: "button_rb",
    9: "button_start",
}
UI_REQUESTS = frozenset({"autonomous", "data-collection", "livestream", "estop", "resume", "record_toggle"})


def calibration_of(a: ActuationParams) -> Calibration:
    """The car's own calibration: the web actor runs on the car, so it knows it from the start."""
    lo, hi = a.steering_duty_range
    return Calibration(
        (lo, hi),
        a.neutral_steering_duty,
        a.neutral_throttle_duty,
        [(duty, speed) for duty, speed in a.throttle_curve],
        True,
    )


@dataclass
class Browser:
    state: DriverState
    seq: int = 0
    buttons: list[float] = field(default_factory=list)  # the pad's previous buttons, for press edges
    forwarded_request_id: int = 0
    refused_request_id: int = 0  # pressed while another browser drove: never sent later


class WebControl:
    """All connected browsers, the lease among them, and what goes to the link actor."""

    def __init__(
        self, actuation: ActuationParams, timeout_s: float, set_speed_mps: float, params: ClientParams | None = None
    ) -> None:
        self.params = params or ClientParams()
        self.cal = calibration_of(actuation)
        self.lease: Lease[int] = Lease(timeout_s)
        self.set_speed_mps = set_speed_mps
        self.browsers: dict[int, Browser] = {}

    def connect(self, session: int) -> None:
        state = DriverState(throttle_cap_mps=self.params.throttle_cap_mps, set_speed_mps=self.set_speed_mps)
        self.browsers[session] = Browser(state)

    def disconnect(self, session: int, now: float) -> list[ClientCommand]:
        """A closed page lets go at once."""
        browser = self.browsers.pop(session, None)
        if browser is None or not self.lease.release(session, now):
            return []
        browser.state.ask("release")
        return [self._command(session, browser, now)]

    def driver(self, now: float) -> int | None:
        return self.lease.holder(now)

    def on_input(self, session: int, msg: WebInput, now: float) -> list[ClientCommand]:
        """One web_input message (validated) from a browser -> the client_commands to forward."""
        browser = self.browsers.get(session)
        if browser is None:
            return []
        s = browser.state
        browser.seq = msg.seq
        wants = self._apply(browser, msg)
        if msg.request == "release":
            if not self.lease.release(session, now):
                return []
            s.ask("release")
            return [self._command(session, browser, now)]
        if not (self.lease.refresh(session, now) or (wants and self.lease.acquire(session, now))):
            out = self._watcher_estop(session, browser, now)
            browser.refused_request_id = s.request_id
            return out
        return [self._command(session, browser, now)]

    def _watcher_estop(self, session: int, browser: Browser, now: float) -> list[ClientCommand]:
        """A watcher may stop the car (once per press); nothing else it sends goes on."""
        s = browser.state
        if s.request != "estop" or s.request_id == browser.forwarded_request_id:
            return []
        return [self._command(session, browser, now)]

    def _command(self, session: int, browser: Browser, now: float) -> ClientCommand:
        browser.forwarded_request_id = browser.state.request_id
        cmd = command_message(browser.state, self.cal, session, browser.seq, now)
        if browser.state.request_id == browser.refused_request_id and cmd.request != "estop":
            cmd = msgspec.structs.replace(cmd, request="")  # a request refused while watching is dropped, not queued
        return cmd

    def _apply(self, browser: Browser, msg: WebInput) -> bool:
        """Apply the message's events to the driver state; True when it holds driving input (which takes a free
        lease; a bare heartbeat only keeps one)."""
        s, p = browser.state, self.params
        wants = False
        request = msg.request or ""
        if request in UI_REQUESTS:
            s.ask(request)
            wants = request != "estop"
        if msg.set_speed_mps is not None:
            s.set_speed_mps = round(msg.set_speed_mps, 3)
            wants = True
        key = BROWSER_KEYS.get(msg.key or "")
        if key is not None:
            before = s.request_id
            on_key(s, p, key, bool(msg.down))
            wants = wants or key in ("left", "right", "up", "down") or (s.request_id != before and s.request != "estop")
        if msg.pad_axes is not None and msg.pad_buttons is not None:
            wants = self._pad(browser, list(msg.pad_axes), list(msg.pad_buttons)) or wants
        return wants

    def _pad(self, browser: Browser, axes: list[float], buttons: list[float]) -> bool:
        s, p = browser.state, self.params
        if axes:
            on_axis(s, p, p.axis_steer, axes[0])
        if len(buttons) > PAD_TRIGGER_RIGHT:
            on_axis(s, p, p.axis_throttle, 2.0 * buttons[PAD_TRIGGER_RIGHT] - 1.0)
            on_axis(s, p, p.axis_brake, 2.0 * buttons[PAD_TRIGGER_LEFT] - 1.0)
        before = s.request_id
        pressed = [
            i for i, v in enumerate(buttons) if v > 0.5 and not (i < len(browser.buttons) and browser.buttons[i] > 0.5)
        ]
        browser.buttons = buttons
        for i in pressed:
            if i in PAD_FACE:
                on_button(s, p, getattr(p, PAD_FACE[i]))
            elif i in (PAD_DPAD_UP, PAD_DPAD_DOWN):
                on_hat(s, p, 1 if i == PAD_DPAD_UP else -1)
        moved = s.steer != 0.0 or s.throttle > 0.0 or s.brake > 0.0
        return moved or bool(pressed and not (s.request_id != before and s.request == "estop"))
