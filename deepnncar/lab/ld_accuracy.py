"""Lane-detection accuracy against the simulator's ground truth (paper, 'OpenCV Controller', Table 'PR').

The paper's human supervisor labelled 3000 images straight or curved and compared the LD algorithm's class with it.
Here the pure-pursuit expert drives the simulated car in lockstep at the camera's 30 Hz, with the set speed varied
over 0.25-0.65 m/s and short seeded steering perturbations so the car is not always centred. Every frame goes through
`LaneDetector`, and its class is compared with the ground-truth segment at the car's position:

- LD "straight" = 2 lanes, "curved" = 1 lane (left or right), "out" = 0 lanes (counted separately, and always wrong);
- truth "curved" = `in_curve`. `near_curve` (0.5 m before / 0.2 m after a curve) is ambiguous, so both readings are
  reported: scheme "near_curve_straight" (the primary one: the car is not yet / no longer on the curve) and
  "near_curve_curved" (the camera, looking ahead of the car, may already see the curve).
- a third reading, "camera_view", is closer to the paper's human who labelled what each *image* shows: the segment
  at the arc length the centre row of the LD's region of interest looks at (`roi_look_ahead_m`, from the camera
  config), near_curve counted straight.

The metric functions are pure (counts in, numbers out); `lane_detection_accuracy` is the driver.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from deepnncar.decision import CvOutput

LD_CLASSES = ("straight", "curved", "out")
TRUTH_CLASSES = ("straight", "curved")
TRUTH_SEGMENTS = ("straight", "near_curve", "in_curve")
SCHEMES = {"near_curve_straight": "straight", "near_curve_curved": "curved"}  # scheme -> what near_curve counts as
VIEW_SCHEME = "camera_view"
PRIMARY_SCHEME = "near_curve_straight"

# Paper, 'OpenCV Controller': 3000 images, Table 'PR' and the F1 scores in the text.
PAPER_LD: dict[str, Any] = {
    "images": 3000,
    "accuracy": 89.6,
    "straight": {"precision": 97.73, "recall": 87.78, "f1": 92.4},
    "curved": {"precision": 90.78, "recall": 93.05, "f1": 91.8},
}


class LdAccuracyParams(BaseModel):
    """How the expert's drive is varied while the detector is scored."""

    model_config = ConfigDict(extra="forbid")

    frame_rate_hz: float = Field(30.0, gt=0, le=240, description="camera rate (paper 'Sensors': 30 FPS)")
    speeds_mps: tuple[float, float] = Field(
        (0.25, 0.65), description="set speed range, m/s (paper 'Performance of the Controllers': 0.25-0.65)"
    )
    speed_hold_s: tuple[float, float] = Field((3.0, 8.0), description="each set speed is held this long (uniform)")
    perturb_rate_hz: float = Field(0.25, ge=0, le=10, description="perturbations started per second (Poisson)")
    perturb_duration_s: tuple[float, float] = Field((0.2, 0.5), description="length of one perturbation (uniform)")
    perturb_offset_duty: tuple[float, float] = Field((1.0, 2.5), description="|steering offset| added, duty %")


class Detector(Protocol):
    def steer(self, image_bgr: np.ndarray) -> CvOutput: ...


@dataclass(frozen=True)
class FrameResult:
    """One scored frame."""

    track: str
    segment: str  # ground truth: straight / near_curve / in_curve
    curve_direction: str | None  # ground truth: left / right / None
    ld_class: str  # straight / curved / out
    ld_direction: str | None  # left / right for a curved answer (the LD's M̂), else None
    view_segment: str = ""  # ground truth where the LD's region of interest looks (see roi_look_ahead_m)


def ld_class(out: CvOutput) -> tuple[str, str | None]:
    """The detector's answer as the paper's class: 2 lanes straight, 1 lane curved (with M̂'s direction), 0 out."""
    if out.lane_count >= 2:
        return "straight", None
    if out.lane_count == 1:
        return "curved", out.segment if out.segment in ("left", "right") else None
    return "out", None


def roi_look_ahead_m(render: Any, ld: Any, wheelbase_m: float) -> float:
    """Ground distance (m) from the car's centre to where the centre row of the LD's ROI looks (flat floor), through
    the camera's lens model (deepnncar.sim.camera)."""
    from deepnncar.sim.camera import ground_distance_at_row

    row = (ld.roi_rows[0] + ld.roi_rows[1]) / 2.0 * render.height / ld.frame_size[1]  # in camera pixels
    return ground_distance_at_row(render, row) + render.mount_forward_m - wheelbase_m / 2.0


def truth_class(segment: str, near_curve_as: str) -> str:
    if segment == "in_curve":
        return "curved"
    if segment == "near_curve":
        return near_curve_as
    return "straight"


