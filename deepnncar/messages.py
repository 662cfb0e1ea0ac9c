"""Every message on the bus, declared once as a msgspec Struct: its fields, their types and ranges, its arrays.
Pure declarations (no I/O), so the brain builds and reads them as well as the actors.

A message type is one class below. The codec (deepnncar.messaging.codec) validates against the class on every
encode and decode (msgspec checks the constraints in C), and actors build and read the objects by attribute.
An array field is `Annotated[np.ndarray, Array(dtype, shape)]`; it travels in its own raw frame. A shape entry is
an exact size, None for any size, or a name looked up in the bus's `dims` (the camera's size comes from the config,
see `Config.image_dims`); a name the bus was not given means any size, still under `max_bytes`.
"""

from __future__ import annotations

import math
import sys
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Annotated, Any, ClassVar, Literal

import msgspec
import numpy as np
from msgspec import Meta

from deepnncar.errors import BadMessage

INT64_MAX = 2**63 - 1
UINT32_MAX = 2**32 - 1
FMAX = sys.float_info.max  # every float has bounds, so NaN and inf always fail validation

Dims = Mapping[str, int]


@dataclass(frozen=True)
class Array:
    """An array field's wire form: dtype as on the wire (explicit byte order) and shape (see the module doc)."""

    dtype: str
    shape: tuple[int | str | None, ...]
    max_bytes: int = 16 * 1024 * 1024

    def __post_init__(self) -> None:
        if np.dtype(self.dtype).str != self.dtype:
            raise ValueError(f"array: dtype {self.dtype!r} is not canonical ({np.dtype(self.dtype).str})")

    def want(self, dims: Dims) -> tuple[int | None, ...]:
        return tuple(dims.get(d) if isinstance(d, str) else d for d in self.shape)

    def check_shape(self, shape: tuple[int, ...], where: str, dims: Dims) -> None:
        want = self.want(dims)
        if len(shape) != len(want):
            raise BadMessage(f"{where}: {len(shape)}-d, expected {len(want)}-d {want}")
        if any(w is not None and g != w for g, w in zip(shape, want, strict=True)):
            raise BadMessage(f"{where}: shape {tuple(shape)}, expected {want}")
        if math.prod(shape) * np.dtype(self.dtype).itemsize > self.max_bytes:
            raise BadMessage(f"{where}: larger than {self.max_bytes} bytes")


# Field types: each carries its range; msgspec enforces it.
Label = Annotated[int, Meta(ge=0, le=INT64_MAX)]
Count = Label
Uint32 = Annotated[int, Meta(ge=0, le=UINT32_MAX)]
Time = Annotated[float, Meta(ge=0.0, le=FMAX)]  # monotonic seconds; never negative on Linux
Finite = Annotated[float, Meta(ge=-FMAX, le=FMAX)]
NonNeg = Annotated[float, Meta(ge=0.0, le=FMAX)]
Positive = Annotated[float, Meta(gt=0.0, le=FMAX)]
SpeedMps = Annotated[float, Meta(ge=0.0, le=10.0)]
SetSpeed = Annotated[float, Meta(ge=0.0, le=1.0)]
Weight = Annotated[float, Meta(ge=0.0, le=1.0)]
ThetaCv = Annotated[float, Meta(ge=10.0, le=20.0)]  # the OpenCV controller's duty, {10, 15, 20}
SteerDuty = Annotated[float, Meta(ge=5.0, le=25.0)]  # theta_lec, the client's steering
ThrottleDuty = Annotated[float, Meta(ge=10.0, le=20.0)]
RlSpeed = Annotated[float, Meta(ge=14.0, le=17.0)]
Duty = Annotated[float, Meta(ge=0.0, le=100.0)]  # any PWM duty %, as applied
LaneCount = Annotated[int, Meta(ge=0, le=2)]
Slot = Annotated[int, Meta(ge=0, le=255)]  # a slot of the camera's frame ring (deepnncar/messaging/frames.py)
Str = Annotated[str, Meta(max_length=256)]
Name = Annotated[str, Meta(max_length=64)]
Reason = Annotated[str, Meta(max_length=200)]
Segment = Literal["straight", "left", "right", "out"]
RlOp = Literal["ping", "import", "export"]
Mode = Literal["autonomous", "data-collection", "livestream"]  # paper 'Operating Modes'
# release: the driver lets go of the lease (deepnncar/lease.py)
ClientRequest = Literal[
    "", "autonomous", "data-collection", "livestream", "estop", "resume", "record_toggle", "release"
]
WebRequest = Literal[
    "", "autonomous", "data-collection", "livestream", "estop", "resume", "record_toggle", "release", "pause", "play"
]  # pause / play: the replay's controls

