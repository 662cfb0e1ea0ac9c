"""Pure input handling of the desk client: gamepad/keyboard events -> driver state -> client_command fields.

Xbox mapping (docs/client.md): left stick steers; right trigger throttle, left trigger brakes (neutral: the ESC is
driven without reverse); A autonomous; X start/stop recording (switching to data-collection); Y livestream;
B emergency stop; Start resume after a stop; D-pad up/down set speed +-0.05 m/s; RB/LB throttle cap +-0.1 m/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydantic import BaseModel, ConfigDict, Field

from deepnncar import units
from deepnncar.actuation import ActuationParams
from deepnncar.messages import ClientCommand, Telemetry


class ClientParams(BaseModel):
    """Gamepad indices are SDL's for an Xbox pad on Linux (xpad / xone / Bluetooth xpadneo)."""

    model_config = ConfigDict(extra="forbid")

    axis_steer: int = Field(0, ge=0, description="left stick X")
    axis_brake: int = Field(2, ge=0, description="left trigger (-1 released .. 1 pressed)")
    axis_throttle: int = Field(5, ge=0, description="right trigger (-1 released .. 1 pressed)")
    button_a: int = Field(0, ge=0)
    button_b: int = Field(1, ge=0)
    button_x: int = Field(2, ge=0)
    button_y: int = Field(3, ge=0)
    button_lb: int = Field(4, ge=0)
    button_rb: int = Field(5, ge=0)
    button_start: int = Field(7, ge=0)
    deadzone: float = Field(0.08, ge=0.0, lt=0.5, description="stick/trigger values below this read 0")
    throttle_cap_mps: float = Field(0.5, ge=0.1, le=1.0, description="full right trigger = this speed (RB/LB)")
    cap_step_mps: float = Field(0.1, gt=0.0, le=0.5, description="RB/LB step")
    set_speed_step_mps: float = Field(0.05, gt=0.0, le=0.5, description="D-pad step of the set speed nu")
    rate_hz: float = Field(30.0, ge=30.0, le=120.0, description="commands (and heartbeats) per second")


BUTTON_REQUESTS = ("a", "b", "x", "y", "start")
REQUEST_OF = {"a": "autonomous", "b": "estop", "x": "record_toggle", "y": "livestream", "start": "resume"}
KEY_HELP = (
    "keyboard: arrows steer/throttle (down brakes), A autonomous, X record, Y livestream, "
    "B or Space e-stop, Enter resume, +/- set speed, ]/[ throttle cap, Esc quits"
)
PAD_HELP = (
    "pad: L-stick steer, RT throttle, LT brake, A auto, X record, Y livestream, B e-stop, Start resume, "
    "D-pad set speed, RB/LB cap"
)


_PAPER_CAR = ActuationParams()  # what the client assumes until the car's telemetry says otherwise


@dataclass
class Calibration:
    """The car's actuation calibration, as its telemetry reports it (the client maps to duty % with it)."""

    steering_duty_range: tuple[float, float] = _PAPER_CAR.steering_duty_range
    neutral_steering_duty: float = _PAPER_CAR.neutral_steering_duty
    neutral_throttle_duty: float = _PAPER_CAR.neutral_throttle_duty
    throttle_curve: list[tuple[float, float]] = field(default_factory=lambda: list(_PAPER_CAR.throttle_curve))
    from_car: bool = False  # False until the car's first telemetry: throttle stays neutral

    @classmethod
    def from_telemetry(cls, t: Telemetry) -> Calibration:
        lo, hi = t.steering_duty_range
        curve = list(zip(t.throttle_curve_duty, t.throttle_curve_mps, strict=True))
        return cls((lo, hi), t.neutral_steering_duty, t.neutral_throttle_duty, curve, True)


@dataclass
class DriverState:
    """What the human holds and has asked for."""

    steer: float = 0.0  # -1 full left .. 1 full right
    throttle: float = 0.0  # 0 .. 1
    brake: float = 0.0  # 0 .. 1
    throttle_cap_mps: float = 0.5
    set_speed_mps: float = 0.3
    request: str = ""
    request_id: int = 0
    quit: bool = False
    keys_held: set[str] = field(default_factory=set)

    def ask(self, request: str) -> None:
        self.request = request
        self.request_id += 1


