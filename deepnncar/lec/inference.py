"""Torch-free LEC inference: an exported ONNX model plus its metadata JSON, run by onnxruntime or cv2.dnn.

`LecModel.load("models/lec.onnx").predict(image_bgr, speed_pwm)` returns theta_lec, the steering duty % in [10, 20].
Single-threaded on purpose: on the car the LEC shares four cores with the other actors.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Literal, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from deepnncar.errors import UserError
from deepnncar.lec.preprocess import (
    CHANNEL_ORDER,
    IMAGE_SCALE,
    IMAGE_SHAPE_CHW,
    preprocess,
    scaled_to_steering,
    speed_feature,
)

METADATA_FORMAT = "deepnncar-lec"
METADATA_VERSION = 1
Backend = Literal["auto", "onnxruntime", "opencv"]
# Measured with scripts/bench_lec.py on the dev machine (see docs/lec.md): onnxruntime is faster single-threaded.
AUTO_ORDER: tuple[str, ...] = ("onnxruntime", "opencv")


class ImageInputSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    shape: list[int]
    layout: Literal["NCHW"] = "NCHW"
    channel_order: str = CHANNEL_ORDER
    scale: float = IMAGE_SCALE
    resize: str = Field("squash whole frame to 200x66, cv2.INTER_AREA", description="how the frame is resized")


class SpeedInputSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    shape: list[int]
    throttle_duty_range: tuple[float, float] = Field(description="nu band mapped onto -1..1, paper 'LEC Controller'")
    feature: str = "(speed_pwm - mid) / half of throttle_duty_range; speed_pwm = throttle_mps_to_duty(measured)"


class OutputSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    shape: list[int]
    steering_duty_range: tuple[float, float] = Field(description="theta_L range; output = (theta - mid) / half")


class LecMetadata(BaseModel):
    """What inference needs from NAME.json. Training adds more keys (validation, data, layers), kept as extras."""

    model_config = ConfigDict(extra="allow")
    format: Literal["deepnncar-lec"]
    version: Literal[1]
    image: ImageInputSpec
    speed: SpeedInputSpec
    output: OutputSpec
    onnx_opset: int


class _Runner(Protocol):
    def run(self, image: np.ndarray, speed: np.ndarray) -> np.ndarray: ...


class _OrtRunner:
    def __init__(self, path: Path, meta: LecMetadata) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.log_severity_level = 3
        try:
            self._session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types for bad protobufs
            raise UserError(str(path), f"onnxruntime cannot load the model: {_first_line(e)}") from None
        inputs = {i.name: list(i.shape) for i in self._session.get_inputs()}
        expected = {meta.image.name: meta.image.shape, meta.speed.name: meta.speed.shape}
        if inputs != expected:
            raise UserError(str(path), f"model inputs {inputs} differ from the metadata's {expected}")
        outputs = [o.name for o in self._session.get_outputs()]
        if outputs != [meta.output.name]:
            raise UserError(str(path), f"model outputs {outputs} differ from the metadata's [{meta.output.name!r}]")
        self._image_name = meta.image.name
        self._speed_name = meta.speed.name

    def run(self, image: np.ndarray, speed: np.ndarray) -> np.ndarray:
        return self._session.run(None, {self._image_name: image, self._speed_name: speed})[0]


class _CvRunner:
    def __init__(self, path: Path, meta: LecMetadata) -> None:
        import cv2

        cv2.setNumThreads(1)  # process-wide in OpenCV; the LEC actor is its own process
        try:
            self._net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as e:
            raise UserError(str(path), f"cv2.dnn cannot load the model: {_first_line(e)}") from None
        self._net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
        self._image_name = meta.image.name
        self._speed_name = meta.speed.name
        self._path = path

    def run(self, image: np.ndarray, speed: np.ndarray) -> np.ndarray:
        import cv2

        try:
            self._net.setInput(image, self._image_name)
            self._net.setInput(speed, self._speed_name)
            return self._net.forward()
        except cv2.error as e:
            raise UserError(str(self._path), f"cv2.dnn cannot run the model: {_first_line(e)}") from None


_RUNNERS: dict[str, Callable[[Path, LecMetadata], _Runner]] = {"onnxruntime": _OrtRunner, "opencv": _CvRunner}


def _first_line(e: BaseException) -> str:
    text = str(e).strip().replace("\n", " ")
    return text[:300]


def metadata_path(onnx_path: str | Path) -> Path:
    return Path(onnx_path).with_suffix(".json")


def load_metadata(path: str | Path) -> LecMetadata:
    p = Path(path)
    if not p.is_file():
        raise UserError(str(p), "LEC metadata file missing (it is written beside the .onnx by `deepnncar train`)")
    try:
        raw = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(str(p), f"bad JSON: {e}") from None
    try:
        meta = LecMetadata.model_validate(raw)
    except ValidationError as e:
        err = e.errors()[0]
        key = ".".join(str(x) for x in err["loc"]) or "(top level)"
        raise UserError(str(p), f"key {key}: {err['msg']}") from None
    expected_image = [1, *IMAGE_SHAPE_CHW]
    if meta.image.shape != expected_image:
        raise UserError(str(p), f"image.shape {meta.image.shape} differs from this preprocessing's {expected_image}")
    if meta.image.channel_order != CHANNEL_ORDER or abs(meta.image.scale - IMAGE_SCALE) > 1e-12:
        raise UserError(str(p), "image.channel_order/scale differ from deepnncar.lec.preprocess (retrain the model)")
    if meta.speed.shape != [1, 1] or meta.output.shape != [1, 1]:
        raise UserError(str(p), "speed.shape and output.shape must be [1, 1]")
    return meta


class LecModel:
    """theta_lec = predict(image, nu). Build with LecModel.load."""

    def __init__(self, runner: _Runner, meta: LecMetadata, backend: str, path: Path) -> None:
        self._runner = runner
        self.metadata = meta
        self.backend = backend
        self.path = path
        self._speed_buf = np.zeros((1, 1), dtype=np.float32)

    @classmethod
    def load(cls, onnx_path: str | Path, backend: Backend = "auto") -> LecModel:
        path = Path(onnx_path)
        if not path.is_file():
            raise UserError(str(path), "LEC model file missing")
        meta = load_metadata(metadata_path(path))
        if backend not in ("auto", *_RUNNERS):
            raise UserError(str(path), f"unknown LEC backend {backend!r} (auto, onnxruntime, opencv)")
        names = AUTO_ORDER if backend == "auto" else (backend,)
        error: UserError | None = None
        for name in names:
            try:
                model = cls(_RUNNERS[name](path, meta), meta, name, path)
                model.predict(np.zeros((IMAGE_SHAPE_CHW[1], IMAGE_SHAPE_CHW[2], 3), np.uint8), 15.58)  # smoke run
                return model
            except UserError as e:
                error = e
            except Exception as e:  # a backend that loads but cannot run the graph
                error = UserError(str(path), f"{name} cannot run the model: {_first_line(e)}")
        assert error is not None
        raise error

    def run_raw(self, image: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """The network's (1, 1) scaled output for already-preprocessed inputs (for parity tests and benchmarks)."""
        return np.asarray(self._runner.run(image, speed), dtype=np.float32).reshape(1, 1)

    def predict(self, image_bgr: np.ndarray, speed_pwm: float) -> float:
        """theta_lec, steering duty % in the metadata's range, from a BGR camera frame and nu (throttle duty %)."""
        self._speed_buf[0, 0] = speed_feature(speed_pwm, self.metadata.speed.throttle_duty_range)
        scaled = float(self.run_raw(preprocess(image_bgr), self._speed_buf)[0, 0])
        return scaled_to_steering(scaled, self.metadata.output.steering_duty_range)
