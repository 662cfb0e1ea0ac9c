"""A single-process peer for `deepnncar bench`: the same parts the actor stack runs, called in one 30 Hz loop the
way Donkeycar's `Vehicle` runs its parts (each part reads named values from a shared memory dict and writes its
outputs back, then the loop sleeps to the next period).

Parts: camera frames from memory (rendered beforehand by the bench, loaded from an .npy file without pickle), the
OpenCV lane detector, the ONNX LEC on one thread, a fixed 0.8/0.2 blend (W_L, W_C) and a null actuator that
limits the command as the GPIO actor does and drops it. It prints one JSON object: CPU per cycle (user + system of
this process, all threads), frame->actuation (frame taken from memory -> actuator called), PSS at the end and the
first actuation's monotonic time, so the bench can set it against its launch.

    python -m deepnncar.lab.peer_loop --frames FRAMES.npy --cycles 600 [--lec]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from deepnncar.actuation import limit_command
from deepnncar.config import load_config
from deepnncar.lane_detection import LaneDetector
from deepnncar.stats import percentiles

RATE_HZ = 30.0
W_LEC, W_CV = 0.8, 0.2  # the fixed blend of the peer (the paper's FW strategy with these weights)

Part = tuple[Callable[..., Any], list[str], list[str]]  # run(*inputs) -> outputs, input names, output names


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def build_parts(frames: np.ndarray, with_lec: bool, cfg_path: Path | None) -> list[Part]:
    cfg = load_config(cfg_path)
    detector = LaneDetector(cfg.lane_detection)
    speed_pwm = cfg.actuation.speed_to_duty(cfg.run.speed_mps)
    counter = {"i": 0}

    def camera() -> tuple[np.ndarray, float]:
        image = frames[counter["i"] % len(frames)]
        counter["i"] += 1
        return image, time.perf_counter()

    def cv(image: np.ndarray) -> float:
        return detector.steer(image).theta_cv

    parts: list[Part] = [(camera, [], ["cam/image", "cam/t"]), (cv, ["cam/image"], ["theta_cv"])]
    if with_lec:
        from deepnncar.build import load_lec

        lec = load_lec(cfg)
        parts.append((lambda image: lec.predict(image, speed_pwm), ["cam/image"], ["theta_lec"]))
        parts.append((lambda tl, tc: W_LEC * tl + W_CV * tc, ["theta_lec", "theta_cv"], ["angle"]))
    else:
        parts.append((lambda tc: tc, ["theta_cv"], ["angle"]))

    def actuator(angle: float, t_frame: float) -> float:
        limit_command(cfg.actuation, angle, speed_pwm)  # what a real actuator would write; the null one drops it
        now = time.perf_counter()
        return now - t_frame

    parts.append((actuator, ["angle", "cam/t"], ["f2a"]))
    return parts


def run_loop(parts: list[Part], cycles: int) -> dict[str, Any]:
    memory: dict[str, Any] = {}
    f2a: list[float] = []
    first_actuation: float | None = None
    period = 1.0 / RATE_HZ
    cpu0 = _cpu_s()
    next_t = time.perf_counter()
    for _ in range(cycles):
        for run, inputs, outputs in parts:
            out = run(*(memory[k] for k in inputs))
            if len(outputs) == 1:
                memory[outputs[0]] = out
            else:
                memory.update(zip(outputs, out, strict=True))
        f2a.append(memory["f2a"])
        if first_actuation is None:
            first_actuation = time.monotonic()
        next_t += period
        time.sleep(max(0.0, next_t - time.perf_counter()))
    cpu = _cpu_s() - cpu0
    return {
        "cycles": cycles,
        "cpu_ms_per_cycle": 1000.0 * cpu / cycles,
        "frame_to_actuation_ms": percentiles(f2a, 1000.0),
        "first_actuation_t": first_actuation,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deepnncar.lab.peer_loop")
    parser.add_argument("--frames", type=Path, required=True, help=".npy array of BGR frames (N, H, W, 3)")
    parser.add_argument("--cycles", type=int, default=600)
    parser.add_argument("--lec", action="store_true", help="the LEC and the blend too (else the lane detector alone)")
    parser.add_argument("--config", type=Path)
    args = parser.parse_args(argv)
    frames = np.load(args.frames, allow_pickle=False)
    parts = build_parts(frames, args.lec, args.config)
    result = run_loop(parts, args.cycles)
    result["pss_mb"] = psutil.Process().memory_full_info().pss / 1e6
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
