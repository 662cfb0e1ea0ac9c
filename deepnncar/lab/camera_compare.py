"""The simulated webcam beside the real one: the same statistics of both frames, computed by the same code.

Behind `deepnncar camera-compare` (docs/simulator.md, "The camera"). Off the car's runtime path: only this command and
the tests import it. Every statistic is taken below the overlay rows: the real frame's top rows carry the authors'
red text (their blur study), so rows above `overlay_rows` (of the 240-row frame) are left out of both frames.

- HSV value and saturation: mean and std (OpenCV's 8-bit HSV).
- Bright fraction: share of pixels at or above the lane detector's white threshold (215 grey) in its ROI rows (30-60)
  of the frame squashed to 200x66, over the full width. The simulated one is split into tape and glare: a pixel is
  "tape" if it is bright in the same frame rendered without glare, "glare" if only the glare made it bright.
- Laplacian variance (the authors' sharpness measure): `cv2.Laplacian(grey, CV_64F).var()` on the 320x240 frame.
- Tape rows: the bright connected components of the squashed frame with at least `tape_min_area` pixels (glints are
  smaller): each one's rows and columns. On the simulated frame they are taken from the frame without glare.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from deepnncar.lane_detection import LaneDetectionParams

OVERLAY_ROWS = 66  # the real frame's three lines of red text end at row 64 of 240
# px of the 200x66 frame. frame0's largest glint (rows 41-49, cols 26-39) covers 55 px, so this rule lists it as a
# third "tape"; scripts/glint_shape.py separates glints from tape at 100 px (docs/simulator.md "Sixth pass")
TAPE_MIN_AREA = 40


@dataclass(frozen=True)
class Pose:
    """Where the simulated car stands for the comparison, heading along the centreline."""

    track: str
    s: float  # arc length of the centre of the car (m)
    lateral_offset_m: float  # + = left of the centreline
    speed_mps: float  # the moving frame's speed; its yaw rate is speed x the centreline's curvature


# Like frame0: mid-way through a right turn (the kidney's second curve, |kappa| 1.4 1/m), the outer tape sweeping
# across the top left, the inner one in the right-hand edge; 6 cm right of the centreline. The camera was matched
# at this pose (docs/simulator.md, "The camera"); the octagon track 1 has no turn this tight.
DEFAULT_POSE = Pose("track1-kidney", 3.25, -0.06, 0.65)


def pose_renderer(track: Any, pose: Pose, lit: Any, bare: Any, wheelbase_m: float) -> Any:
    """`render(glare, speed_mps, rng)` at the pose: `lit` and `bare` are Renderers with and without glare."""
    x, y, h = track.pose_at(pose.s)
    x, y = x - pose.lateral_offset_m * math.sin(h), y + pose.lateral_offset_m * math.cos(h)
    half = wheelbase_m / 2.0
    x_rear, y_rear = x - half * math.cos(h), y - half * math.sin(h)
    kappa = track.curvature_at(pose.s)

    def render(glare: bool, speed_mps: float, rng: np.random.Generator) -> np.ndarray:
        return (lit if glare else bare).render(x_rear, y_rear, h, speed_mps, speed_mps * kappa, rng)

    return render


def squashed_grey(frame_bgr: np.ndarray, ld: LaneDetectionParams) -> np.ndarray:
    """The lane detector's view: INTER_AREA to 200x66, then grey (deepnncar.lane_detection)."""
    small = cv2.resize(frame_bgr, ld.frame_size, interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)


def squashed_row(row: int, frame_height: int, ld: LaneDetectionParams) -> int:
    """First squashed row wholly below camera row `row`."""
    return math.ceil(row * ld.frame_size[1] / frame_height)


def photometry(frame_bgr: np.ndarray, overlay_rows: int = OVERLAY_ROWS) -> dict[str, float]:
    """Mean/std of HSV value and saturation, and the Laplacian variance, below the overlay rows."""
    below = frame_bgr[overlay_rows:]
    hsv = cv2.cvtColor(below, cv2.COLOR_BGR2HSV)
    grey = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    lap = cv2.Laplacian(grey, cv2.CV_64F)[overlay_rows + 1 :]  # the first row's kernel reaches into the overlay
    return {
        "v_mean": float(hsv[..., 2].mean()),
        "v_std": float(hsv[..., 2].std()),
        "s_mean": float(hsv[..., 1].mean()),
        "s_std": float(hsv[..., 1].std()),
        "laplacian_var": float(lap.var()),
    }


