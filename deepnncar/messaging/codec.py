"""Wire format: frame 0 is a small msgpack header, then one raw frame per array (sent without copying).

Header: ``{"t": type, "v": schema version, "f": {fields}, "a": [{"n": name, "d": dtype, "s": shape}, ...]}``.
The messages are the Structs of deepnncar.messages; msgspec validates their fields against the
declaration on encode and decode. Nothing is ever unpickled. `decode` trusts nothing: every problem becomes
`BadMessage` with a short reason. Absent optional fields are left out of the header.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import msgpack
import msgspec
import numpy as np

from deepnncar.errors import BadMessage
from deepnncar.messages import SPECS, Array, Dims, Msg, Spec

MAX_HEADER_BYTES = 64 * 1024  # a header is a few hundred bytes; the cap bounds what a peer can make us parse
MAX_ARRAYS = 8
MAX_MAP_LEN = 64
MAX_NDIM = 8
MAX_LIST_LEN = 4096
_HEADER_KEYS = frozenset({"t", "v", "f", "a"})
_ARRAY_KEYS = frozenset({"n", "d", "s"})
_NO_DIMS: Dims = {}

Frame = bytes | memoryview


class _Header(msgspec.Struct, forbid_unknown_fields=True):
    """The header, typed for the fast path of `decode`: fields left as raw msgpack for the class's decoder."""

    t: str
    v: int
    f: msgspec.Raw
    a: list[Any]


_HEADER_DECODER = msgspec.msgpack.Decoder(_Header)
# the classes without arrays (every message of the cycle), each with its decoder compiled once
_FIELD_DECODERS = {name: msgspec.msgpack.Decoder(sch.cls) for name, sch in SPECS.items() if not sch.arrays}

# msgspec's wording, reworded to name the field first and to read as the earlier codec's did ("\1": the value)
_REWORD = (
    (re.compile(r"Expected `\w+` <= (.+)"), r"{value} > max \1"),
    (re.compile(r"Expected `\w+` >= (.+)"), r"{value} < min \1"),
    (re.compile(r"Expected `\w+` > (.+)"), r"{value} must be > \1"),
    (re.compile(r"Expected `(str|array)` of length <= (\d+)"), r"\1 longer than \2"),
    (re.compile(r"Expected `array`, got `(\w+)`"), r"expected list, got \1"),
    (re.compile(r"Expected `object`, got `(\w+)`"), r"not a map (\1)"),
    (re.compile(r"Expected `([^`]+)`, got `([^`]+)`"), r"expected \1, got \2"),
    (re.compile(r"Invalid enum value (.+)"), r"\1 not one of the allowed values"),
    (re.compile(r"Object missing required field `(\w+)`"), r"missing field '\1'"),
    (re.compile(r"Object contains unknown field `(.+)`"), r"unknown field '\1'"),
)
_PATH_STEP = re.compile(r"\.(\w+)|\[(\d+)\]")


def _reason(name: str, exc: msgspec.ValidationError, raw: Mapping[str, Any]) -> BadMessage:
    """One line naming the message, the field and the problem."""
    bad = _non_finite(raw)
    if bad is not None:
        return BadMessage(f"{name}.{bad[0]}: not finite ({bad[1]})")
    text, _, at = str(exc).partition(" - at `$")
    path = at.rstrip("`")
    for pattern, repl in _REWORD:
        if pattern.match(text):
            reason = pattern.sub(repl, text, count=1).replace("{value}", _value_at(raw, path))
            return BadMessage(f"{name}{path}: {reason[:120]}")
    return BadMessage(f"{name}{path}: {text[:120]}")


def _value_at(raw: Any, path: str) -> str:
    """The offending value, for the message (the validation error names only the place)."""
    try:
        for key, index in _PATH_STEP.findall(path):
            raw = raw[key] if key else raw[int(index)]
    except (KeyError, IndexError, TypeError):
        return "value"
    return repr(raw)[:40]


