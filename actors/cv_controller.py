"""The OpenCV controller actor: theta_C, the segment M-hat, the lane count and STOP for each labelled sample."""

from __future__ import annotations

import time

import cv2
import numpy as np

from deepnncar.lane_detection import LaneDetector
from deepnncar.messages import CvReply, SteerRequest

from .base import ActorContext
from .controller import outputs_publisher, serve


def main(ctx: ActorContext) -> None:
    published = outputs_publisher(ctx, "cv.out")  # first: the RL actor subscribes while the rest sets up
    # OpenCV's worker pool cost this actor about as much CPU as the lane detection itself on a 320x240 frame,
    # for no latency gained (docs/results.md, issue 13); the actor is its own process, so the setting is its own
    cv2.setNumThreads(1)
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

    serve(ctx, "cv.steer", compute, published)
