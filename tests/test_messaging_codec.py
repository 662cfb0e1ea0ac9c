"""Codec and schemas: round trips for every message type; every kind of malformation becomes BadMessage."""

from __future__ import annotations

import contextlib
import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wire import make

from deepnncar.config import Config
from deepnncar.errors import BadMessage
from deepnncar.lab.fuzz import valid_arrays, valid_fields
from deepnncar.messages import SPECS, Array, Error, ImageMsg, Msg, Speed, Trace, fields_of
from deepnncar.messaging import codec
from deepnncar.messaging.registry import ENDPOINTS

RNG_SEED = 1234
CAMERA = {"camera_height": 240, "camera_width": 320}  # the default config's camera (Config.image_dims)


def _image_frames() -> list[Any]:
    img = np.arange(240 * 320 * 3, dtype=np.uint32).astype(np.uint8).reshape(240, 320, 3)
    return codec.encode(ImageMsg(frame_id=7, t_capture=12.5, image=img))


def _header(frames: list[Any]) -> dict[str, Any]:
    return msgpack.unpackb(frames[0], raw=False)


def _with_header(frames: list[Any], header: dict[str, Any]) -> list[Any]:
    return [msgpack.packb(header, use_bin_type=True), *frames[1:]]


@pytest.mark.parametrize("name", sorted(SPECS))
def test_round_trip_every_schema(name: str) -> None:
    sch = SPECS[name]
    rng = np.random.default_rng(RNG_SEED)
    fields = valid_fields(sch, rng)
    arrays = valid_arrays(sch, rng)
    frames = codec.encode(make(name, fields, arrays))
    assert len(frames) == 1 + len(sch.arrays)
    msg = codec.decode([bytes(f) for f in frames], name, CAMERA)
    assert msg.type == name and msg.version == sch.cls.version
    assert fields_of(msg) == fields
    assert set(sch.arrays) == set(arrays)
    for key, arr in arrays.items():
        got = getattr(msg, key)
        np.testing.assert_array_equal(got, arr)
        assert got.dtype == arr.dtype
        assert not got.flags.writeable


def test_every_registry_message_has_a_schema() -> None:
    for ep in ENDPOINTS:
        assert ep.message in SPECS, ep.name
        assert ep.reply is None or ep.reply in SPECS, ep.name


def test_optional_fields_absent_decode_as_none() -> None:
    fields = valid_fields(SPECS["trace"], np.random.default_rng(RNG_SEED))
    for key in ("t_cv", "t_lec", "t_rl", "theta_cv", "theta_lec", "lane_count", "segment"):
        fields.pop(key)
    msg = codec.decode(codec.encode(make("trace", fields)), "trace")
    assert isinstance(msg, Trace)
    assert msg.theta_lec is None and msg.segment is None
    assert msg.w_lec == fields["w_lec"]


def test_numpy_scalars_and_int_for_float_are_accepted() -> None:
    msg = codec.decode(codec.encode(Speed(speed_mps=np.float32(1.5), t_measured=3)), "speed")  # type: ignore[arg-type]
    assert isinstance(msg, Speed)
    assert fields_of(msg) == {"speed_mps": 1.5, "t_measured": 3.0}
    assert isinstance(msg.t_measured, float)


def test_image_shape_follows_the_camera_config() -> None:
    """The image messages' shape is the camera's (Config.image_dims): another size is accepted where configured,
    and refused where the bus runs the default camera."""
    cfg = Config.model_validate({"sim": {"render": {"width": 640, "height": 480}}})
    dims = cfg.image_dims()
    assert dims == {"camera_height": 480, "camera_width": 640}
    big = ImageMsg(frame_id=1, t_capture=1.0, image=np.zeros((480, 640, 3), np.uint8))
    frames = codec.encode(big, dims)
    decoded = codec.decode(frames, "image", dims)
    assert isinstance(decoded, ImageMsg) and decoded.image.shape == (480, 640, 3)
    with pytest.raises(BadMessage, match=r"shape \(480, 640, 3\), expected \(240, 320, 3\)"):
        codec.decode(frames, "image", CAMERA)
    with pytest.raises(BadMessage, match="shape"):
        codec.encode(ImageMsg(frame_id=1, t_capture=1.0, image=np.zeros((240, 320, 3), np.uint8)), dims)
    car = Config.model_validate({"hal": "car", "car": {"camera_width": 160, "camera_height": 120}})
    assert car.image_dims() == {"camera_height": 120, "camera_width": 160}


def test_decode_keeps_zero_copy_view_of_frame() -> None:
    frames = _image_frames()
    payload = bytes(frames[1])
    msg = codec.decode([frames[0], payload], "image")
    assert np.shares_memory(msg.image, np.frombuffer(payload, np.uint8))


