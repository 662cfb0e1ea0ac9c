"""Wire format: frame 0 is a small msgpack header, then one raw frame per array (sent without copying).

Header: ``{"t": type, "v": schema version, "f": {fields}, "a": [{"n": name, "d": dtype, "s": shape}, ...]}``.
Nothing is ever unpickled. `decode` trusts nothing: every problem becomes `BadMessage` with a short reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from deepnncar.errors import BadMessage
from deepnncar.messaging.schemas import MAX_LIST_LEN, SCHEMAS, Schema

MAX_HEADER_BYTES = 64 * 1024  # a header is a few hundred bytes; the cap bounds what a peer can make us parse
MAX_ARRAYS = 8
MAX_MAP_LEN = 64
MAX_NDIM = 8
_HEADER_KEYS = frozenset({"t", "v", "f", "a"})
_ARRAY_KEYS = frozenset({"n", "d", "s"})

Frame = bytes | memoryview


@dataclass(frozen=True)
class Message:
    """A validated message. Arrays are read-only views of the received frames (copy before mutating)."""

    type: str
    version: int
    fields: dict[str, Any]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


def _plain(value: Any) -> Any:
    """numpy scalars (np.float32, np.int64, ...) as Python values, so msgpack and the schema accept them."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _schema_for(msg_type: Any) -> Schema:
    if not isinstance(msg_type, str):
        raise BadMessage(f"message type is {type(msg_type).__name__}, not str")
    sch = SCHEMAS.get(msg_type)
    if sch is None:
        raise BadMessage(f"unknown message type {msg_type[:40]!r}")
    return sch


def encode(msg_type: str, fields: Mapping[str, Any], arrays: Mapping[str, np.ndarray] | None = None) -> list[Frame]:
    """The frames of one message. Raises BadMessage if the content does not match its schema (a sender bug)."""
    sch = _schema_for(msg_type)
    if not isinstance(fields, Mapping):
        raise BadMessage(f"{msg_type}: fields are {type(fields).__name__}, not a map")
    checked = sch.check_fields({k: _plain(v) for k, v in fields.items()})
    wire_fields = {k: v for k, v in checked.items() if v is not None}
    arrays = arrays or {}
    extra = set(arrays) - {a.name for a in sch.arrays}
    if extra:
        raise BadMessage(f"{msg_type}: unknown array {sorted(extra)[0]!r}")
    meta: list[dict[str, Any]] = []
    buffers: list[Frame] = []
    for spec in sch.arrays:
        if spec.name not in arrays:
            raise BadMessage(f"{msg_type}: missing array {spec.name!r}")
        arr = np.asarray(arrays[spec.name])
        where = f"{msg_type}.{spec.name}"
        if arr.dtype.str != spec.dtype:
            raise BadMessage(f"{where}: dtype {arr.dtype.str}, expected {spec.dtype}")
        spec.check_shape(arr.shape, where)
        arr = np.ascontiguousarray(arr)
        meta.append({"n": spec.name, "d": spec.dtype, "s": list(arr.shape)})
        buffers.append(arr.reshape(-1).view(np.uint8).data)  # a memoryview, no copy; keeps `arr` alive until sent
    header = msgpack.packb({"t": msg_type, "v": sch.version, "f": wire_fields, "a": meta}, use_bin_type=True)
    if len(header) > MAX_HEADER_BYTES:
        raise BadMessage(f"{msg_type}: header {len(header)} bytes > cap {MAX_HEADER_BYTES}")
    return [header, *buffers]


def _unpack_header(frame: Any) -> dict[str, Any]:
    try:
        view = memoryview(frame)
    except TypeError:
        raise BadMessage(f"frame 0 is {type(frame).__name__}, not a buffer") from None
    if view.nbytes > MAX_HEADER_BYTES:
        raise BadMessage(f"header {view.nbytes} bytes > cap {MAX_HEADER_BYTES}")
    try:
        header = msgpack.unpackb(
            view,
            raw=False,
            strict_map_key=True,
            use_list=True,
            max_str_len=MAX_HEADER_BYTES,
            max_bin_len=0,  # the header never carries binary; arrays travel in their own frames
            max_array_len=MAX_LIST_LEN,
            max_map_len=MAX_MAP_LEN,
            max_ext_len=0,
        )
    except Exception as exc:  # msgpack raises a zoo of types (ValueError, FormatError, StackError, ...)
        raise BadMessage(f"header is not valid msgpack ({type(exc).__name__})") from None
    if not isinstance(header, dict):
        raise BadMessage(f"header is {type(header).__name__}, not a map")
    if set(header) != _HEADER_KEYS:
        raise BadMessage(f"header keys {sorted(map(str, header))[:6]}, expected {sorted(_HEADER_KEYS)}")
    return header


