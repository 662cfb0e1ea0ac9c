"""The LEC actor: the speed-aware DAVE-II's theta_L for each labelled sample (ONNX; no torch on the car)."""

from __future__ import annotations

from typing import Any

from deepnncar.build import load_lec
from deepnncar.messaging.codec import Message

from .base import ActorContext
from .controller import serve


def main(ctx: ActorContext) -> None:
    model = load_lec(ctx.config)

    def compute(sample: Message, request: Message) -> dict[str, Any]:
        return {"theta_lec": model.predict(sample.arrays["image"], float(request.fields["speed_pwm"]))}

    serve(ctx, "lec.steer", "lec_reply", compute)