def confusion(frames: Iterable[FrameResult], near_curve_as: str, view: bool = False) -> dict[str, dict[str, int]]:
    """Rows = truth class (straight, curved), columns = LD class (straight, curved, out)."""
    matrix = {t: dict.fromkeys(LD_CLASSES, 0) for t in TRUTH_CLASSES}
    for f in frames:
        matrix[truth_class(f.view_segment if view else f.segment, near_curve_as)][f.ld_class] += 1
    return matrix


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def classification_metrics(matrix: dict[str, dict[str, int]]) -> dict[str, Any]:
    """Precision, recall and F1 per class (%, None when undefined), overall accuracy; an "out" answer is a miss."""
    total = sum(sum(row.values()) for row in matrix.values())
    classes: dict[str, dict[str, float | int | None]] = {}
    for c in TRUTH_CLASSES:
        tp = matrix[c][c]
        predicted = sum(matrix[t][c] for t in TRUTH_CLASSES)
        support = sum(matrix[c].values())
        p, r = _ratio(tp, predicted), _ratio(tp, support)
        f1 = 2 * p * r / (p + r) if p is not None and r is not None and p + r > 0 else None
        classes[c] = {
            "precision": None if p is None else 100.0 * p,
            "recall": None if r is None else 100.0 * r,
            "f1": None if f1 is None else 100.0 * f1,
            "support": support,
            "predicted": predicted,
        }
    correct = sum(matrix[c][c] for c in TRUTH_CLASSES)
    out = sum(matrix[t]["out"] for t in TRUTH_CLASSES)
    return {
        "frames": total,
        "accuracy": None if not total else 100.0 * correct / total,
        "out_frames": out,
        "confusion": matrix,
        "classes": classes,
    }


def by_segment(frames: Iterable[FrameResult]) -> dict[str, dict[str, int]]:
    """Raw counts: ground-truth segment (all three) x LD class, so any reading of near_curve can be recomputed."""
    table = {s: dict.fromkeys(LD_CLASSES, 0) for s in TRUTH_SEGMENTS}
    for f in frames:
        table.setdefault(f.segment, dict.fromkeys(LD_CLASSES, 0))[f.ld_class] += 1
    return table


def direction_agreement(frames: Iterable[FrameResult]) -> dict[str, Any]:
    """On in-curve frames the LD called curved: how often its M̂ (left/right) matches the curve's direction."""
    counts: Counter[str] = Counter()
    for f in frames:
        if f.segment == "in_curve" and f.ld_class == "curved" and f.curve_direction is not None:
            counts["agree" if f.ld_direction == f.curve_direction else "disagree"] += 1
    n = counts["agree"] + counts["disagree"]
    return {"frames": n, "agree": counts["agree"], "percent": None if not n else 100.0 * counts["agree"] / n}


def summarise(frames: Sequence[FrameResult]) -> dict[str, Any]:
    """All the figures for one set of frames: both schemes, raw per-segment counts, direction agreement."""
    schemes = {name: classification_metrics(confusion(frames, as_)) for name, as_ in SCHEMES.items()}
    if frames and all(f.view_segment for f in frames):
        schemes[VIEW_SCHEME] = classification_metrics(confusion(frames, "straight", view=True))
    return {
        "frames": len(frames),
        "schemes": schemes,
        "by_segment": by_segment(frames),
        "direction": direction_agreement(frames),
    }


class _Driver:
    """The expert plus the speed schedule and perturbations (randomness only from rng)."""

    def __init__(
        self,
        expert: Any,
        params: LdAccuracyParams,
        curve: Sequence[tuple[float, float]],
        steering_range: tuple[float, float],
        rng: np.random.Generator,
    ) -> None:
        self.expert = expert
        self.p = params
        self.curve = curve
        self.steering_range = sorted(steering_range)
        self.rng = rng
        self.next_speed_change_s = -1.0
        self.target_mps = 0.0
        self.perturb_until_s = -1.0
        self.offset = 0.0

    def throttle_duty(self, t: float) -> float:
        from deepnncar.units import throttle_mps_to_duty

        if t >= self.next_speed_change_s:
            self.target_mps = float(self.rng.uniform(*self.p.speeds_mps))
            self.next_speed_change_s = t + float(self.rng.uniform(*self.p.speed_hold_s))
        return throttle_mps_to_duty(self.target_mps, self.curve)

    def steering_duty(self, truth: Any, dt: float) -> float:
        duty = float(self.expert.steering_duty(truth))
        t = truth.time_s
        if t >= self.perturb_until_s and self.rng.random() < self.p.perturb_rate_hz * dt:
            self.perturb_until_s = t + float(self.rng.uniform(*self.p.perturb_duration_s))
            self.offset = float(self.rng.uniform(*self.p.perturb_offset_duty)) * float(self.rng.choice([-1.0, 1.0]))
        if t < self.perturb_until_s:
            lo, hi = self.steering_range
            duty = min(hi, max(lo, duty + self.offset))
        return duty


def _split(frames: int, n: int) -> list[int]:
    base, extra = divmod(frames, n)
    return [base + (1 if i < extra else 0) for i in range(n)]


