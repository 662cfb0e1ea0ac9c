"""The LEC actor: the speed-aware DAVE-II's theta_L for each labelled sample (ONNX; no torch on the car)."""

from __future__ import annotations

import time

import numpy as np

from deepnncar.build import load_lec
from deepnncar.messages import LecReply, SteerRequest

from .base import ActorContext
from .controller import serve


def main(ctx: ActorContext) -> None:
    model = load_lec(ctx.config)

    def compute(image: np.ndarray, request: SteerRequest) -> LecReply | str:
        if request.speed_pwm is None:
            return "the LEC needs speed_pwm"  # the speed-aware DAVE-II steers for a given speed
        theta_lec = model.predict(image, request.speed_pwm)
        return LecReply(label=request.label, theta_lec=theta_lec, t_done=time.monotonic())

    serve(ctx, "lec.steer", compute, "lec.out")