def test_expected_set_and_mismatch() -> None:
    frames = codec.encode(Error(reason="x"))
    assert codec.decode(frames, {"cv_reply", "error"}).type == "error"
    with pytest.raises(BadMessage, match="expected"):
        codec.decode(frames, "cv_reply")


@pytest.mark.parametrize(
    ("msg_type", "fields", "match"),
    [
        ("speed", {"speed_mps": float("nan"), "t_measured": 1.0}, "not finite"),
        ("speed", {"speed_mps": float("inf"), "t_measured": 1.0}, "not finite"),
        ("speed", {"speed_mps": 11.0, "t_measured": 1.0}, "max"),
        ("speed", {"speed_mps": -0.1, "t_measured": 1.0}, "min"),
        ("speed", {"speed_mps": "fast", "t_measured": 1.0}, "expected float"),
        ("speed", {"speed_mps": True, "t_measured": 1.0}, "expected float"),
        ("speed", {"t_measured": 1.0}, "missing"),
        ("speed", {"speed_mps": 1.0, "t_measured": 1.0, "extra": 1}, "unknown field"),
        ("tick", {"label": -1, "t_tick": 1.0}, "min"),
        ("tick", {"label": 1.0, "t_tick": 1.0}, "expected int"),
        ("tick", {"label": True, "t_tick": 1.0}, "expected int"),
        (
            "cv_reply",
            {"label": 1, "theta_cv": 15.0, "lane_count": 3, "segment": "left", "stop": False, "t_done": 1.0},
            "max",
        ),
        (
            "cv_reply",
            {"label": 1, "theta_cv": 15.0, "lane_count": 1, "segment": "uphill", "stop": False, "t_done": 1.0},
            "not one of",
        ),
        (
            "cv_reply",
            {"label": 1, "theta_cv": 15.0, "lane_count": 1, "segment": "left", "stop": 0, "t_done": 1.0},
            "expected bool",
        ),
        ("vmax", {"speed_pwm_max": 15.6, "v_max_mps": 1.0, "pipeline_time_s": 0.0}, "must be >"),
        ("pulses", {"ticks": [1, 2**32]}, "max"),
        ("pulses", {"ticks": [1, 2.5]}, "expected int"),
        ("pulses", {"ticks": 5}, "expected list"),
        ("heartbeat", {"name": "x" * 1000, "pid": 1, "t": 1.0, "rejected": 0, "handled": 0}, "longer"),
    ],
)
def test_bad_fields_rejected_on_decode_and_encode(msg_type: str, fields: dict[str, Any], match: str) -> None:
    with pytest.raises(BadMessage, match=match):
        _send_side(msg_type, fields)
    header = {"t": msg_type, "v": SPECS[msg_type].cls.version, "f": fields, "a": []}
    with pytest.raises(BadMessage, match=match):
        codec.decode([msgpack.packb(header)], msg_type)


def _send_side(msg_type: str, fields: dict[str, Any]) -> list[Any]:
    """Encode the message a sender would build; a missing or unknown field cannot even be built as the Struct
    (TypeError), so it goes through `build`, which checks plain fields against the same declaration."""
    try:
        msg = make(msg_type, fields)
    except TypeError:
        return codec.encode(codec.build(SPECS[msg_type], fields))
    return codec.encode(msg)


def test_not_msgpack() -> None:
    with pytest.raises(BadMessage, match="msgpack"):
        codec.decode([b"\xc1\xc1\xc1"])
    with pytest.raises(BadMessage, match="msgpack"):
        codec.decode([msgpack.packb({"t": "speed"}) + b"trailing"])


def test_header_shape_problems() -> None:
    with pytest.raises(BadMessage, match="not a map"):
        codec.decode([msgpack.packb([1, 2, 3])])
    with pytest.raises(BadMessage, match="header keys"):
        codec.decode([msgpack.packb({"t": "speed", "v": 1, "f": {}})])
    with pytest.raises(BadMessage, match="unknown message type"):
        codec.decode([msgpack.packb({"t": "rootkit", "v": 1, "f": {}, "a": []})])
    with pytest.raises(BadMessage, match="not str"):
        codec.decode([msgpack.packb({"t": 5, "v": 1, "f": {}, "a": []})])
    with pytest.raises(BadMessage, match="not a map"):
        codec.decode([msgpack.packb({"t": "speed", "v": 1, "f": [1], "a": []})])
    with pytest.raises(BadMessage, match="no frames"):
        codec.decode([])
    with pytest.raises(BadMessage, match="not a list"):
        codec.decode(b"bytes")  # type: ignore[arg-type]
    with pytest.raises(BadMessage, match="not a buffer"):
        codec.decode(["a string"])