def drive_and_score(
    cfg: Any,
    track_path: Path,
    frames: int,
    seed: int,
    detector: Detector,
    params: LdAccuracyParams,
    on_frame: Callable[[], None] | None = None,
) -> list[FrameResult]:
    """Drive one track for `frames` camera frames and score each with the detector."""
    from deepnncar.sim.expert import ExpertParams, PurePursuitExpert
    from deepnncar.sim.track import load_track
    from deepnncar.sim.world import World

    track = load_track(track_path)
    rng = np.random.default_rng(seed)
    world = World(track, cfg.sim, seed=seed)
    world.reset(s=float(rng.uniform(0.0, world.track.length_m)))
    vehicle = cfg.sim.vehicle
    expert = PurePursuitExpert(world.track, ExpertParams(vehicle=vehicle))
    driver = _Driver(expert, params, vehicle.throttle_curve, cfg.actuation.steering_duty_range, rng)
    dt = 1.0 / params.frame_rate_hz
    ahead = roi_look_ahead_m(cfg.sim.render, cfg.lane_detection, vehicle.wheelbase_m)
    results: list[FrameResult] = []
    for _ in range(frames):
        truth = world.truth()
        cls, direction = ld_class(detector.steer(world.render()))
        view = str(world.track.segment_at(world.track.wrap(truth.s + ahead)))
        results.append(FrameResult(track.name, str(truth.segment), truth.curve_direction, cls, direction, view))
        world.apply_pwm(driver.steering_duty(truth, dt), driver.throttle_duty(truth.time_s))
        world.step(dt)
        if on_frame is not None:
            on_frame()
    return results


def lane_detection_accuracy(
    cfg: Any,
    tracks: list[Path],
    frames: int,
    seed: int = 0,
    detector: Detector | None = None,
    params: LdAccuracyParams | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Score the LD algorithm on `frames` frames split evenly over `tracks`; overall and per-track figures.

    `detector` defaults to `LaneDetector(cfg.lane_detection)`; pass another (anything with `steer(image)`) to test.
    """
    from deepnncar.errors import UserError
    from deepnncar.lane_detection import LaneDetector

    if frames < 1:
        raise UserError("ld-accuracy", f"frames must be >= 1, got {frames}")
    if not tracks:
        raise UserError("ld-accuracy", "no track given")
    params = params or LdAccuracyParams()
    detector = detector or LaneDetector(cfg.lane_detection)
    all_frames: list[FrameResult] = []
    per_track: dict[str, Any] = {}
    bar = _progress_bar(frames, progress)
    try:
        for k, (path, n) in enumerate(zip(tracks, _split(frames, len(tracks)), strict=True)):
            scored = drive_and_score(cfg, Path(path), n, seed + k, detector, params, bar.update_one)
            if scored:
                per_track[scored[0].track] = summarise(scored)
            all_frames.extend(scored)
    finally:
        bar.close()
    out = summarise(all_frames)
    out.update(
        {
            "seed": seed,
            # names, not paths: the results are committed and must not carry this checkout's location
            "tracks": [Path(t).stem for t in tracks],
            "primary_scheme": PRIMARY_SCHEME,
            "roi_look_ahead_m": roi_look_ahead_m(cfg.sim.render, cfg.lane_detection, cfg.sim.vehicle.wheelbase_m),
            "per_track": per_track,
            "params": params.model_dump(),
            "paper": PAPER_LD,
        }
    )
    return out


class _Bar:
    def __init__(self, bar: Any) -> None:
        self.bar = bar

    def update_one(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _progress_bar(total: int, enabled: bool) -> _Bar:
    if not enabled:
        return _Bar(None)
    from tqdm import tqdm

    return _Bar(tqdm(total=total, unit="frame", desc="ld-accuracy"))


def _pct(v: float | None) -> str:
    return "   -  " if v is None else f"{v:6.2f}"


def format_table(result: dict[str, Any], scheme: str | None = None) -> str:
    """Our precision/recall/F1 beside the paper's Table 'PR', then the confusion matrix."""
    scheme = scheme or result.get("primary_scheme", PRIMARY_SCHEME)
    m = result["schemes"][scheme]
    paper = PAPER_LD
    lines = [
        f"lane detection vs ground truth, {m['frames']} frames, scheme {scheme} "
        f"(paper: {paper['images']} hand-labelled images)",
        f"{'class':9} {'P ours':>7} {'P paper':>7} {'R ours':>7} {'R paper':>7} {'F1 ours':>7} {'F1 paper':>8}",
    ]
    for c in TRUTH_CLASSES:
        ours, ref = m["classes"][c], paper[c]
        lines.append(
            f"{c:9} {_pct(ours['precision']):>7} {ref['precision']:7.2f} {_pct(ours['recall']):>7} "
            f"{ref['recall']:7.2f} {_pct(ours['f1']):>7} {ref['f1']:8.1f}"
        )
    lines.append(
        f"accuracy  ours {_pct(m['accuracy'])} %   paper {paper['accuracy']:.1f} %   "
        f"('out' answers, counted wrong: {m['out_frames']})"
    )
    lines.append("confusion (rows truth, columns LD):   straight   curved      out")
    for t in TRUTH_CLASSES:
        row = m["confusion"][t]
        lines.append(f"  {t:34} {row['straight']:8d} {row['curved']:8d} {row['out']:8d}")
    return "\n".join(lines)
