"""The LEC actor: the speed-aware DAVE-II's theta_L for each labelled sample (ONNX; no torch on the car)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from deepnncar.build import load_lec
from deepnncar.messages import LecReply, SteerRequest

from .base import ActorContext
from .controller import outputs_publisher, serve

if TYPE_CHECKING:
    from deepnncar.lec.inference import LecModel


def warm_up(model: LecModel, dims: dict[str, int], speed_pwm: float) -> float:
    """One inference on a blank camera-sized frame before the actor serves (and so before its first heartbeat):
    the model's own smoke run is on a network-sized input, and the first camera-sized frame paid the cold resize
    and allocations (about 5 ms here, docs/results.md issue 13) inside the run's first cycle. The predictor keeps
    no state between frames, so the warm-up changes no answer."""
    return model.predict(np.zeros((dims["camera_height"], dims["camera_width"], 3), np.uint8), speed_pwm)


def main(ctx: ActorContext) -> None:
    published = outputs_publisher(ctx, "lec.out")  # before the model: the RL actor subscribes meanwhile
    model = load_lec(ctx.config)
    warm_up(model, ctx.config.image_dims(), ctx.config.actuation.speed_to_duty(ctx.config.run.speed_mps))

    def compute(image: np.ndarray, request: SteerRequest) -> LecReply | str:
        if request.speed_pwm is None:
            return "the LEC needs speed_pwm"  # the speed-aware DAVE-II steers for a given speed
        theta_lec = model.predict(image, request.speed_pwm)
        return LecReply(label=request.label, theta_lec=theta_lec, t_done=time.monotonic())

    serve(ctx, "lec.steer", compute, published)
