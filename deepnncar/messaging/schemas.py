"""Declarative schemas for every message on the bus; every received message is checked against one.

A schema is a name, a version, typed fields and array specs. Adding a message type is one `Schema(...)` entry in
`_SCHEMAS` built from the field constructors below (`Int`, `Float`, `Bool`, `Str`, `List`, `ArraySpec`).
Validation raises `BadMessage` with a short reason naming the message and the field.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from deepnncar.errors import BadMessage

INT64_MAX = 2**63 - 1
UINT32_MAX = 2**32 - 1
MAX_STR_LEN = 256  # default cap on any string field
MAX_LIST_LEN = 4096  # default cap on any list field


@dataclass(frozen=True)
class Int:
    """An integer (bool is refused even though Python treats it as an int)."""

    min: int | None = None
    max: int | None = INT64_MAX
    optional: bool = False

    def check(self, value: Any, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise BadMessage(f"{where}: expected int, got {type(value).__name__}")
        if self.min is not None and value < self.min:
            raise BadMessage(f"{where}: {value} < min {self.min}")
        if self.max is not None and value > self.max:
            raise BadMessage(f"{where}: {value} > max {self.max}")
        return value


@dataclass(frozen=True)
class Float:
    """A finite float (ints are accepted and converted); `gt` is an exclusive lower bound."""

    min: float | None = None
    max: float | None = None
    gt: float | None = None
    optional: bool = False

    def check(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise BadMessage(f"{where}: expected float, got {type(value).__name__}")
        try:
            out = float(value)
        except OverflowError:  # a huge int
            raise BadMessage(f"{where}: number too large") from None
        if not math.isfinite(out):
            raise BadMessage(f"{where}: not finite ({out})")
        if self.min is not None and out < self.min:
            raise BadMessage(f"{where}: {out} < min {self.min}")
        if self.max is not None and out > self.max:
            raise BadMessage(f"{where}: {out} > max {self.max}")
        if self.gt is not None and not out > self.gt:
            raise BadMessage(f"{where}: {out} must be > {self.gt}")
        return out


@dataclass(frozen=True)
class Bool:
    optional: bool = False

    def check(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise BadMessage(f"{where}: expected bool, got {type(value).__name__}")
        return value


@dataclass(frozen=True)
class Str:
    enum: frozenset[str] | None = None
    max_len: int = MAX_STR_LEN
    optional: bool = False

    def check(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise BadMessage(f"{where}: expected str, got {type(value).__name__}")
        if len(value) > self.max_len:
            raise BadMessage(f"{where}: string longer than {self.max_len}")
        if self.enum is not None and value not in self.enum:
            raise BadMessage(f"{where}: {value[:40]!r} not one of {sorted(self.enum)}")
        return value


@dataclass(frozen=True)
class List:
    """A homogeneous list; `item` is another field spec (its `optional` flag is ignored)."""

    item: Int | Float | Bool | Str
    max_len: int = MAX_LIST_LEN
    optional: bool = False

    def check(self, value: Any, where: str) -> list[Any]:
        if not isinstance(value, list | tuple):
            raise BadMessage(f"{where}: expected list, got {type(value).__name__}")
        if len(value) > self.max_len:
            raise BadMessage(f"{where}: list longer than {self.max_len}")
        return [self.item.check(v, f"{where}[{i}]") for i, v in enumerate(value)]


FieldSpec = Int | Float | Bool | Str | List


@dataclass(frozen=True)
class ArraySpec:
    """An array carried in its own raw frame. `shape` entries are exact sizes, or None for "any size"."""

    name: str
    dtype: str  # numpy dtype string as on the wire, e.g. "|u1", "<f4" (explicit byte order)
    shape: tuple[int | None, ...]
    max_bytes: int = 16 * 1024 * 1024

    def __post_init__(self) -> None:
        if np.dtype(self.dtype).str != self.dtype:
            raise ValueError(f"array {self.name}: dtype {self.dtype!r} is not canonical ({np.dtype(self.dtype).str})")

    def check_shape(self, shape: tuple[int, ...], where: str) -> None:
        if len(shape) != len(self.shape):
            raise BadMessage(f"{where}: {len(shape)}-d, expected {len(self.shape)}-d {self.shape}")
        for got, want in zip(shape, self.shape, strict=True):
            if want is not None and got != want:
                raise BadMessage(f"{where}: shape {shape}, expected {self.shape}")
        if math.prod(shape) * np.dtype(self.dtype).itemsize > self.max_bytes:
            raise BadMessage(f"{where}: larger than {self.max_bytes} bytes")


@dataclass(frozen=True)
class Schema:
    name: str
    version: int
    fields: Mapping[str, FieldSpec]
    arrays: tuple[ArraySpec, ...] = ()
    doc: str = ""
    _array_names: frozenset[str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", MappingProxyType(dict(self.fields)))
        object.__setattr__(self, "_array_names", frozenset(a.name for a in self.arrays))

    def array(self, name: str) -> ArraySpec | None:
        for spec in self.arrays:
            if spec.name == name:
                return spec
        return None

    def check_fields(self, fields: Any) -> dict[str, Any]:
        """The validated fields (floats normalised to float, absent optional ones None); raises BadMessage."""
        if not isinstance(fields, Mapping):
            raise BadMessage(f"{self.name}: fields are {type(fields).__name__}, not a map")
        unknown = [k for k in fields if k not in self.fields]
        if unknown:
            raise BadMessage(f"{self.name}: unknown field {str(unknown[0])[:40]!r}")
        out: dict[str, Any] = {}
        for key, spec in self.fields.items():
            if key not in fields or fields[key] is None:
                if spec.optional:
                    out[key] = None  # present as None so receivers can index every declared field
                    continue
                raise BadMessage(f"{self.name}: missing field {key!r}")
            out[key] = spec.check(fields[key], f"{self.name}.{key}")
        return out


# Shorthands for the schema table.
def _label() -> Int:
    return Int(min=0)


def _time(optional: bool = False) -> Float:
    return Float(min=0.0, optional=optional)  # monotonic seconds; never negative on Linux


SEGMENTS = frozenset({"straight", "left", "right", "out"})
RL_CONTROL_OPS = frozenset({"ping", "import", "export"})
MODES = frozenset({"autonomous", "data-collection", "livestream"})  # paper 'Operating Modes'
CLIENT_REQUESTS = frozenset(
    {"", "autonomous", "data-collection", "livestream", "estop", "resume", "record_toggle", "release"}
)  # release: the driver lets go of the lease (deepnncar/lease.py)
WEB_REQUESTS = CLIENT_REQUESTS | {"pause", "play"}  # pause / play: the replay's controls

# QLearningAgent.state() as optional flat fields (present on import requests and export replies)
_AGENT_STATE: dict[str, Int | Float | Bool | Str | List] = {
    "w_index": Int(min=0, optional=True),
    "nu_index": Int(min=0, optional=True),
    "nu_max_index": Int(min=0, optional=True),  # the set speed as the agent's ceiling nu_MAX travels with it
    "prev_state": List(Int(min=0), max_len=4, optional=True),
    "prev_action": Int(min=-1, optional=True),
    "run_steps": Int(min=0, optional=True),
    "run_updates": Int(min=0, optional=True),
    "updates": Int(min=0, optional=True),
    "decisions": Int(min=0, optional=True),
    "learning": Bool(optional=True),
    "shape": List(Int(min=0), max_len=8, optional=True),
    "table_digest": Str(max_len=64, optional=True),
}
# the Q-table (q, visits) when it travels; 0-size arrays when it does not
_QTABLE_ARRAYS = (
    ArraySpec("q", "<f8", (None,) * 5, max_bytes=64 * 1024 * 1024),
    ArraySpec("visits", "<i8", (None,) * 5, max_bytes=64 * 1024 * 1024),
)

_SCHEMAS: tuple[Schema, ...] = (
    Schema(
        "error",
        1,
        {"reason": Str(max_len=200), "label": Int(min=0, optional=True)},
        doc="a REP server could not answer (malformed or unanswered request)",
    ),
    Schema(
        "image", 1, {"frame_id": Int(min=0), "t_capture": _time()}, arrays=(ArraySpec("image", "|u1", (240, 320, 3)),)
    ),
    Schema("speed", 1, {"speed_mps": Float(min=0.0, max=10.0), "t_measured": _time()}),
    Schema("tick", 1, {"label": _label(), "t_tick": _time()}),
    Schema(
        "tick_reply",
        1,
        {
            "label": _label(),
            "frame_id": Int(min=0),
            "speed_mps": Float(min=0.0, max=10.0),
            "t_capture": _time(),
            "t_published": _time(),
        },
    ),
    Schema(
        "sample",
        1,
        {
            "label": _label(),
            "frame_id": Int(min=0),
            "speed_mps": Float(min=0.0, max=10.0),
            "t_capture": _time(),
            "t_published": _time(),
        },
        arrays=(ArraySpec("image", "|u1", (240, 320, 3)),),
    ),
    Schema(
        "steer_request",
        1,
        {"label": _label(), "t_request": _time(), "speed_pwm": Float(min=10.0, max=20.0, optional=True)},
        doc="speed_pwm: the DMA's current throttle duty (nu), for controllers that use it",
    ),
    Schema(
        "cv_reply",
        1,
        {
            "label": _label(),
            "theta_cv": Float(min=10.0, max=20.0),
            "lane_count": Int(min=0, max=2),
            "segment": Str(enum=SEGMENTS),
            "stop": Bool(),
            "t_done": _time(),
        },
    ),
    Schema("lec_reply", 1, {"label": _label(), "theta_lec": Float(min=5.0, max=25.0), "t_done": _time()}),
    Schema(
        "rl_request",
        1,
        {
            "label": _label(),
            "theta_lec": Float(min=5.0, max=25.0),
            "theta_cv": Float(min=10.0, max=20.0),
            "lane_count": Int(min=0, max=2),
            "speed_mps": Float(min=0.0, max=10.0),
            "t_request": _time(),
        },
    ),
    Schema(
        "rl_reply",
        1,
        {
            "label": _label(),
            "w_lec": Float(min=0.0, max=1.0),
            "w_cv": Float(min=0.0, max=1.0),
            "speed_pwm": Float(min=14.0, max=17.0),
            "t_done": _time(),
            "server_pid": Int(min=0),
        },
    ),
    Schema(
        "command",
        1,
        {
            "label": _label(),
            "steering_duty": Float(min=5.0, max=25.0),
            "throttle_duty": Float(min=10.0, max=20.0),
            "stop": Bool(),
            "w_lec": Float(min=0.0, max=1.0),
            "w_cv": Float(min=0.0, max=1.0),
            "source": Str(),
            "t_tick": _time(),
            "t_sent": _time(),
        },
        doc="GPIO clamps to the real ranges itself; the schema only rejects nonsense",
    ),
    Schema(
        "actuation",
        1,
        {
            "label": _label(),
            "steering_duty": Float(min=0.0, max=100.0),
            "throttle_duty": Float(min=0.0, max=100.0),
            "neutral": Bool(),
            "reason": Str(),
            "t_applied": _time(),
        },
    ),
    Schema(
        "trace",
        1,
        {
            "label": _label(),
            "t_tick": _time(),
            "t_sample": _time(),
            "t_cv": _time(True),
            "t_lec": _time(True),
            "t_rl": _time(True),
            "t_sent": _time(),
            "theta_cv": Float(min=10.0, max=20.0, optional=True),
            "theta_lec": Float(min=5.0, max=25.0, optional=True),
            "w_lec": Float(min=0.0, max=1.0),
            "w_cv": Float(min=0.0, max=1.0),
            "steering_duty": Float(min=0.0, max=100.0),
            "throttle_duty": Float(min=0.0, max=100.0),
            "speed_mps": Float(min=0.0, max=10.0),
            "lane_count": Int(min=0, max=2, optional=True),
            "segment": Str(enum=SEGMENTS, optional=True),
            "source": Str(),
            "missed": List(Str(max_len=64), max_len=16),
            "frame_id": Int(min=0),
            "t_capture": _time(),
            # resource manager (optional): who served RL this cycle, an offload event, nu_MAX in force
            "rl_host": Str(max_len=64, optional=True),
            "rl_server_pid": Int(min=0, optional=True),
            "rl_event": Str(max_len=200, optional=True),
            "v_max_mps": Float(min=0.0, optional=True),
            "pipeline_time_s": Float(gt=0.0, optional=True),
        },
    ),
    Schema("vmax", 1, {"speed_pwm_max": Float(), "v_max_mps": Float(min=0.0), "pipeline_time_s": Float(gt=0.0)}),
    Schema(
        "heartbeat",
        1,
        {"name": Str(max_len=64), "pid": Int(min=0), "t": _time(), "rejected": Int(min=0), "handled": Int(min=0)},
    ),
    Schema("pulses", 1, {"ticks": List(Int(min=0, max=UINT32_MAX))}, doc="tachometer edges, µs (pigpio tick)"),
    Schema(
        "pwm", 1, {"steering_duty": Float(min=0.0, max=100.0), "throttle_duty": Float(min=0.0, max=100.0), "t": _time()}
    ),
    Schema(
        "truth",
        1,
        {
            "time_s": _time(),
            "x": Float(),
            "y": Float(),
            "heading": Float(),
            "speed_mps": Float(),
            "s": Float(),
            "lateral_offset_m": Float(),
            "segment": Str(max_len=64),
            "laps": Int(min=0),
            "out_of_track": Int(min=0),
            "interventions": Int(min=0),
            "distance_m": Float(min=0.0),
            "temperature_c": Float(),
        },
    ),
    # --- resource manager (docs/resource-manager.md) ---
    Schema(
        "rl_control",
        1,
        {"op": Str(enum=RL_CONTROL_OPS), "label": _label(), "t_request": _time(), **_AGENT_STATE},
        arrays=_QTABLE_ARRAYS,
        doc="move the RL task: ping, import (agent state + Q-table in, serve from now on), export (out, stop)",
    ),
    Schema(
        "rl_control_reply",
        1,
        {
            "op": Str(enum=RL_CONTROL_OPS),
            "label": _label(),
            "ok": Bool(),
            "reason": Str(max_len=200, optional=True),
            "active": Bool(),
            "server_pid": Int(min=0),
            "t_done": _time(),
            **_AGENT_STATE,
        },
        arrays=_QTABLE_ARRAYS,
        doc="q/visits are empty (0-size) unless the table travels",
    ),
    Schema(
        "offload",
        1,
        {
            "state": Str(enum=frozenset({"onboard", "offloaded"})),
            "device": Str(max_len=64, optional=True),
            "epoch": Int(min=0),
            "reason": Str(max_len=200),
            "forecast_c": Float(optional=True),
            "temperature_c": Float(optional=True),
            "t": _time(),
        },
        doc="RM -> DMA: where the RL task should run; a new epoch is a new decision",
    ),
    Schema(
        "cpu_load",
        1,
        {"load": Float(min=0.0, max=1.0), "t": _time()},
        doc="RM -> simulated world: the stack's CPU load scaled to a Pi 3, in [0, 1]",
    ),
    # --- desk client link (deepnncar/link.py, actors/link.py, deepnncar/client/; docs/client.md) ---
    Schema(
        "client_command",
        1,
        {
            "session": Int(min=0, max=UINT32_MAX),
            "seq": Int(min=0),
            "t_sent": _time(),
            "steering_duty": Float(min=5.0, max=25.0),
            "throttle_duty": Float(min=10.0, max=20.0),
            "set_speed_mps": Float(min=0.0, max=1.0),
            "request": Str(enum=CLIENT_REQUESTS),
            "request_id": Int(min=0),
        },
        doc="desk client -> car, >= 30 Hz; each is also the client's heartbeat; a request applies once per "
        "(session, request_id)",
    ),
    Schema(
        "link_control",
        1,
        {
            "mode": Str(enum=MODES),
            "estop": Bool(),
            "reason": Str(max_len=64),
            "client_alive": Bool(),
            "steering_duty": Float(min=5.0, max=25.0),
            "throttle_duty": Float(min=10.0, max=20.0),
            "set_speed_mps": Float(min=0.0, max=1.0),
            "recording": Bool(),
            "driver": Int(min=0, max=UINT32_MAX, optional=True),
            "t_sent": _time(),
        },
        doc="link actor -> DMA (and web): the mode, the e-stop, the client's drive command, who drives",
    ),
    Schema(
        "telemetry",
        1,
        {
            "mode": Str(enum=MODES),
            "estop": Bool(),
            "reason": Str(max_len=64),
            "recording": Bool(),
            "records": Int(min=0),
            "client_alive": Bool(),
            "last_seq": Int(min=0),
            "speed_mps": Float(min=0.0, max=10.0),
            "set_speed_mps": Float(min=0.0, max=1.0),
            "theta_lec": Float(min=5.0, max=25.0, optional=True),
            "theta_cv": Float(min=10.0, max=20.0, optional=True),
            "w_lec": Float(min=0.0, max=1.0, optional=True),
            "w_cv": Float(min=0.0, max=1.0, optional=True),
            "pipeline_time_ms": Float(min=0.0, optional=True),
            "temperature_c": Float(optional=True),
            "steering_duty": Float(min=0.0, max=100.0),
            "throttle_duty": Float(min=0.0, max=100.0),
            "steering_duty_range": List(Float(min=0.0, max=100.0), max_len=2),
            "neutral_steering_duty": Float(min=0.0, max=100.0),
            "neutral_throttle_duty": Float(min=0.0, max=100.0),
            "throttle_curve_duty": List(Float(min=0.0, max=100.0), max_len=32),
            "throttle_curve_mps": List(Float(min=0.0, max=10.0), max_len=32),
            "driver": Int(min=0, max=UINT32_MAX, optional=True),
            "t": _time(),
        },
        doc="car -> desk client, ~10 Hz: state, telemetry and the car's actuation calibration",
    ),
    Schema(
        "supervisor_status",
        1,
        {"actors": List(Str(max_len=64), max_len=64), "restarts": List(Int(min=0), max_len=64), "t": _time()},
        doc="supervisor -> web: restarts per actor (actors[i] restarted restarts[i] times)",
    ),
    # --- web dashboard (deepnncar/web/, actors/web.py; docs/web.md) ---
    Schema(
        "web_input",
        1,
        {
            "seq": Int(min=0),
            "key": Str(max_len=16, optional=True),
            "down": Bool(optional=True),
            "pad_axes": List(Float(min=-1.0, max=1.0), max_len=8, optional=True),
            "pad_buttons": List(Float(min=0.0, max=1.0), max_len=24, optional=True),
            "request": Str(enum=WEB_REQUESTS, optional=True),
            "set_speed_mps": Float(min=0.0, max=1.0, optional=True),
            "seek_s": Float(min=0.0, optional=True),
        },
        doc="browser -> web actor over its WebSocket (JSON), >= 30 Hz while the page is open: a key event, the "
        "pad's state, a control button, or only the heartbeat",
    ),
    Schema(
        "jpeg",
        1,
        {"frame_id": Int(min=0), "t_capture": _time()},
        arrays=(ArraySpec("jpeg", "|u1", (None,), max_bytes=2 * 1024 * 1024),),
        doc="car -> desk client: one JPEG-encoded camera frame (cv2.imencode)",
    ),
)

SCHEMAS: Mapping[str, Schema] = MappingProxyType({s.name: s for s in _SCHEMAS})


def schema(name: str) -> Schema:
    """The schema called `name`; KeyError names it when unknown."""
    try:
        return SCHEMAS[name]
    except KeyError:
        raise KeyError(f"no message schema named {name!r}") from None