def test_wrong_schema_version() -> None:
    frames = codec.encode(Speed(speed_mps=1.0, t_measured=1.0))
    header = _header(frames)
    header["v"] = 2
    with pytest.raises(BadMessage, match="schema version"):
        codec.decode(_with_header(frames, header), "speed")
    header["v"] = True
    with pytest.raises(BadMessage, match="schema version"):
        codec.decode(_with_header(frames, header), "speed")


def test_oversized_header_is_refused_before_parsing() -> None:
    big = msgpack.packb({"t": "error", "v": 1, "f": {"reason": "x" * (codec.MAX_HEADER_BYTES + 10)}, "a": []})
    with pytest.raises(BadMessage, match="cap"):
        codec.decode([big], "error")
    with pytest.raises(BadMessage, match="cap"):
        codec.decode([b"\x00" * (codec.MAX_HEADER_BYTES + 1)])


def test_limits_on_containers_and_binary() -> None:
    with pytest.raises(BadMessage, match="msgpack"):  # bin in a header is never legal
        codec.decode([msgpack.packb({"t": "error", "v": 1, "f": {"reason": b"raw"}, "a": []}, use_bin_type=True)])
    huge_list = msgpack.packb({"t": "pulses", "v": 1, "f": {"ticks": [1] * 5000}, "a": []})
    with pytest.raises(BadMessage):
        codec.decode([huge_list], "pulses")
    with pytest.raises(BadMessage, match="msgpack"):  # ext types (and timestamps) are refused by the unpacker
        codec.decode([msgpack.packb({"t": "error", "v": 1, "f": {"reason": msgpack.ExtType(1, b"x")}, "a": []})])
    with pytest.raises(BadMessage, match="msgpack"):  # non-str map keys
        codec.decode([msgpack.packb({1: "error"})])


def test_frame_count_mismatch() -> None:
    frames = _image_frames()
    with pytest.raises(BadMessage, match="frames"):
        codec.decode(frames[:1], "image")
    with pytest.raises(BadMessage, match="frames"):
        codec.decode([*frames, b"extra"], "image")
    with pytest.raises(BadMessage, match="frames"):
        codec.decode([frames[0]] + [b""] * 20, "image")
    speed = codec.encode(Speed(speed_mps=1.0, t_measured=1.0))
    with pytest.raises(BadMessage, match="frames"):
        codec.decode([*speed, b"smuggled"], "speed")


def test_array_descriptor_problems() -> None:
    frames = _image_frames()
    base = _header(frames)

    def variant(**meta: Any) -> list[Any]:
        header = dict(base)
        header["a"] = [dict(base["a"][0], **meta)]
        return _with_header(frames, header)

    with pytest.raises(BadMessage, match="dtype"):
        codec.decode(variant(d="<f4"), "image")
    with pytest.raises(BadMessage, match="dtype"):
        codec.decode(variant(d="O"), "image")
    with pytest.raises(BadMessage, match="shape"):
        codec.decode(variant(s=[320, 240, 3]), "image", CAMERA)
    with pytest.raises(BadMessage, match="2-d, expected 3-d"):
        codec.decode(variant(s=[240, 320]), "image")
    with pytest.raises(BadMessage, match="malformed shape"):
        codec.decode(variant(s=[240, -320, 3]), "image")
    with pytest.raises(BadMessage, match="malformed shape"):
        codec.decode(variant(s="240x320"), "image")
    with pytest.raises(BadMessage, match="unknown array"):
        codec.decode(variant(n="mask"), "image")
    header = dict(base)
    header["a"] = [{"n": "image"}]
    with pytest.raises(BadMessage, match="descriptor"):
        codec.decode(_with_header(frames, header), "image")
    header["a"] = []
    with pytest.raises(BadMessage, match="0 arrays"):
        codec.decode(_with_header(frames, header)[:1], "image")


def test_buffer_size_mismatch() -> None:
    frames = _image_frames()
    with pytest.raises(BadMessage, match="buffer"):
        codec.decode([frames[0], bytes(frames[1])[:-1]], "image")
    with pytest.raises(BadMessage, match="buffer"):
        codec.decode([frames[0], bytes(frames[1]) + b"\x00"], "image")


def test_encode_rejects_bad_arrays() -> None:
    good = {"frame_id": 1, "t_capture": 1.0}
    with pytest.raises(BadMessage, match="missing array"):
        codec.build(SPECS["image"], good)  # (an ImageMsg without its image cannot be built at all)
    with pytest.raises(BadMessage, match="dtype"):
        codec.encode(make("image", good, {"image": np.zeros((240, 320, 3), np.float32)}))
    with pytest.raises(BadMessage, match="shape"):
        codec.encode(make("image", good, {"image": np.zeros((480, 640, 3), np.uint8)}), CAMERA)
    with pytest.raises(BadMessage, match="unknown array"):
        codec.build(SPECS["speed"], {"speed_mps": 1.0, "t_measured": 1.0}, {"image": np.zeros(3, np.uint8)})

    class Nope(Msg):
        type = "nope"

    with pytest.raises(BadMessage, match="unknown message type"):
        codec.encode(Nope())


