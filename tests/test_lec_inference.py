"""LecModel: load errors are one-line UserErrors; shapes, ranges and backend agreement on a tiny two-input ONNX."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deepnncar.errors import UserError
from deepnncar.lec.inference import LecModel, load_metadata
from deepnncar.lec.preprocess import IMAGE_SHAPE_CHW, preprocess, speed_feature


def _metadata(**overrides: object) -> dict:
    meta = {
        "format": "deepnncar-lec",
        "version": 1,
        "image": {
            "name": "image",
            "shape": [1, *IMAGE_SHAPE_CHW],
            "layout": "NCHW",
            "channel_order": "BGR",
            "scale": 1 / 255,
        },
        "speed": {"name": "speed", "shape": [1, 1], "throttle_duty_range": [15.58, 15.70]},
        "output": {"name": "theta_lec_scaled", "shape": [1, 1], "steering_duty_range": [10.0, 20.0]},
        "onnx_opset": 13,
    }
    meta.update(overrides)
    return meta


def _write_tiny_onnx(path: Path, image_name: str = "image") -> np.ndarray:
    """out = flatten(image) @ w + 0.5 * speed: same input/output contract as the real LEC, built without torch."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    n = int(np.prod(IMAGE_SHAPE_CHW))
    w = np.random.default_rng(0).normal(0, 20.0 / n, size=(n, 1)).astype(np.float32)
    nodes = [
        helper.make_node("Flatten", [image_name], ["flat"], axis=1),
        helper.make_node("MatMul", ["flat", "w"], ["img_term"]),
        helper.make_node("Mul", ["speed", "half"], ["speed_term"]),
        helper.make_node("Add", ["img_term", "speed_term"], ["theta_lec_scaled"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny_lec",
        [
            helper.make_tensor_value_info(image_name, TensorProto.FLOAT, [1, *IMAGE_SHAPE_CHW]),
            helper.make_tensor_value_info("speed", TensorProto.FLOAT, [1, 1]),
        ],
        [helper.make_tensor_value_info("theta_lec_scaled", TensorProto.FLOAT, [1, 1])],
        initializer=[numpy_helper.from_array(w, "w"), numpy_helper.from_array(np.array([[0.5]], np.float32), "half")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return w


def test_missing_model_file(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="LEC model file missing"):
        LecModel.load(tmp_path / "none.onnx")


def test_missing_metadata_file(tmp_path: Path) -> None:
    (tmp_path / "m.onnx").write_bytes(b"x")
    with pytest.raises(UserError, match=r"m\.json: LEC metadata file missing"):
        LecModel.load(tmp_path / "m.onnx")


@pytest.mark.parametrize("backend", ["onnxruntime", "opencv", "auto"])
def test_corrupt_onnx_is_a_user_error(tmp_path: Path, backend: str) -> None:
    (tmp_path / "m.onnx").write_bytes(b"\x08\x07garbage-not-a-protobuf" * 10)
    (tmp_path / "m.json").write_text(json.dumps(_metadata()))
    with pytest.raises(UserError, match="cannot load the model") as err:
        LecModel.load(tmp_path / "m.onnx", backend=backend)  # type: ignore[arg-type]
    assert "\n" not in str(err.value)


def test_bad_metadata_is_a_user_error(tmp_path: Path) -> None:
    p = tmp_path / "m.json"
    p.write_text("{oops")
    with pytest.raises(UserError, match="bad JSON"):
        load_metadata(p)
    meta = _metadata()
    del meta["speed"]
    p.write_text(json.dumps(meta))
    with pytest.raises(UserError, match="key speed: Field required"):
        load_metadata(p)
    p.write_text(json.dumps(_metadata(format="something-else")))
    with pytest.raises(UserError, match="key format"):
        load_metadata(p)
    bad_image = _metadata()["image"] | {"shape": [1, 3, 64, 64]}
    p.write_text(json.dumps(_metadata(image=bad_image)))
    with pytest.raises(UserError, match=r"image\.shape"):
        load_metadata(p)


def test_unknown_backend(tmp_path: Path) -> None:
    _write_tiny_onnx(tmp_path / "m.onnx")
    (tmp_path / "m.json").write_text(json.dumps(_metadata()))
    with pytest.raises(UserError, match="unknown LEC backend"):
        LecModel.load(tmp_path / "m.onnx", backend="tensorrt")  # type: ignore[arg-type]


def test_input_names_must_match_metadata(tmp_path: Path) -> None:
    _write_tiny_onnx(tmp_path / "m.onnx", image_name="img")
    (tmp_path / "m.json").write_text(json.dumps(_metadata()))
    with pytest.raises(UserError, match="model inputs"):
        LecModel.load(tmp_path / "m.onnx", backend="onnxruntime")


def test_shapes_range_and_backends_agree(tmp_path: Path) -> None:
    w = _write_tiny_onnx(tmp_path / "m.onnx")
    (tmp_path / "m.json").write_text(json.dumps(_metadata()))
    ort_model = LecModel.load(tmp_path / "m.onnx", backend="onnxruntime")
    cv_model = LecModel.load(tmp_path / "m.onnx", backend="opencv")
    assert LecModel.load(tmp_path / "m.onnx").backend == "onnxruntime"
    rng = np.random.default_rng(5)
    for _ in range(5):
        frame = rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
        nu = float(rng.uniform(15.58, 15.70))
        image = preprocess(frame)
        assert image.shape == (1, *IMAGE_SHAPE_CHW) and image.dtype == np.float32
        assert image.min() >= 0.0 and image.max() <= 1.0
        expected_scaled = float((image.reshape(1, -1) @ w)[0, 0]) + 0.5 * speed_feature(nu)
        raw = ort_model.run_raw(image, np.array([[speed_feature(nu)]], np.float32))
        assert raw.shape == (1, 1)
        assert raw[0, 0] == pytest.approx(expected_scaled, abs=1e-4)
        theta = ort_model.predict(frame, nu)
        assert isinstance(theta, float)
        assert theta == pytest.approx(min(20.0, max(10.0, 15.0 + 5.0 * expected_scaled)), abs=1e-3)
        assert cv_model.predict(frame, nu) == pytest.approx(theta, abs=1e-4)


def test_output_is_clipped_to_the_steering_range(tmp_path: Path) -> None:
    _write_tiny_onnx(tmp_path / "m.onnx")
    (tmp_path / "m.json").write_text(json.dumps(_metadata()))
    model = LecModel.load(tmp_path / "m.onnx")
    frame = np.zeros((240, 320, 3), np.uint8)
    assert model.predict(frame, 15.70 + 1000 * 0.06) == 20.0  # speed term alone drives the output far past +1
    assert model.predict(frame, 15.58 - 1000 * 0.06) == 10.0


def test_shipped_model_loads_and_backends_agree() -> None:
    from deepnncar.paths import models_dir

    path = models_dir() / "lec.onnx"
    if not path.exists():
        pytest.skip("models/lec.onnx not shipped yet")
    meta = load_metadata(path.with_suffix(".json"))
    assert meta.image.shape == [1, *IMAGE_SHAPE_CHW]
    ort_model = LecModel.load(path, backend="onnxruntime")
    cv_model = LecModel.load(path, backend="opencv")
    rng = np.random.default_rng(9)
    for _ in range(3):
        frame = rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
        theta = ort_model.predict(frame, 15.60)
        assert 10.0 <= theta <= 20.0
        assert cv_model.predict(frame, 15.60) == pytest.approx(theta, abs=1e-3)


def test_the_lec_actors_warm_up_changes_no_answer() -> None:
    """The LEC actor runs one camera-sized inference before it serves (actors/lec.py): the predictor keeps no state,
    so a frame's answer is the same before and after it."""
    from deepnncar.actors.lec import warm_up
    from deepnncar.paths import models_dir

    path = models_dir() / "lec.onnx"
    if not path.exists():
        pytest.skip("models/lec.onnx not shipped yet")
    model = LecModel.load(path, backend="onnxruntime")
    frame = np.random.default_rng(4).integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
    before = model.predict(frame, 15.60)
    assert 10.0 <= warm_up(model, {"camera_height": 240, "camera_width": 320}, 15.60) <= 20.0
    assert model.predict(frame, 15.60) == before
