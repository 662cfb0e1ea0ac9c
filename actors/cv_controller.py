"""The OpenCV controller actor: theta_C, the segment M-hat, the lane count and STOP for each labelled sample."""

from __future__ import annotations

from typing import Any

from deepnncar.lane_detection import LaneDetector
from deepnncar.messaging.codec import Message

from .base import ActorContext
from .controller import serve


def main(ctx: ActorContext) -> None:
    detector = LaneDetector(ctx.config.lane_detection)

    def compute(sample: Message, _request: Message) -> dict[str, Any]:
        out = detector.steer(sample.arrays["image"])
        return {"theta_cv": out.theta_cv, "lane_count": out.lane_count, "segment": out.segment, "stop": out.stop}

    serve(ctx, "cv.steer", "cv_reply", compute)
