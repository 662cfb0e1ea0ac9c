"""The LEC's input and output conventions, in one place for training and inference.

Image: the whole camera frame (320x240 BGR) is squashed, not cropped, to 200x66 (as the original DeepNNCar code did),
kept in BGR order, laid out NCHW and divided by 255. Speed: the paper's nu, the throttle duty % computed from the
measured speed, centred on the throttle band. Steering: the network predicts (theta_lec - 15) / 5, so duty % 10..20
maps onto -1..1.
"""

from __future__ import annotations

import cv2
import numpy as np

from deepnncar.actuation import ActuationParams

IMAGE_WIDTH = 200
IMAGE_HEIGHT = 66
IMAGE_SHAPE_CHW = (3, IMAGE_HEIGHT, IMAGE_WIDTH)
CHANNEL_ORDER = "BGR"
IMAGE_SCALE = 1.0 / 255.0

# the scales a model is trained with (its metadata carries them to inference): the paper's car, the actuation defaults
_PAPER_CAR = ActuationParams()
STEERING_DUTY_RANGE = _PAPER_CAR.steering_duty_range
THROTTLE_DUTY_RANGE = (_PAPER_CAR.throttle_curve[0][0], _PAPER_CAR.throttle_curve[-1][0])  # standstill .. 1 m/s


def _mid_half(duty_range: tuple[float, float]) -> tuple[float, float]:
    lo, hi = duty_range
    return (lo + hi) / 2.0, (hi - lo) / 2.0


def resize_frame(image_bgr: np.ndarray) -> np.ndarray:
    """Squash a BGR uint8 frame of any size to (66, 200, 3) uint8. INTER_AREA because it is a large downscale."""
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise ValueError(f"expected an HxWx3 BGR image, got shape {image_bgr.shape}")
    if image_bgr.shape[:2] == (IMAGE_HEIGHT, IMAGE_WIDTH):
        return np.ascontiguousarray(image_bgr, dtype=np.uint8)
    return cv2.resize(image_bgr, (IMAGE_WIDTH, IMAGE_HEIGHT), interpolation=cv2.INTER_AREA)


def normalise_batch(frames_hwc: np.ndarray) -> np.ndarray:
    """(N, 66, 200, 3) uint8 from resize_frame -> (N, 3, 66, 200) float32 in [0, 1]."""
    return np.ascontiguousarray(frames_hwc.transpose(0, 3, 1, 2), dtype=np.float32) * np.float32(IMAGE_SCALE)


def preprocess(image_bgr: np.ndarray) -> np.ndarray:
    """A camera frame (BGR uint8) -> the network's image input, (1, 3, 66, 200) float32."""
    return normalise_batch(resize_frame(image_bgr)[None])


def speed_feature(speed_pwm: float, throttle_range: tuple[float, float] = THROTTLE_DUTY_RANGE) -> float:
    """The speed input: nu (throttle duty %) scaled so the paper's band 15.58..15.70 maps onto -1..1."""
    mid, half = _mid_half(throttle_range)
    return (speed_pwm - mid) / half


def steering_to_scaled(
    theta_duty: float | np.ndarray, steering_range: tuple[float, float] = STEERING_DUTY_RANGE
) -> float | np.ndarray:
    """Steering duty % -> the network's target units (-1 full left .. 1 full right)."""
    mid, half = _mid_half(steering_range)
    return (theta_duty - mid) / half


def scaled_to_steering(scaled: float, steering_range: tuple[float, float] = STEERING_DUTY_RANGE) -> float:
    """The network's output -> theta_lec in steering duty %, clipped to the servo's range."""
    mid, half = _mid_half(steering_range)
    lo, hi = steering_range
    return float(min(hi, max(lo, mid + scaled * half)))