def bright_fraction(frame_bgr: np.ndarray, ld: LaneDetectionParams) -> float:
    """Share of the ROI rows' pixels at or above the white threshold, in the squashed grey frame."""
    grey = squashed_grey(frame_bgr, ld)
    r0, r1 = ld.roi_rows
    return float((grey[r0 : r1 + 1] >= ld.white_low).mean())


def bright_components(grey: np.ndarray, white_low: int, top: int) -> tuple[int, np.ndarray, np.ndarray]:
    """The 8-connected components of the pixels at or above white_low below row `top`: (count, labels, stats) as
    cv2.connectedComponentsWithStats gives them, component 0 the background."""
    mask = (grey >= white_low).astype(np.uint8)
    mask[:top] = 0
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    return n, labels, stats


def tape_components(
    frame_bgr: np.ndarray, ld: LaneDetectionParams, overlay_rows: int = OVERLAY_ROWS, min_area: int = TAPE_MIN_AREA
) -> list[dict[str, int]]:
    """Bright blobs big enough to be tape, below the overlay rows of the squashed frame, largest first."""
    grey = squashed_grey(frame_bgr, ld)
    n, _, stats = bright_components(grey, ld.white_low, squashed_row(overlay_rows, frame_bgr.shape[0], ld))
    blobs = [
        {
            "row_first": int(y),
            "row_last": int(y + h - 1),
            "col_first": int(x),
            "col_last": int(x + w - 1),
            "area": int(a),
        }
        for x, y, w, h, a in stats[1:n]
        if a >= min_area
    ]
    return sorted(blobs, key=lambda b: -b["area"])


def real_stats(frames: dict[str, np.ndarray], ld: LaneDetectionParams) -> dict[str, Any]:
    """Statistics of the real frames: all of frame0's, and the Laplacian variance of the others."""
    f0 = frames["frame0"]
    out: dict[str, Any] = photometry(f0)
    out["bright_roi"] = bright_fraction(f0, ld)
    out["tapes"] = tape_components(f0, ld)
    out["laplacian_var_others"] = {k: photometry(v)["laplacian_var"] for k, v in frames.items() if k != "frame0"}
    return out