def _non_finite(raw: Mapping[str, Any]) -> tuple[str, float] | None:
    for key, value in raw.items():
        for v in value if isinstance(value, list | tuple) else (value,):
            if isinstance(v, float) and not math.isfinite(v):
                return str(key)[:40], v
    return None


def _plain(value: Any) -> Any:
    """numpy scalars (np.float32, np.int64, ...) as Python values, so msgspec accepts them."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _spec_for(msg_type: Any) -> Spec:
    if not isinstance(msg_type, str):
        raise BadMessage(f"message type is {type(msg_type).__name__}, not str")
    found = SPECS.get(msg_type)
    if found is None:
        raise BadMessage(f"unknown message type {msg_type[:40]!r}")
    return found


def _checked(msg: Msg, sch: Spec) -> Msg:
    """`msg` validated against its declaration (a Struct does not check its constraints when built)."""
    raw = msgspec.structs.asdict(msg)
    try:
        return msgspec.convert(raw, type(msg), strict=True)
    except msgspec.ValidationError:
        pass  # numpy scalars are refused in strict mode: retry with plain values, or report
    except OverflowError:
        raise BadMessage(f"{sch.name}: number too large") from None
    plain = {k: v if k in sch.arrays else _plain(v) for k, v in raw.items()}
    try:
        return msgspec.convert(plain, type(msg), strict=True)
    except msgspec.ValidationError as exc:
        raise _reason(sch.name, exc, plain) from None
    except OverflowError:  # a huge int for a float
        raise BadMessage(f"{sch.name}: number too large") from None


def encode(msg: Msg, dims: Dims = _NO_DIMS) -> list[Frame]:
    """The frames of one message. Raises BadMessage if it does not match its declaration (a sender bug)."""
    if not isinstance(msg, Msg):
        raise BadMessage(f"{type(msg).__name__} is not a message")
    sch = _spec_for(msg.type)
    msg = _checked(msg, sch)
    wire_fields = {k: v for k in sch.fields if (v := getattr(msg, k)) is not None}
    meta: list[dict[str, Any]] = []
    buffers: list[Frame] = []
    for name, spec in sch.arrays.items():
        arr = np.asarray(getattr(msg, name))
        where = f"{sch.name}.{name}"
        if arr.dtype.str != spec.dtype:
            raise BadMessage(f"{where}: dtype {arr.dtype.str}, expected {spec.dtype}")
        spec.check_shape(arr.shape, where, dims)
        arr = np.ascontiguousarray(arr)
        meta.append({"n": name, "d": spec.dtype, "s": list(arr.shape)})
        buffers.append(arr.reshape(-1).view(np.uint8).data)  # a memoryview, no copy; keeps `arr` alive until sent
    header = msgspec.msgpack.encode({"t": sch.name, "v": msg.version, "f": wire_fields, "a": meta})
    if len(header) > MAX_HEADER_BYTES:
        raise BadMessage(f"{sch.name}: header {len(header)} bytes > cap {MAX_HEADER_BYTES}")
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


def _decode_array(sch: Spec, meta: Any, frame: Any, seen: set[str], dims: Dims) -> tuple[str, np.ndarray]:
    if not isinstance(meta, dict) or set(meta) != _ARRAY_KEYS:
        raise BadMessage(f"{sch.name}: malformed array descriptor")
    name, dtype, shape = meta["n"], meta["d"], meta["s"]
    spec: Array | None = sch.arrays.get(name) if isinstance(name, str) else None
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
    spec.check_shape(tuple(shape), where, dims)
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


def _check_arrays(sch: Spec, fields: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
    clash = next((k for k in fields if k in sch.arrays), None)
    if clash is not None:
        raise BadMessage(f"{sch.name}: unknown field {clash!r}")
    extra = next((k for k in arrays if k not in sch.arrays), None)
    if extra is not None:
        raise BadMessage(f"{sch.name}: unknown array {extra!r}")
    missing = next((k for k in sorted(sch.required_arrays) if k not in arrays), None)
    if missing is not None:
        raise BadMessage(f"{sch.name}: missing array {missing!r}")


def build(sch: Spec, fields: Any, arrays: Mapping[str, np.ndarray] | None = None) -> Msg:
    """A message of type `sch` from plain fields (a decoded header, a recording), validated; raises BadMessage."""
    if not isinstance(fields, Mapping):
        raise BadMessage(f"{sch.name}: fields are {type(fields).__name__}, not a map")
    arrays = arrays or {}
    if sch.arrays or arrays:  # the arrays are fields of the Struct, but never header fields
        _check_arrays(sch, fields, arrays)
    try:
        return msgspec.convert({**fields, **arrays} if arrays else fields, sch.cls, strict=True)
    except msgspec.ValidationError as exc:
        raise _reason(sch.name, exc, fields) from None


def _decode_fast(frames: Sequence[Any], expected: str | set[str] | frozenset[str] | None) -> Msg | None:
    """A message without arrays, decoded and validated by msgspec in C in two steps (the header, then its fields
    into the class); None whenever anything is not as expected, and `decode` then takes the full path, which
    decides and words the reason. It accepts nothing the full path refuses: the same declarations, strict
    types, unknown fields refused, every list and string bounded by its declaration."""
    if len(frames) != 1:
        return None
    try:
        if memoryview(frames[0]).nbytes > MAX_HEADER_BYTES:
            return None
        header = _HEADER_DECODER.decode(frames[0])
        decoder = _FIELD_DECODERS.get(header.t)
        if decoder is None or header.a or header.v != SPECS[header.t].cls.version:
            return None
        if expected is not None and header.t != expected and (isinstance(expected, str) or header.t not in expected):
            return None
        msg: Msg = decoder.decode(header.f)
    except Exception:  # msgspec's DecodeError / ValidationError, a frame without the buffer protocol, ...
        return None
    return msg


def decode(
    frames: Sequence[Any], expected: str | set[str] | frozenset[str] | None = None, dims: Dims = _NO_DIMS
) -> Msg:
    """Validate and decode one received multipart message; raises BadMessage for anything wrong.

    `expected` restricts the accepted message types (one name, a set, or None for any known type); `dims` gives
    the sizes of named array dimensions (see deepnncar.messages). Frames may be bytes, memoryviews or
    zmq.Frame objects (anything exposing the buffer protocol).
    """
    if not isinstance(frames, Sequence) or isinstance(frames, bytes | bytearray | memoryview | str):
        raise BadMessage("frames are not a list")
    fast = _decode_fast(frames, expected)
    return fast if fast is not None else decode_full(frames, expected, dims)


def decode_full(frames: Sequence[Any], expected: str | set[str] | frozenset[str] | None, dims: Dims) -> Msg:
    """`decode` without its fast path: every check in Python, each failure with its reason."""
    if not frames:
        raise BadMessage("no frames")
    if len(frames) > 1 + MAX_ARRAYS:
        raise BadMessage(f"{len(frames)} frames > cap {1 + MAX_ARRAYS}")
    header = _unpack_header(frames[0])
    sch = _spec_for(header["t"])
    _check_expected(sch.name, expected)
    version = header["v"]
    if isinstance(version, bool) or not isinstance(version, int) or version != sch.cls.version:
        raise BadMessage(f"{sch.name}: schema version {str(version)[:20]}, expected {sch.cls.version}")
    if not isinstance(header["f"], dict):
        raise BadMessage(f"{sch.name}: fields are {type(header['f']).__name__}, not a map")
    metas = header["a"]
    if not isinstance(metas, list):
        raise BadMessage(f"{sch.name}: array list is {type(metas).__name__}")
    if len(metas) != len(sch.arrays):
        raise BadMessage(f"{sch.name}: {len(metas)} arrays, expected {len(sch.arrays)}")
    if len(frames) != 1 + len(metas):
        raise BadMessage(f"{sch.name}: {len(frames)} frames for {len(metas)} arrays")
    seen: set[str] = set()
    arrays = dict(_decode_array(sch, m, f, seen, dims) for m, f in zip(metas, frames[1:], strict=True)) if metas else {}
    return build(sch, header["f"], arrays)
