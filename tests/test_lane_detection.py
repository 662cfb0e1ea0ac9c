"""The paper's lane detector on synthetic frames: lines drawn where the ROIs look."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from deepnncar.lane_detection import LaneDetectionParams, LaneDetector


def tarp_frame() -> np.ndarray:
    frame = np.zeros((240, 320, 3), np.uint8)
    frame[:] = (150, 80, 30)  # blue tarp, BGR
    return frame


def with_line(frame: np.ndarray, x_small: int) -> np.ndarray:
    """A near-vertical white tape line at column x of the 200x66 frame, across the ROI rows."""
    x = int(x_small * 320 / 200)
    frame[90:230, x - 3 : x + 3] = (250, 250, 250)
    return frame


@pytest.fixture
def detector() -> LaneDetector:
    return LaneDetector(LaneDetectionParams())


def test_both_lanes_is_straight(detector: LaneDetector) -> None:
    out = detector.steer(with_line(with_line(tarp_frame(), 30), 170))
    assert (out.lane_count, out.segment, out.theta_cv, out.stop) == (2, "straight", 15.0, False)


def test_left_lane_only_turns_right(detector: LaneDetector) -> None:
    out = detector.steer(with_line(tarp_frame(), 30))
    assert (out.lane_count, out.segment, out.theta_cv, out.stop) == (1, "right", 20.0, False)


def test_right_lane_only_turns_left(detector: LaneDetector) -> None:
    out = detector.steer(with_line(tarp_frame(), 170))
    assert (out.lane_count, out.segment, out.theta_cv, out.stop) == (1, "left", 10.0, False)


def test_no_lane_is_stop(detector: LaneDetector) -> None:
    out = detector.steer(tarp_frame())
    assert out.stop and out.lane_count == 0 and out.segment == "out"


def test_grey_tape_below_the_white_mask_is_not_a_lane(detector: LaneDetector) -> None:
    frame = with_line(tarp_frame(), 30)
    frame[frame == 250] = 180  # dim tape: below inRange's 215
    assert detector.steer(frame).stop


def test_line_outside_the_rois_is_ignored(detector: LaneDetector) -> None:
    assert detector.steer(with_line(tarp_frame(), 100)).stop


@pytest.mark.parametrize(
    "bad",
    [{"blur_kernel": 4}, {"white_low": 240, "white_high": 200}, {"roi_rows": (50, 80)}, {"left_roi_cols": (10, 5)}],
)
def test_bad_params_are_rejected(bad: dict) -> None:
    with pytest.raises(ValidationError):
        LaneDetectionParams(**bad)
