"""The OpenCV controller: the paper's lane-detection algorithm and its discrete steering (section "OpenCV Controller").

Grayscale, Gaussian blur, white mask, Canny, two regions of interest, Hough lines. Both lanes seen: straight, 15 %.
Only the left lane: the track bends right, 20 %. Only the right lane: it bends left, 10 %. None: out of track, STOP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from deepnncar.decision import CvOutput


class LaneDetectionParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    frame_size: tuple[int, int] = Field(
        (200, 66), description="width, height the frame is squashed to (paper 'Lane Detection algorithm': 200x66)"
    )
    blur_kernel: int = Field(
        3, ge=1, le=15, description="Gaussian kernel size (paper: 3x3; the original code used 5x5)"
    )
    white_low: int = Field(215, ge=0, le=255, description="white mask lower bound (paper: [215, 255])")
    white_high: int = Field(255, ge=0, le=255, description="white mask upper bound (paper: [215, 255])")
    canny_low: int = Field(50, ge=0, le=1000, description="Canny lower threshold (original code: 50)")
    canny_high: int = Field(125, ge=0, le=1000, description="Canny upper threshold (original code: 125)")
    roi_rows: tuple[int, int] = Field((30, 60), description="ROI rows [start, end) of the squashed frame (original)")
    left_roi_cols: tuple[int, int] = Field((0, 60), description="left-lane ROI columns [start, end) (original code)")
    right_roi_cols: tuple[int, int] = Field((139, 199), description="right-lane ROI columns (original code)")
    hough_rho: float = Field(3.0, gt=0, description="HoughLines rho resolution, px (original code: 3)")
    hough_theta_deg: float = Field(1.0, gt=0, description="HoughLines theta resolution, degrees (original: pi/180)")
    hough_threshold: int = Field(23, ge=1, description="HoughLines accumulator threshold (original code: 23)")
    steer_straight: float = Field(15.0, description="theta_C when both lanes are seen, duty % (paper: 15 %, 0 deg)")
    steer_right: float = Field(20.0, description="theta_C when only the left lane is seen, duty % (paper: 20 %)")
    steer_left: float = Field(10.0, description="theta_C when only the right lane is seen, duty % (paper: 10 %)")

    @model_validator(mode="after")
    def _check(self) -> LaneDetectionParams:
        width, height = self.frame_size
        if self.blur_kernel % 2 == 0:
            raise ValueError("blur_kernel must be odd")
        if self.white_low > self.white_high:
            raise ValueError("white_low must not exceed white_high")
        if self.canny_low > self.canny_high:
            raise ValueError("canny_low must not exceed canny_high")
        for name, (lo, hi), limit in (
            ("roi_rows", self.roi_rows, height),
            ("left_roi_cols", self.left_roi_cols, width),
            ("right_roi_cols", self.right_roi_cols, width),
        ):
            if not 0 <= lo < hi <= limit:
                raise ValueError(f"{name} {lo, hi} must satisfy 0 <= start < end <= {limit}")
        return self


@dataclass(frozen=True)
class LaneDetection:
    """What the detector saw, with the intermediate images for the livestream overlay."""

    left_lane: bool
    right_lane: bool
    edges: np.ndarray  # Canny output of the squashed frame


class LaneDetector:
    """The paper's lane-detection algorithm; pure: one frame in, one answer out."""

    def __init__(self, params: LaneDetectionParams) -> None:
        self.params = params

    def detect(self, image_bgr: np.ndarray) -> LaneDetection:
        import cv2  # here, not at the top: every actor reads these params, few need OpenCV

        p = self.params
        small = cv2.resize(image_bgr, p.frame_size, interpolation=cv2.INTER_AREA)
        gray = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)  # the paper's order: gray first, then the scalar mask
        blurred = cv2.GaussianBlur(gray, (p.blur_kernel, p.blur_kernel), 0)
        mask = cv2.inRange(blurred, p.white_low, p.white_high)
        edges = cv2.Canny(mask, p.canny_low, p.canny_high)
        r0, r1 = p.roi_rows
        left = self._has_line(edges[r0:r1, p.left_roi_cols[0] : p.left_roi_cols[1]])
        right = self._has_line(edges[r0:r1, p.right_roi_cols[0] : p.right_roi_cols[1]])
        return LaneDetection(left_lane=left, right_lane=right, edges=edges)

    def _has_line(self, roi: np.ndarray) -> bool:
        import cv2

        p = self.params
        lines = cv2.HoughLines(roi, p.hough_rho, np.deg2rad(p.hough_theta_deg), p.hough_threshold)
        return lines is not None and len(lines) > 0

    def steer(self, image_bgr: np.ndarray) -> CvOutput:
        """θ_C, the segment M̂, the lane count and STOP for one camera frame."""
        return self.decide(self.detect(image_bgr))

    def decide(self, seen: LaneDetection) -> CvOutput:
        p = self.params
        if seen.left_lane and seen.right_lane:
            return CvOutput(theta_cv=p.steer_straight, lane_count=2, segment="straight", stop=False)
        if seen.left_lane:
            return CvOutput(theta_cv=p.steer_right, lane_count=1, segment="right", stop=False)
        if seen.right_lane:
            return CvOutput(theta_cv=p.steer_left, lane_count=1, segment="left", stop=False)
        return CvOutput(theta_cv=p.steer_straight, lane_count=0, segment="out", stop=True)


def overlay(image: np.ndarray, det: LaneDetection, p: LaneDetectionParams) -> np.ndarray:
    """The LD algorithm's view on the frame: Canny edges (green), both ROIs (yellow: lane seen, red: not). Drawn by
    the desk client and the web dashboard."""
    import cv2  # lazily, like the detector: actors that only read the config stay small

    h, w = image.shape[:2]
    edges = cv2.resize(det.edges, (w, h), interpolation=cv2.INTER_NEAREST)
    out = image.copy()
    out[edges > 0] = (0, 255, 0)
    sx, sy = w / p.frame_size[0], h / p.frame_size[1]
    r0, r1 = p.roi_rows
    for (c0, c1), seen in ((p.left_roi_cols, det.left_lane), (p.right_roi_cols, det.right_lane)):
        color = (0, 220, 255) if seen else (0, 0, 255)
        cv2.rectangle(out, (int(c0 * sx), int(r0 * sy)), (int(c1 * sx) - 1, int(r1 * sy) - 1), color, 2)
    return out
