"""`deepnncar calibrate`: the interactive PWM calibration Donkeycar users know, for the DeepNNCar (run on the car).

Five steps, each "type a duty %, watch the car, press Enter to keep the last one": steering centre (trim), full
left, full right, throttle neutral (with the ESC arming hold), and the throttle band: the duty where the wheels
start (0 m/s) and the duty at 1 m/s. The result is merged into the car's YAML config, written atomically and
validated by loading it back before it replaces the old file.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from deepnncar.atomic import atomic_path
from deepnncar.config import Config, load_config, read_yaml
from deepnncar.errors import UserError
from deepnncar.hal.interfaces import PwmOutputs

Ask = Callable[[str], str]
Say = Callable[[str], None]
TRY_LIMITS = (5.0, 25.0)  # duties one may try: wider than the car's ranges, never beyond what a servo accepts


@dataclass
class Calibration:
    steering_neutral: float
    steering_left: float
    steering_right: float
    throttle_neutral: float
    esc_arm_s: float
    throttle_start: float  # 0 m/s: the wheels just start turning
    throttle_top: float  # 1 m/s


def _step(title: str, hint: str, start: float, apply: Callable[[float], None], ask: Ask, say: Say) -> float:
    """Try duties until the user presses Enter; returns the last one tried (or `start`)."""
    say(f"\n{title}\n  {hint}\n  Type a duty % and Enter to try it, Enter alone to keep {start:.3f}, q to quit.")
    value = start
    apply(value)
    while True:
        answer = ask(f"  duty % [{value:.3f}]: ").strip().lower()
        if answer == "":
            return value
        if answer in ("q", "quit"):
            raise UserError("calibrate", "quit; nothing written")
        try:
            tried = float(answer)
        except ValueError:
            say(f"  not a number: {answer!r}")
            continue
        if not TRY_LIMITS[0] <= tried <= TRY_LIMITS[1]:
            say(f"  keep within {TRY_LIMITS[0]}..{TRY_LIMITS[1]} %")
            continue
        value = tried
        apply(value)


def _ask_seconds(prompt: str, start: float, ask: Ask, say: Say) -> float:
    while True:
        answer = ask(f"{prompt} [{start:.1f}]: ").strip()
        if answer == "":
            return start
        try:
            value = float(answer)
        except ValueError:
            say(f"  not a number: {answer!r}")
            continue
        if 0.0 <= value <= 10.0:
            return value
        say("  keep within 0..10 s")


def interactive(cfg: Config, pwm: PwmOutputs, ask: Ask, say: Say, sleep: Callable[[float], None]) -> Calibration:
    """Walk the user through the five steps, driving `pwm`; the wheels must be off the ground."""
    a = cfg.actuation
    say("DeepNNCar calibration. Put the car on a stand: the wheels must be off the ground.")
    steer = a.neutral_steering_duty

    def steering(d: float) -> None:
        pwm.set_duty(d, a.neutral_throttle_duty)

    centre = _step("1/5 steering centre (trim)", "the wheels should point straight ahead", steer, steering, ask, say)
    left = _step(
        "2/5 full left",
        "the furthest left the servo goes without straining",
        a.steering_duty_range[0],
        steering,
        ask,
        say,
    )
    right = _step(
        "3/5 full right", "the furthest right without straining", a.steering_duty_range[1], steering, ask, say
    )
    arm = _ask_seconds("4/5 ESC arming: seconds to hold neutral at start", cfg.car.esc_arm_s, ask, say)
    pwm.set_duty(centre, a.neutral_throttle_duty)
    say(f"  holding neutral for {arm:.1f} s: the ESC should beep that it is armed")
    sleep(arm)

    def throttle(d: float) -> None:
        pwm.set_duty(centre, d)

    neutral = _step("4/5 throttle neutral", "the wheels must not turn", a.neutral_throttle_duty, throttle, ask, say)
    start = _step(
        "5/5 throttle band, 0 m/s",
        "the lowest duty at which the wheels just start to turn",
        a.throttle_curve[0][0],
        throttle,
        ask,
        say,
    )
    top = _step(
        "5/5 throttle band, 1 m/s",
        "the duty that gives 1 m/s (opto-coupler / a marked 1 m)",
        a.throttle_curve[-1][0],
        throttle,
        ask,
        say,
    )
    pwm.neutral()
    return Calibration(centre, left, right, neutral, arm, start, top)


def scaled_curve(old: list[tuple[float, float]], start: float, top: float) -> list[list[float]]:
    """The old curve's shape stretched onto [start, top] (the paper's 15.62 % = 0.65 m/s point moves with it)."""
    (d0, _), (d1, v1) = old[0], old[-1]
    out = [[start, 0.0]]
    for d, v in old[1:-1]:
        if v < 1.0:
            out.append([round(start + (d - d0) / (d1 - d0) * (top - start), 4), v])
    out.append([top, 1.0 if v1 >= 1.0 else v1])
    return out


def apply(raw: dict[str, Any], cfg: Config, cal: Calibration) -> dict[str, Any]:
    """The config mapping with the calibration merged in (actuation.* for the brain, car.* for the drivers)."""
    if not cal.steering_left < cal.steering_neutral < cal.steering_right:
        raise UserError(
            "calibrate",
            f"need left {cal.steering_left} < centre {cal.steering_neutral} < right "
            f"{cal.steering_right}; nothing written",
        )
    if not cal.throttle_neutral < cal.throttle_start < cal.throttle_top:
        raise UserError(
            "calibrate",
            f"need neutral {cal.throttle_neutral} < start {cal.throttle_start} < 1 m/s "
            f"{cal.throttle_top}; nothing written",
        )
    out = dict(raw)
    out["hal"] = out.get("hal", "car")
    act = dict(out.get("actuation") or {})
    act.update(
        steering_duty_range=[cal.steering_left, cal.steering_right],
        neutral_steering_duty=cal.steering_neutral,
        neutral_throttle_duty=cal.throttle_neutral,
        throttle_max_duty=cal.throttle_top,
        throttle_curve=scaled_curve(list(cfg.actuation.throttle_curve), cal.throttle_start, cal.throttle_top),
    )
    car = dict(out.get("car") or {})
    car.update(esc_arm_s=cal.esc_arm_s)
    out["actuation"], out["car"] = act, car
    return out


def write_config(path: Path, data: dict[str, Any]) -> Config:
    """Write atomically; the temp file is validated by loading it back before it replaces `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "# DeepNNCar car config, written by `deepnncar calibrate`\n" + yaml.safe_dump(data, sort_keys=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
        cfg = load_config(tmp)
    return cfg


def base_mapping(path: Path | None) -> tuple[dict[str, Any], Config]:
    """The raw mapping to merge into and its validated Config (configs/default.yaml when there is no car config)."""
    if path is not None and path.exists():
        raw = read_yaml(path)
        return (raw if isinstance(raw, dict) else {}), load_config(path)
    cfg = load_config(None, {"hal": "car"})
    return {}, cfg


def run_calibration(
    base: Path | None, out: Path, pwm: PwmOutputs, ask: Ask, say: Say, sleep: Callable[[float], None] = time.sleep
) -> Config:
    raw, cfg = base_mapping(base)
    try:
        cal = interactive(cfg, pwm, ask, say, sleep)
    finally:
        pwm.neutral()
    written = write_config(out, apply(raw, cfg, cal))
    say(f"\nwrote {out} (validated). Run the car with: deepnncar up --config {out}")
    return written