SEGMENTS = frozenset(typing.get_args(Segment))
MODES = frozenset(typing.get_args(Mode))
CLIENT_REQUESTS = frozenset(typing.get_args(ClientRequest))
WEB_REQUESTS = frozenset(typing.get_args(WebRequest))

Image = Annotated[np.ndarray, Array("|u1", ("camera_height", "camera_width", 3))]
Table = Annotated[np.ndarray, Array("<f8", (None,) * 5, max_bytes=64 * 1024 * 1024)]
Visits = Annotated[np.ndarray, Array("<i8", (None,) * 5, max_bytes=64 * 1024 * 1024)]
EMPTY_TABLE = np.zeros((0,) * 5, "<f8")
EMPTY_VISITS = np.zeros((0,) * 5, "<i8")


class CvOutput(msgspec.Struct, frozen=True):
    """The OpenCV controller's answer for one frame (deepnncar.decision; CvReply carries it with label and time)."""

    theta_cv: ThetaCv  # steering duty %, one of {10, 15, 20}
    lane_count: LaneCount
    segment: Segment  # M-hat
    stop: bool  # no lane seen


class RlOutput(msgspec.Struct, frozen=True):
    """The RL agent's answer: ensemble weights and the set speed (RlReply carries it)."""

    w_lec: Weight
    w_cv: Weight
    speed_pwm: RlSpeed  # nu_SET, throttle duty %


class Command(msgspec.Struct, frozen=True):
    """What goes to the GPIO actor (the `command` message carries it with the label and the times)."""

    steering_duty: SteerDuty  # theta_D, %
    throttle_duty: ThrottleDuty  # nu, %
    w_lec: Weight
    w_cv: Weight
    stop: bool
    source: Str  # who drove: "cv", "lec", "blend", "stop", "client", "link-stop"