def _dead(value: float, deadzone: float) -> float:
    return 0.0 if abs(value) < deadzone else max(-1.0, min(1.0, value))


def _trigger(value: float, deadzone: float) -> float:
    return _dead((value + 1.0) / 2.0, deadzone)  # SDL triggers rest at -1


def on_axis(s: DriverState, p: ClientParams, axis: int, value: float) -> None:
    if axis == p.axis_steer:
        s.steer = _dead(value, p.deadzone)
    elif axis == p.axis_throttle:
        s.throttle = _trigger(value, p.deadzone)
    elif axis == p.axis_brake:
        s.brake = _trigger(value, p.deadzone)


def _step(value: float, step: float, lo: float, hi: float) -> float:
    return round(min(hi, max(lo, value + step)), 3)


def on_button(s: DriverState, p: ClientParams, button: int) -> None:
    names = {p.button_a: "a", p.button_b: "b", p.button_x: "x", p.button_y: "y", p.button_start: "start"}
    if button in names:
        s.ask(REQUEST_OF[names[button]])
    elif button == p.button_rb:
        s.throttle_cap_mps = _step(s.throttle_cap_mps, p.cap_step_mps, 0.1, 1.0)
    elif button == p.button_lb:
        s.throttle_cap_mps = _step(s.throttle_cap_mps, -p.cap_step_mps, 0.1, 1.0)


def on_hat(s: DriverState, p: ClientParams, y: int) -> None:
    if y:
        s.set_speed_mps = _step(s.set_speed_mps, y * p.set_speed_step_mps, 0.0, 1.0)


def on_key(s: DriverState, p: ClientParams, key: str, down: bool) -> None:
    """Keyboard fallback; `key` is pygame.key.name() of the key."""
    if key in ("left", "right", "up", "down"):
        (s.keys_held.add if down else s.keys_held.discard)(key)
        s.steer = float(("right" in s.keys_held) - ("left" in s.keys_held))
        s.throttle = 1.0 if "up" in s.keys_held else 0.0
        s.brake = 1.0 if "down" in s.keys_held else 0.0
        return
    if not down:
        return
    simple = {
        "a": "autonomous",
        "x": "record_toggle",
        "y": "livestream",
        "b": "estop",
        "space": "estop",
        "return": "resume",
    }
    if key in simple:
        s.ask(simple[key])
    elif key in ("+", "=", "[+]"):
        on_hat(s, p, 1)
    elif key in ("-", "[-]"):
        on_hat(s, p, -1)
    elif key == "]":
        s.throttle_cap_mps = _step(s.throttle_cap_mps, p.cap_step_mps, 0.1, 1.0)
    elif key == "[":
        s.throttle_cap_mps = _step(s.throttle_cap_mps, -p.cap_step_mps, 0.1, 1.0)
    elif key == "escape":
        s.quit = True


def drive_duties(s: DriverState, cal: Calibration) -> tuple[float, float]:
    """(steering duty %, throttle duty %): stick -> the car's steering range; trigger -> speed up to the cap."""
    lo, hi = cal.steering_duty_range
    half = (hi - lo) / 2.0
    steering = cal.neutral_steering_duty + s.steer * half
    speed = 0.0 if s.brake > 0.0 or not cal.from_car else s.throttle * s.throttle_cap_mps
    throttle = units.throttle_mps_to_duty(speed, cal.throttle_curve) if speed > 0 else cal.neutral_throttle_duty
    return min(hi, max(lo, steering)), throttle


def command_message(s: DriverState, cal: Calibration, session: int, seq: int, t: float) -> ClientCommand:
    steering, throttle = drive_duties(s, cal)
    return ClientCommand(
        session=session,
        seq=seq,
        t_sent=t,
        steering_duty=steering,
        throttle_duty=throttle,
        set_speed_mps=s.set_speed_mps,
        request=s.request,  # type: ignore[arg-type]  # DriverState.ask takes CLIENT_REQUESTS only
        request_id=s.request_id,
    )
