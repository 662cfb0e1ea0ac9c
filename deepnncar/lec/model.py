"""The paper's modified DAVE-II (section 'LEC Controller'): image + speed in, steering out. Training only (torch).

Five convolutions as in DAVE-II (24, 36, 48 of 5x5 stride 2; 64, 64 of 3x3) on a 3x66x200 image give 64x1x18 = 1152
features. The paper adds the speed nu as an input and has six fully connected layers; no code for it is public, so
here the speed goes through two small FC layers (1 -> 16 -> 16) that are concatenated with the 1152 conv features,
followed by DAVE-II's head (100 -> 50 -> 10 -> 1): 2 + 4 = 6 FC layers. The output is in scaled units
(theta_lec - 15) / 5; see deepnncar.lec.preprocess.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn

from deepnncar.lec.preprocess import IMAGE_SHAPE_CHW

SPEED_HIDDEN = 16


class DaveIISpeed(nn.Module):
    """Modified DAVE-II: forward(image (N,3,66,200) in [0,1], speed (N,1) feature) -> (N,1) scaled steering."""

    def __init__(self, dropout: float = 0.2) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 24, 5, stride=2)
        self.conv2 = nn.Conv2d(24, 36, 5, stride=2)
        self.conv3 = nn.Conv2d(36, 48, 5, stride=2)
        self.conv4 = nn.Conv2d(48, 64, 3)
        self.conv5 = nn.Conv2d(64, 64, 3)
        self.fc_speed1 = nn.Linear(1, SPEED_HIDDEN)
        self.fc_speed2 = nn.Linear(SPEED_HIDDEN, SPEED_HIDDEN)
        self.fc1 = nn.Linear(1152 + SPEED_HIDDEN, 100)
        self.fc2 = nn.Linear(100, 50)
        self.fc3 = nn.Linear(50, 10)
        self.fc_out = nn.Linear(10, 1)
        self.act = nn.ReLU()
        self.drop = nn.Dropout(dropout)

    def forward(self, image: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        x = image
        for conv in (self.conv1, self.conv2, self.conv3, self.conv4, self.conv5):
            x = self.act(conv(x))
        # torch.flatten (not view/reshape with -1 batch) exports to a static ONNX Flatten that cv2.dnn accepts.
        x = torch.flatten(x, 1)
        s = self.act(self.fc_speed1(speed))
        s = self.act(self.fc_speed2(s))
        x = torch.cat((x, s), dim=1)
        x = self.drop(self.act(self.fc1(x)))
        x = self.act(self.fc2(x))
        x = self.act(self.fc3(x))
        return self.fc_out(x)


def layer_table(model: nn.Module | None = None) -> tuple[list[dict[str, Any]], int]:
    """Each conv/linear layer's name, type, output shape (batch 1) and parameter count, and the model's total."""
    model = model if model is not None else DaveIISpeed()
    rows: list[dict[str, Any]] = []
    hooks = []

    def record(name: str, module: nn.Module) -> Callable[[nn.Module, Any, torch.Tensor], None]:
        def hook(_m: nn.Module, _inp: Any, out: torch.Tensor) -> None:
            rows.append(
                {
                    "name": name,
                    "type": type(module).__name__,
                    "output_shape": list(out.shape[1:]),
                    "params": sum(p.numel() for p in module.parameters()),
                }
            )

        return hook

    for name, module in model.named_children():
        if isinstance(module, nn.Conv2d | nn.Linear):
            hooks.append(module.register_forward_hook(record(name, module)))
    was_training = model.training
    model.train(False)
    with torch.no_grad():
        model(torch.zeros(1, *IMAGE_SHAPE_CHW), torch.zeros(1, 1))
    model.train(was_training)
    for h in hooks:
        h.remove()
    total = sum(p.numel() for p in model.parameters())
    return rows, total