def test_non_contiguous_array_is_sent_correctly() -> None:
    big = np.random.default_rng(RNG_SEED).integers(0, 255, size=(240, 640, 3)).astype(np.uint8)
    view = big[:, ::2, :]
    assert not view.flags.c_contiguous
    msg = codec.decode([bytes(f) for f in codec.encode(ImageMsg(frame_id=0, t_capture=0.0, image=view))])
    np.testing.assert_array_equal(msg.image, view)


def test_schema_rejects_non_canonical_dtype_at_definition() -> None:
    with pytest.raises(ValueError, match="canonical"):
        Array("float32", (3,))


def test_float_spec_allows_huge_int_only_as_bad_message() -> None:
    with pytest.raises(BadMessage):
        codec.encode(Speed(speed_mps=10**400, t_measured=1.0))
    assert math.isclose(codec.decode(codec.encode(Speed(speed_mps=3, t_measured=1.0))).speed_mps, 3.0)  # type: ignore[attr-defined]


# -- Hypothesis: nothing a peer sends may raise anything but BadMessage ----------------------------------------
_frame = st.one_of(
    st.binary(max_size=64),
    st.builds(
        lambda obj: msgpack.packb(obj),
        st.recursive(
            st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8),
            lambda children: (
                st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=4), children, max_size=4)
            ),
            max_leaves=12,
        ),
    ),
)


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(frames=st.lists(_frame, max_size=4), expected=st.sampled_from([None, "image", "speed", {"cv_reply", "error"}]))
def test_random_frames_only_raise_bad_message(frames: list[bytes], expected: Any) -> None:
    with contextlib.suppress(BadMessage):
        codec.decode(frames, expected)


_header_parts = st.fixed_dictionaries(
    {
        "t": st.sampled_from(sorted(SPECS)) | st.text(max_size=6) | st.integers(-5, 5),
        "v": st.sampled_from([1, 0, 2, True, "1", None]),
        "f": st.dictionaries(
            st.sampled_from(["label", "frame_id", "t_capture", "speed_mps", "reason", "ticks", "x", "segment"]),
            st.none()
            | st.booleans()
            | st.integers(-5, 2**40)
            | st.floats()
            | st.text(max_size=5)
            | st.lists(st.integers(-3, 2**33), max_size=3),
            max_size=8,
        ),
        "a": st.lists(
            st.fixed_dictionaries(
                {
                    "n": st.sampled_from(["image", "x"]),
                    "d": st.sampled_from(["|u1", "<f4", "O", "|V8"]),
                    "s": st.lists(st.integers(-2, 400), max_size=4),
                }
            ),
            max_size=2,
        ),
    }
)


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(header=_header_parts, payloads=st.lists(st.binary(max_size=32), max_size=3))
def test_structured_garbage_only_raises_bad_message(header: dict[str, Any], payloads: list[bytes]) -> None:
    try:
        msg = codec.decode([msgpack.packb(header), *payloads])
    except BadMessage:
        return
    # Whatever got through must satisfy its declaration when re-encoded.
    codec.encode(msg)


def _fast_agrees_with_full(frames: list[Any], expected: Any) -> None:
    """The fast path (msgspec in C) answers as the full path would, or leaves the message to it."""
    fast = codec._decode_fast(frames, expected)
    try:
        full = codec.decode_full(frames, expected, {})
    except BadMessage:
        assert fast is None, (frames[:1], expected)
        return
    assert fast is None or fast == full


def test_fast_decode_agrees_with_the_full_path_on_fuzzed_messages() -> None:
    from deepnncar.lab.fuzz import BAD_KINDS, GOOD_KINDS, fuzz_message

    rng = np.random.default_rng(RNG_SEED)
    taken = 0
    for msg_type, sch in sorted(SPECS.items()):
        for kind in (*BAD_KINDS, *GOOD_KINDS):
            for _ in range(4):
                frames = fuzz_message(msg_type, kind, rng, 5)
                for expected in (msg_type, None, {msg_type, "error"}, "error"):
                    _fast_agrees_with_full(frames, expected)
                taken += codec._decode_fast(frames, msg_type) is not None
        if not sch.arrays:  # every message of the cycle takes the fast path when it is good
            assert codec._decode_fast(fuzz_message(msg_type, "replayed_label", rng, 5), msg_type) is not None
    assert taken > 0


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(header=_header_parts, expected=st.sampled_from([None, "speed", "tick", {"cv_reply", "error"}]))
def test_fast_decode_agrees_with_the_full_path_on_structured_garbage(header: dict[str, Any], expected: Any) -> None:
    _fast_agrees_with_full([msgpack.packb(header)], expected)