def _check_expected(msg_type: str, expected: str | set[str] | frozenset[str] | None) -> None:
    if expected is None:
        return
    allowed = {expected} if isinstance(expected, str) else expected
    if msg_type not in allowed:
        raise BadMessage(f"got {msg_type!r}, expected {sorted(allowed)}")


def _decode_array(sch: Schema, meta: Any, frame: Any, seen: set[str]) -> tuple[str, np.ndarray]:
    if not isinstance(meta, dict) or set(meta) != _ARRAY_KEYS:
        raise BadMessage(f"{sch.name}: malformed array descriptor")
    name, dtype, shape = meta["n"], meta["d"], meta["s"]
    spec = sch.array(name) if isinstance(name, str) else None
    if spec is None:
        raise BadMessage(f"{sch.name}: unknown array {str(name)[:40]!r}")
    if name in seen:
        raise BadMessage(f"{sch.name}: array {name!r} twice")
    seen.add(name)
    where = f"{sch.name}.{name}"
    if dtype != spec.dtype:  # compare strings; never hand a peer's dtype string to numpy
        raise BadMessage(f"{where}: dtype {str(dtype)[:16]!r}, expected {spec.dtype!r}")
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_NDIM
        or not all(isinstance(d, int) and not isinstance(d, bool) and 0 <= d < 2**31 for d in shape)
    ):
        raise BadMessage(f"{where}: malformed shape")
    spec.check_shape(tuple(shape), where)
    try:
        buf = memoryview(frame)
    except TypeError:
        raise BadMessage(f"{where}: frame is not a buffer") from None
    want = math.prod(shape) * np.dtype(spec.dtype).itemsize
    if buf.nbytes != want:
        raise BadMessage(f"{where}: buffer {buf.nbytes} bytes, shape needs {want}")
    if buf.format != "B" or buf.ndim != 1:
        buf = buf.cast("B") if buf.c_contiguous else memoryview(buf.tobytes())
    arr = np.frombuffer(buf, dtype=spec.dtype).reshape(shape)  # a view of the received frame: no copy
    arr.flags.writeable = False
    return name, arr


def decode(frames: Sequence[Any], expected: str | set[str] | frozenset[str] | None = None) -> Message:
    """Validate and decode one received multipart message; raises BadMessage for anything wrong.

    `expected` restricts the accepted message types (one name, a set, or None for any known type).
    Frames may be bytes, memoryviews or zmq.Frame objects (anything exposing the buffer protocol).
    """
    if not isinstance(frames, Sequence) or isinstance(frames, bytes | bytearray | memoryview | str):
        raise BadMessage("frames are not a list")
    if not frames:
        raise BadMessage("no frames")
    if len(frames) > 1 + MAX_ARRAYS:
        raise BadMessage(f"{len(frames)} frames > cap {1 + MAX_ARRAYS}")
    header = _unpack_header(frames[0])
    sch = _schema_for(header["t"])
    _check_expected(sch.name, expected)
    version = header["v"]
    if isinstance(version, bool) or not isinstance(version, int) or version != sch.version:
        raise BadMessage(f"{sch.name}: schema version {str(version)[:20]}, expected {sch.version}")
    fields = sch.check_fields(header["f"])
    metas = header["a"]
    if not isinstance(metas, list):
        raise BadMessage(f"{sch.name}: array list is {type(metas).__name__}")
    if len(metas) != len(sch.arrays):
        raise BadMessage(f"{sch.name}: {len(metas)} arrays, expected {len(sch.arrays)}")
    if len(frames) != 1 + len(metas):
        raise BadMessage(f"{sch.name}: {len(frames)} frames for {len(metas)} arrays")
    seen: set[str] = set()
    arrays = dict(_decode_array(sch, m, f, seen) for m, f in zip(metas, frames[1:], strict=True))
    return Message(type=sch.name, version=sch.version, fields=fields, arrays=arrays)