class Msg(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Base of every message: `type` is its name on the wire and in the registry, `version` its schema version."""

    type: ClassVar[str]
    version: ClassVar[int] = 1


class Error(Msg, kw_only=True, frozen=True):
    """A REP server could not answer (malformed or unanswered request)."""

    type: ClassVar[str] = "error"
    reason: Reason
    label: Label | None = None


class ImageMsg(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "image"
    frame_id: Count
    t_capture: Time
    image: Image


class FrameMsg(Msg, kw_only=True, frozen=True):
    """A camera frame in the camera actor's shared-memory ring (deepnncar/messaging/frames.py): where, not the
    pixels."""

    type: ClassVar[str] = "frame"
    ring: Uint32
    slot: Slot
    frame_id: Count
    t_capture: Time


class Speed(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "speed"
    speed_mps: SpeedMps
    t_measured: Time


class Tick(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "tick"
    label: Label
    t_tick: Time


class TickReply(Msg, kw_only=True, frozen=True):
    """Sample L's fields, and where its frame is in the camera's ring (the DMA names it in the steer requests)."""

    type: ClassVar[str] = "tick_reply"
    label: Label
    frame_id: Count
    speed_mps: SpeedMps
    t_capture: Time
    t_published: Time
    ring: Uint32
    slot: Slot


class Sample(Msg, kw_only=True, frozen=True):
    """Sample L: the frame (in the camera's ring, see FrameMsg) and the speed the controllers answer label L from."""

    type: ClassVar[str] = "sample"
    label: Label
    frame_id: Count
    speed_mps: SpeedMps
    t_capture: Time
    t_published: Time
    ring: Uint32
    slot: Slot


class SteerRequest(Msg, kw_only=True, frozen=True):
    """Steer on sample L, whose frame is (ring, slot, frame_id) in the camera's ring; speed_pwm: the DMA's current
    throttle duty (nu), for controllers that use it."""

    type: ClassVar[str] = "steer_request"
    label: Label
    t_request: Time
    ring: Uint32
    slot: Slot
    frame_id: Count
    speed_pwm: ThrottleDuty | None = None


class CvReply(CvOutput, Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "cv_reply"
    label: Label
    t_done: Time


class LecReply(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "lec_reply"
    label: Label
    theta_lec: SteerDuty
    t_done: Time


class RlRequest(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "rl_request"
    label: Label
    theta_lec: SteerDuty
    theta_cv: ThetaCv
    lane_count: LaneCount
    speed_mps: SpeedMps
    t_request: Time


class RlJoin(Msg, kw_only=True, frozen=True):
    """DMA -> local RL actor, sent with the controllers' requests: decide on label L from the OpenCV controller's
    and the LEC's outputs for L as they publish them (cv.out, lec.out), so the RL's hop overlaps theirs."""

    type: ClassVar[str] = "rl_join"
    label: Label
    speed_mps: SpeedMps
    t_request: Time


class RlReply(RlOutput, Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "rl_reply"
    label: Label
    t_done: Time
    server_pid: Count


class CommandMsg(Command, Msg, kw_only=True, frozen=True):
    """GPIO clamps to the real ranges itself; the declaration only rejects nonsense."""

    type: ClassVar[str] = "command"
    label: Label
    t_tick: Time
    t_sent: Time


class Actuation(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "actuation"
    label: Label
    steering_duty: Duty
    throttle_duty: Duty
    neutral: bool
    reason: Str
    t_applied: Time


class Trace(Msg, kw_only=True, frozen=True):
    """One decision cycle; the resource manager's fields (rl_host ... pipeline_time_s) are optional."""

    type: ClassVar[str] = "trace"
    label: Label
    t_tick: Time
    t_sample: Time
    t_sent: Time
    w_lec: Weight
    w_cv: Weight
    steering_duty: Duty
    throttle_duty: Duty
    speed_mps: SpeedMps
    source: Str
    missed: Annotated[list[Name], Meta(max_length=16)]
    frame_id: Count
    t_capture: Time
    t_cv: Time | None = None
    t_lec: Time | None = None
    t_rl: Time | None = None
    theta_cv: ThetaCv | None = None
    theta_lec: SteerDuty | None = None
    lane_count: LaneCount | None = None
    segment: Segment | None = None
    rl_host: Name | None = None
    rl_server_pid: Count | None = None
    rl_event: Reason | None = None
    v_max_mps: NonNeg | None = None
    pipeline_time_s: Positive | None = None


class Vmax(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "vmax"
    speed_pwm_max: Finite
    v_max_mps: NonNeg
    pipeline_time_s: Positive


class Heartbeat(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "heartbeat"
    name: Name
    pid: Count
    t: Time
    rejected: Count
    handled: Count


class Pulses(Msg, kw_only=True, frozen=True):
    """Tachometer edges, µs (pigpio tick)."""

    type: ClassVar[str] = "pulses"
    ticks: Annotated[list[Uint32], Meta(max_length=4096)]


class Pwm(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "pwm"
    steering_duty: Duty
    throttle_duty: Duty
    t: Time


class Truth(Msg, kw_only=True, frozen=True):
    type: ClassVar[str] = "truth"
    time_s: Time
    x: Finite
    y: Finite
    heading: Finite
    speed_mps: Finite
    s: Finite
    lateral_offset_m: Finite
    segment: Name
    laps: Count
    out_of_track: Count
    interventions: Count
    distance_m: NonNeg
    temperature_c: Finite


class AgentState(Msg, kw_only=True, frozen=True):
    """QLearningAgent.state() and its Q-table, on import requests and export replies (docs/resource-manager.md);
    the arrays are 0-size unless the table travels."""

    w_index: Count | None = None
    nu_index: Count | None = None
    nu_max_index: Count | None = None  # the set speed as the agent's ceiling nu_MAX travels with it
    prev_state: Annotated[list[Count], Meta(max_length=4)] | None = None
    prev_action: Annotated[int, Meta(ge=-1, le=INT64_MAX)] | None = None
    run_steps: Count | None = None
    run_updates: Count | None = None
    updates: Count | None = None
    decisions: Count | None = None
    learning: bool | None = None
    shape: Annotated[list[Count], Meta(max_length=8)] | None = None
    table_digest: Name | None = None
    q: Table = msgspec.field(default_factory=lambda: EMPTY_TABLE)
    visits: Visits = msgspec.field(default_factory=lambda: EMPTY_VISITS)


class RlControl(AgentState, kw_only=True, frozen=True):
    """Move the RL task: ping, import (agent state + Q-table in, serve from now on), export (out, stop)."""

    type: ClassVar[str] = "rl_control"
    op: RlOp
    label: Label
    t_request: Time


class RlControlReply(AgentState, kw_only=True, frozen=True):
    type: ClassVar[str] = "rl_control_reply"
    op: RlOp
    label: Label
    ok: bool
    active: bool
    server_pid: Count
    t_done: Time
    reason: Reason | None = None


class Offload(Msg, kw_only=True, frozen=True):
    """RM -> DMA: where the RL task should run; a new epoch is a new decision."""

    type: ClassVar[str] = "offload"
    state: Literal["onboard", "offloaded"]
    epoch: Count
    reason: Reason
    t: Time
    device: Name | None = None
    forecast_c: Finite | None = None
    temperature_c: Finite | None = None


class CpuLoad(Msg, kw_only=True, frozen=True):
    """RM -> simulated world: the stack's CPU load scaled to a Pi 3, in [0, 1]."""

    type: ClassVar[str] = "cpu_load"
    load: Weight
    t: Time


class ClientCommand(Msg, kw_only=True, frozen=True):
    """Desk client -> car, >= 30 Hz; each is also the client's heartbeat; a request applies once per
    (session, request_id) (deepnncar/link.py, docs/client.md)."""

    type: ClassVar[str] = "client_command"
    session: Uint32
    seq: Count
    t_sent: Time
    steering_duty: SteerDuty
    throttle_duty: ThrottleDuty
    set_speed_mps: SetSpeed
    request: ClientRequest
    request_id: Count


class LinkControl(Msg, kw_only=True, frozen=True):
    """Link actor -> DMA (and web): the mode, the e-stop, the client's drive command, who drives."""

    type: ClassVar[str] = "link_control"
    mode: Mode
    estop: bool
    reason: Name
    client_alive: bool
    steering_duty: SteerDuty
    throttle_duty: ThrottleDuty
    set_speed_mps: SetSpeed
    recording: bool
    t_sent: Time
    driver: Uint32 | None = None


class Telemetry(Msg, kw_only=True, frozen=True):
    """Car -> desk client, ~10 Hz: state, telemetry and the car's actuation calibration."""

    type: ClassVar[str] = "telemetry"
    mode: Mode
    estop: bool
    reason: Name
    recording: bool
    records: Count
    client_alive: bool
    last_seq: Count
    speed_mps: SpeedMps
    set_speed_mps: SetSpeed
    steering_duty: Duty
    throttle_duty: Duty
    steering_duty_range: Annotated[list[Duty], Meta(max_length=2)]
    neutral_steering_duty: Duty
    neutral_throttle_duty: Duty
    throttle_curve_duty: Annotated[list[Duty], Meta(max_length=32)]
    throttle_curve_mps: Annotated[list[SpeedMps], Meta(max_length=32)]
    t: Time
    theta_lec: SteerDuty | None = None
    theta_cv: ThetaCv | None = None
    w_lec: Weight | None = None
    w_cv: Weight | None = None
    pipeline_time_ms: NonNeg | None = None
    temperature_c: Finite | None = None
    driver: Uint32 | None = None


class SupervisorStatus(Msg, kw_only=True, frozen=True):
    """Supervisor -> web: restarts per actor (actors[i] restarted restarts[i] times)."""

    type: ClassVar[str] = "supervisor_status"
    actors: Annotated[list[Name], Meta(max_length=64)]
    restarts: Annotated[list[Count], Meta(max_length=64)]
    t: Time


class WebInput(Msg, kw_only=True, frozen=True):
    """Browser -> web actor over its WebSocket (JSON), >= 30 Hz while the page is open: a key event, the pad's
    state, a control button, or only the heartbeat (docs/web.md)."""

    type: ClassVar[str] = "web_input"
    seq: Count
    key: Annotated[str, Meta(max_length=16)] | None = None
    down: bool | None = None
    pad_axes: Annotated[list[Annotated[float, Meta(ge=-1.0, le=1.0)]], Meta(max_length=8)] | None = None
    pad_buttons: Annotated[list[Weight], Meta(max_length=24)] | None = None
    request: WebRequest | None = None
    set_speed_mps: SetSpeed | None = None
    seek_s: NonNeg | None = None


class Jpeg(Msg, kw_only=True, frozen=True):
    """Car -> desk client: one JPEG-encoded camera frame (cv2.imencode)."""

    type: ClassVar[str] = "jpeg"
    frame_id: Count
    t_capture: Time
    jpeg: Annotated[np.ndarray, Array("|u1", (None,), max_bytes=2 * 1024 * 1024)]


@dataclass(frozen=True)
class Spec:
    """What the codec needs about one message class, read once from its declaration."""

    cls: type[Msg]
    fields: tuple[str, ...]  # scalar fields, in declaration order
    arrays: Mapping[str, Array]
    required_arrays: frozenset[str]  # the arrays without a default (AgentState's table has one: 0-size)

    @property
    def name(self) -> str:
        return self.cls.type


def _spec(cls: type[Msg]) -> Spec:
    fields: list[str] = []
    arrays: dict[str, Array] = {}
    required: set[str] = set()
    hints = typing.get_type_hints(cls, include_extras=True)
    for f in msgspec.structs.fields(cls):
        marker = [m for m in getattr(hints[f.name], "__metadata__", ()) if isinstance(m, Array)]
        if not marker:
            fields.append(f.name)
            continue
        arrays[f.name] = marker[0]
        if f.required:
            required.add(f.name)
    return Spec(cls, tuple(fields), MappingProxyType(arrays), frozenset(required))


def _concrete(base: type[Msg]) -> list[type[Msg]]:
    out: list[type[Msg]] = []
    for sub in base.__subclasses__():
        out.extend([sub] if "type" in sub.__dict__ else _concrete(sub))
    return out


SPECS: Mapping[str, Spec] = MappingProxyType({c.type: _spec(c) for c in _concrete(Msg)})


def spec(name: str) -> Spec:
    """The declaration of the message called `name`; KeyError names it when unknown."""
    try:
        return SPECS[name]
    except KeyError:
        raise KeyError(f"no message type named {name!r}") from None


def fields_from(cls: type[msgspec.Struct], source: object) -> dict[str, Any]:
    """The attributes of `source` that `cls` declares (an object with more fields, or a reply extending `cls`)."""
    return {name: getattr(source, name) for name in cls.__struct_fields__}


def fields_of(msg: Msg) -> dict[str, Any]:
    """The scalar fields as a plain dict (optional ones present as None): what a recording stores."""
    return {k: getattr(msg, k) for k in SPECS[msg.type].fields}