def sim_stats(
    render: Any, ld: LaneDetectionParams, speed_mps: float, seed: int = 0
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Statistics of the simulated frame, and the frames. `render(glare, speed_mps, rng)` draws it at the pose."""
    rest = render(True, 0.0, np.random.default_rng(seed))
    bare = render(False, 0.0, np.random.default_rng(seed))
    moving = render(True, speed_mps, np.random.default_rng(seed))
    out: dict[str, Any] = photometry(rest)
    out["laplacian_var_moving"] = photometry(moving)["laplacian_var"]
    grey, grey_bare = squashed_grey(rest, ld), squashed_grey(bare, ld)
    r0, r1 = ld.roi_rows
    bright = grey[r0 : r1 + 1] >= ld.white_low
    tape = grey_bare[r0 : r1 + 1] >= ld.white_low
    out["bright_roi"] = float(bright.mean())
    out["bright_roi_tape"] = float((bright & tape).mean())
    out["bright_roi_glare"] = float((bright & ~tape).mean())
    out["tapes"] = tape_components(bare, ld)
    return out, {"rest": rest, "bare": bare, "moving": moving}


def goals(real: dict[str, Any], sim: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The issue's goals: mean V and S within 15 %, bright fraction and Laplacian variance within a factor 1.5."""

    def ratio(key: str) -> float:
        return sim[key] / real[key] if real[key] else math.inf

    out: dict[str, dict[str, Any]] = {}
    for key in ("v_mean", "s_mean"):
        r = ratio(key)
        out[key] = {"ratio": r, "goal": "within 15 %", "met": abs(r - 1.0) <= 0.15}
    for key in ("bright_roi", "laplacian_var"):
        r = ratio(key)
        out[key] = {"ratio": r, "goal": "within x1.5", "met": 1 / 1.5 <= r <= 1.5}
    return out


def load_real_frames(folder: Path) -> dict[str, np.ndarray]:
    """frame0.png (required), frame1.png and frame2.png (if present) from the reference folder."""
    frames = {}
    for name in ("frame0", "frame1", "frame2"):
        path = folder / f"{name}.png"
        img = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.is_file() else None  # no OpenCV warning if absent
        if img is not None:
            frames[name] = img
    return frames


def side_by_side(real: np.ndarray, sims: dict[str, np.ndarray], ld: LaneDetectionParams) -> np.ndarray:
    """One picture: the real frame and the simulated ones at full size, and below each its squashed LD view with the
    ROI rows marked."""
    tiles = [("real frame0", real)] + [(f"sim {k}", v) for k, v in sims.items()]
    cols = []
    for label, img in tiles:
        small = cv2.resize(img, ld.frame_size, interpolation=cv2.INTER_AREA)
        small = cv2.resize(
            small,
            (img.shape[1], round(img.shape[1] * ld.frame_size[1] / ld.frame_size[0])),
            interpolation=cv2.INTER_NEAREST,
        )
        scale = small.shape[0] / ld.frame_size[1]
        for r in ld.roi_rows:
            cv2.line(small, (0, round(r * scale)), (small.shape[1] - 1, round(r * scale)), (0, 255, 0), 1)
        top = img.copy()
        cv2.putText(top, label, (4, img.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1, cv2.LINE_AA)
        cols.append(np.vstack([top, np.zeros((4, img.shape[1], 3), np.uint8), small]))
    gap = np.zeros((cols[0].shape[0], 4, 3), np.uint8)
    row: list[np.ndarray] = []
    for c in cols:
        row += [c, gap]
    return np.hstack(row[:-1])


def radial_profile(frame_bgr: np.ndarray, overlay_rows: int = OVERLAY_ROWS, step_px: int = 15) -> list[dict[str, Any]]:
    """Median HSV value of the tarp (grey < 150: no tape, no glints) in rings around the frame's centre, below the
    overlay rows, relative to the rings inside 90 px: the vignetting's shape."""
    hsv = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV)
    grey = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    h, w = grey.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx + 0.5 - w / 2.0, yy + 0.5 - h / 2.0)
    tarp = (yy >= overlay_rows) & (grey < 150)
    centre = float(np.median(hsv[..., 2][tarp & (r < 90)]))
    out = []
    for r0 in range(0, math.ceil(r.max()), step_px):
        ring = tarp & (r >= r0) & (r < r0 + step_px)
        if ring.sum() >= 20:
            out.append(
                {
                    "r_px": r0 + step_px / 2.0,
                    "pixels": int(ring.sum()),
                    "relative_v": float(np.median(hsv[..., 2][ring])) / centre,
                }
            )
    return out


def fit_vignetting(profile: list[dict[str, Any]]) -> tuple[float, float]:
    """Least-squares (r_half, n) of 1 / (1 + (r / r_half)^n) to a radial profile, weighted by pixel count."""
    from scipy.optimize import curve_fit

    r = np.array([b["r_px"] for b in profile])
    v = np.array([b["relative_v"] for b in profile])
    wts = np.array([b["pixels"] for b in profile], float)
    (r_half, n), _ = curve_fit(
        lambda x, a, b: 1.0 / (1.0 + (x / a) ** b),
        r,
        v,
        p0=(190.0, 20.0),
        sigma=1.0 / np.sqrt(wts),
        bounds=((50.0, 1.0), (1000.0, 100.0)),
    )
    return float(r_half), float(n)


def tarp_median(frame_bgr: np.ndarray, overlay_rows: int = OVERLAY_ROWS, radius_px: float = 80.0) -> list[float]:
    """Median BGR of the tarp (grey < 150) within radius_px of the centre, below the overlay rows: what the tarp's
    colour was read from."""
    grey = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    h, w = grey.shape
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (yy >= overlay_rows) & (grey < 150) & (np.hypot(xx + 0.5 - w / 2.0, yy + 0.5 - h / 2.0) < radius_px)
    return [float(c) for c in np.median(frame_bgr[mask], axis=0)]
