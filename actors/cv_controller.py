"""The OpenCV controller actor: theta_C, the segment M-hat, the lane count and STOP for each labelled sample."""

from __future__ import annotations

import time

import numpy as np

from deepnncar.lane_detection import LaneDetector
from deepnncar.messages import CvReply, SteerRequest

from .base import ActorContext
from .controller import serve


def main(ctx: ActorContext) -> None:
    detector = LaneDetector(ctx.config.lane_detection)

    def compute(image: np.ndarray, request: SteerRequest) -> CvReply:
        out = detector.steer(image)
        return CvReply(
            label=request.label,
            theta_cv=out.theta_cv,
            lane_count=out.lane_count,
            segment=out.segment,
            stop=out.stop,
            t_done=time.monotonic(),
        )

    serve(ctx, "cv.steer", compute, "cv.out")
