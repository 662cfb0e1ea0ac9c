"""The shape of the glints in the lane detector's ROI rows: the real frame0 against the simulated frame at
camera-compare's pose (docs/simulator.md, "The camera" and "Sixth pass").

A glint pixel is a pixel of the 200x66 squashed grey frame at or above the white threshold (215) in the ROI rows
(30-60) that is not tape. Tape is found the same way on both frames: the bright connected components of at least
TAPE_AREA pixels below the overlay rows. camera-compare's 40 px (deepnncar.lab.camera_compare.TAPE_MIN_AREA) is
too small here: frame0's largest glint, rows 41-49 and columns 26-39 of the 200x66 frame, covers 55 px, its two
tapes 260 and 154 px (the components are in the JSON, "components"). On the simulated frame the rule "bright only
because of the glare" (the frame rendered without glare) is reported too, as a check of the area rule.

Shape, on the glint mask:
- per connected component (8-connected, at least --min-area px): the second central moments (each pixel counted
  as a unit square, so a one-pixel line has a finite width) give the elongation sqrt(l_max / l_min) and the major
  axis's angle from the horizontal (0 = along the rows, 90 = down the columns); summarised pixel-weighted;
- the mask's normalised autocorrelation along the columns (vertical) and along the rows (horizontal) at lags 1-6,
  and the half-width where it falls below 0.5;
- Hough on the glints alone: the lane detector's own chain (blur, mask, Canny, HoughLines with the paper's
  settings) on the frame with the tape pixels painted tarp-dark, per ROI: does a glint alone make a "lane"?

The same at full resolution (320x240, rows 109-221, which the ROI rows come from) is reported as "full", with the
components' area floor scaled by the squash (x5.8).

Usage: python scripts/glint_shape.py [--speeds 0,0.35] [--seeds 0,1,2] [--out docs/fit/diagnosis/sixth/glint-shape.json]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from deepnncar.commands.common import parse_set
from deepnncar.config import load_config, resolve_track
from deepnncar.errors import UserError
from deepnncar.lab import camera_compare as cc
from deepnncar.lane_detection import LaneDetectionParams
from deepnncar.paths import project_root
from deepnncar.sim.render import Renderer
from deepnncar.sim.track import load_track

LAGS = 6
TAPE_AREA = 100  # px of the 200x66 frame: above every glint and below every tape of both frames (JSON)


def component_shapes(mask: np.ndarray, min_area: int) -> list[dict[str, float]]:
    """Area, elongation and major-axis angle (deg from the rows) of each 8-connected component of `mask`."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    out = []
    for k in range(1, n):
        area = int(stats[k, cv2.CC_STAT_AREA])
        if area < min_area:
            continue
        ys, xs = np.nonzero(labels == k)
        cxx = float(xs.var()) + 1 / 12
        cyy = float(ys.var()) + 1 / 12
        cxy = float(((xs - xs.mean()) * (ys - ys.mean())).mean())
        tr, det = cxx + cyy, cxx * cyy - cxy * cxy
        disc = math.sqrt(max(tr * tr / 4 - det, 0.0))
        l_max, l_min = tr / 2 + disc, tr / 2 - disc
        angle = math.degrees(0.5 * math.atan2(2 * cxy, cxx - cyy))  # major axis, from the rows
        out.append(
            {
                "area": area,
                "elongation": math.sqrt(l_max / max(l_min, 1e-9)),
                "angle_deg": abs(angle),
                "height": int(stats[k, cv2.CC_STAT_HEIGHT]),
                "width": int(stats[k, cv2.CC_STAT_WIDTH]),
            }
        )
    return out


def weighted_median(values: list[float], weights: list[float]) -> float:
    if not values:
        return float("nan")
    order = np.argsort(values)
    v, w = np.asarray(values)[order], np.asarray(weights, float)[order]
    return float(v[np.searchsorted(np.cumsum(w), 0.5 * w.sum())])


def summarise(shapes: list[dict[str, float]]) -> dict[str, Any]:
    """Pixel-weighted summary: median elongation, share of glint pixels in components elongated >= 2 and >= 3, and
    of those whose major axis is within 30 deg of vertical."""
    area = [s["area"] for s in shapes]
    total = float(sum(area)) or 1.0

    def share(pred: Any) -> float:
        return sum(s["area"] for s in shapes if pred(s)) / total

    return {
        "components": len(shapes),
        "pixels": int(sum(area)),
        "elongation_median_px_weighted": weighted_median([s["elongation"] for s in shapes], area),
        "share_elongation_ge_2": share(lambda s: s["elongation"] >= 2),
        "share_elongation_ge_3": share(lambda s: s["elongation"] >= 3),
        "share_vertical_streaks": share(lambda s: s["elongation"] >= 2 and s["angle_deg"] >= 60),
        "share_horizontal_streaks": share(lambda s: s["elongation"] >= 2 and s["angle_deg"] <= 30),
        "height_over_width_median_px_weighted": weighted_median([s["height"] / s["width"] for s in shapes], area),
    }


def autocorrelation(mask: np.ndarray) -> dict[str, Any]:
    """Normalised autocorrelation of the mask (mean removed) along the columns and the rows, lags 1..LAGS."""
    m = mask.astype(np.float64)
    m -= m.mean()
    var = float((m * m).mean()) or 1.0

    def along(axis: int) -> list[float]:
        n = m.shape[axis]
        out = []
        for lag in range(1, LAGS + 1):
            a = np.take(m, range(n - lag), axis=axis)
            b = np.take(m, range(lag, n), axis=axis)
            out.append(float((a * b).mean() / var))
        return out

    def half_width(ac: list[float]) -> float:
        prev_lag, prev = 0, 1.0
        for lag, v in enumerate(ac, start=1):
            if v < 0.5:
                return prev_lag + (prev - 0.5) / (prev - v)
            prev_lag, prev = lag, v
        return float(LAGS)

    vert, horiz = along(0), along(1)
    return {
        "vertical": vert,
        "horizontal": horiz,
        "half_width_vertical": half_width(vert),
        "half_width_horizontal": half_width(horiz),
    }


def tape_mask(grey: np.ndarray, white_low: int, top: int, min_area: int) -> np.ndarray:
    """Bright components of at least min_area px below row `top`: the tapes (camera_compare's rule)."""
    n, labels, stats = cc.bright_components(grey, white_low, top)
    big = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= min_area]
    return np.isin(labels, big)


def glint_hough(frame_bgr: np.ndarray, tape_full: np.ndarray, ld: LaneDetectionParams) -> dict[str, bool]:
    """The lane detector's chain on the frame with the tape painted over in tarp-dark: a lane found per ROI."""
    from deepnncar.lane_detection import LaneDetector

    painted = frame_bgr.copy()
    painted[tape_full] = (60, 50, 30)
    det = LaneDetector(ld).detect(painted)
    return {"left": bool(det.left_lane), "right": bool(det.right_lane)}


def measure(frame_bgr: np.ndarray, ld: LaneDetectionParams, min_area: int, tape_bare: np.ndarray | None) -> dict:
    """All shape figures of one frame; `tape_bare` (squashed, bool) = bright without glare, for the sim's check."""
    r0, r1 = ld.roi_rows
    grey = cc.squashed_grey(frame_bgr, ld)
    top = cc.squashed_row(cc.OVERLAY_ROWS, frame_bgr.shape[0], ld)
    tape = tape_mask(grey, ld.white_low, top, TAPE_AREA)
    bright = grey >= ld.white_low
    glint = (bright & ~tape)[r0 : r1 + 1]
    n, _, stats, _ = cv2.connectedComponentsWithStats(bright[top:].astype(np.uint8), connectivity=8)
    comps = [[int(x), int(y + top), int(w), int(h), int(a)] for x, y, w, h, a in stats[1:n] if a >= 10]
    out: dict[str, Any] = {
        "components_ge_10px_x_y_w_h_area": sorted(comps, key=lambda c: -c[4]),
        "glint_fraction_roi": float(glint.mean()),
        "squashed": {**summarise(component_shapes(glint, min_area)), "autocorrelation": autocorrelation(glint)},
    }
    if tape_bare is not None:
        g2 = (bright & ~tape_bare)[r0 : r1 + 1]
        out["squashed_bare_rule"] = {
            "glint_fraction_roi": float(g2.mean()),
            **summarise(component_shapes(g2, min_area)),
            "autocorrelation": autocorrelation(g2),
        }
    # full resolution: the camera rows the ROI rows are squashed from; tape = the squashed tape mask, upsampled
    h, w = frame_bgr.shape[:2]
    f0, f1 = math.floor(r0 * h / ld.frame_size[1]), math.ceil((r1 + 1) * h / ld.frame_size[1])
    grey_full = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    tape_full = cv2.resize(tape.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
    tape_full = cv2.dilate(tape_full.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    glint_full = ((grey_full >= ld.white_low) & ~tape_full)[f0:f1]
    scale = (w / ld.frame_size[0]) * (h / ld.frame_size[1])
    out["full"] = {
        "rows": [f0, f1 - 1],
        **summarise(component_shapes(glint_full, max(1, round(min_area * scale)))),
        "autocorrelation": autocorrelation(glint_full),
    }
    out["glint_alone_hough"] = glint_hough(frame_bgr, tape_full, ld)
    return out


def unclipped_glare(lit: Renderer, pose: cc.Pose, wheelbase_m: float, rows: tuple[int, int]) -> dict[str, Any]:
    """The glare before any clipping (grey levels, before the lamp colour) at the pose, in the camera rows `rows`:
    how far it over-exposes decides what clip_order after_blur changes (docs/simulator.md "Sixth pass")."""
    x, y, h = lit.track.pose_at(pose.s)
    x, y = x - pose.lateral_offset_m * math.sin(h), y + pose.lateral_offset_m * math.cos(h)
    c, s = math.cos(h), math.sin(h)
    p, g = lit.params, lit.geometry
    cam_x, cam_y = x - wheelbase_m / 2 * c + p.mount_forward_m * c, y - wheelbase_m / 2 * s + p.mount_forward_m * s
    inv = 1.0 / p.texture_m_per_px
    map_x = cv2.addWeighted(g.gx, c * inv, g.gy, -s * inv, (cam_x - lit.x0) * inv)
    map_y = cv2.addWeighted(g.gx, -s * inv, g.gy, -c * inv, (lit.y_top - cam_y) * inv)
    glare = lit._glare(map_x, map_y, cam_x, cam_y, c, s)
    if glare is None:
        return {"rows": list(rows), "max": 0.0}
    band = glare[rows[0] - g.row0 : rows[1] + 1 - g.row0]
    pct = np.percentile(band, [50, 90, 99, 99.9, 100])
    return {
        "rows": list(rows),
        "percentiles_50_90_99_99.9_100": [float(v) for v in pct],
        "share_over_255": float((band > 255).mean()),
    }


def mean_of(dicts: list[dict[str, Any]]) -> dict[str, Any]:
    """Element-wise mean of nested dicts of numbers (bools as shares, lists element-wise)."""
    first = dicts[0]
    out: dict[str, Any] = {}
    for k, v in first.items():
        vals = [d[k] for d in dicts]
        if isinstance(v, dict):
            out[k] = mean_of(vals)
        elif isinstance(v, list) and v and isinstance(v[0], list):
            out[k] = vals  # per seed
        elif isinstance(v, list):
            out[k] = [float(np.nanmean(col)) for col in zip(*vals, strict=True)]
        else:
            out[k] = float(np.nanmean([float(x) for x in vals]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reference", type=Path, default=project_root() / "data" / "real-car")
    ap.add_argument("--speeds", default="0,0.35", help="simulated frames' speeds (m/s); frame0 was taken driving")
    ap.add_argument("--seeds", default="0,1,2", help="noise seeds of the simulated frames")
    ap.add_argument("--min-area", type=int, default=2, help="smallest component counted (px of the 200x66 frame)")
    ap.add_argument("--set", action="append", default=[], help="config KEY=VALUE (e.g. sim.render.glint_streaks=...)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    try:
        speeds = [float(x) for x in args.speeds.split(",")]
        seeds = [int(x) for x in args.seeds.split(",")]
    except ValueError as e:
        ap.error(f"--speeds/--seeds: {e}")
    try:
        overrides = parse_set(args.set)
        cfg = load_config(overrides=overrides)
    except (UserError, ValueError) as e:
        ap.error(str(e))
    ld, rp = cfg.lane_detection, cfg.sim.render
    real = cv2.imread(str(args.reference / "frame0.png"), cv2.IMREAD_COLOR)
    if real is None:
        ap.error(f"{args.reference / 'frame0.png'}: missing or not an image")
    track = load_track(resolve_track(cc.DEFAULT_POSE.track))
    lit, bare = Renderer(track, rp), Renderer(track, rp.model_copy(update={"glare_gain": 0.0}))
    render = cc.pose_renderer(track, cc.DEFAULT_POSE, lit, bare, cfg.sim.vehicle.wheelbase_m)
    result: dict[str, Any] = {
        "pose": vars(cc.DEFAULT_POSE),
        "overrides": overrides,
        "min_area": args.min_area,
        "real_frame0": measure(real, ld, args.min_area, None),
        "sim": {},
    }
    r0, r1 = ld.roi_rows
    full_rows = result["real_frame0"]["full"]["rows"]
    result["sim_glare_unclipped"] = unclipped_glare(lit, cc.DEFAULT_POSE, cfg.sim.vehicle.wheelbase_m, full_rows)
    for speed in speeds:
        per_seed = []
        for seed in seeds:
            frame = render(True, speed, np.random.default_rng(seed))
            bare_frame = render(False, speed, np.random.default_rng(seed))
            tape_bare = cc.squashed_grey(bare_frame, ld) >= ld.white_low
            per_seed.append(measure(frame, ld, args.min_area, tape_bare))
        result["sim"][f"{speed:.2f}"] = mean_of(per_seed)
    text = json.dumps(result, indent=1)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    print(
        f"glints (>= {ld.white_low}, not tape) in ROI rows {r0}-{r1} of the 200x66 frame, "
        f"components >= {args.min_area} px"
    )
    print(
        f"{'':16s} {'frac':>7s} {'comps':>6s} {'elong':>6s} {'>=2':>5s} {'>=3':>5s} {'vert':>5s} {'ac_v':>5s} "
        f"{'ac_h':>5s} | full: {'elong':>6s} {'>=2':>5s} {'vert':>5s} {'ac_v':>5s} {'ac_h':>5s} | hough L/R"
    )
    print(table_row("real frame0", result["real_frame0"]))
    for speed, m in result["sim"].items():
        print(table_row(f"sim {speed} m/s", m))
    print("(elong: pixel-weighted median elongation; >=2, >=3: share of glint pixels in components that elongated;")
    print(" vert: elongated >= 2 within 30 deg of vertical; ac_v/ac_h: autocorrelation half-widths in px;")
    print(" hough: the detector's chain finds a lane in the left/right ROI from the glints alone)")


def table_row(name: str, m: dict[str, Any]) -> str:
    cols = [f"{name:16s} {m['glint_fraction_roi']:7.4f}"]
    for key in ("squashed", "full"):
        s, ac = m[key], m[key]["autocorrelation"]
        if key == "squashed":
            cols.append(f"{s['components']:6.1f}")
        cols.append(f"{s['elongation_median_px_weighted']:6.2f} {s['share_elongation_ge_2']:5.2f}")
        if key == "squashed":
            cols.append(f"{s['share_elongation_ge_3']:5.2f}")
        cols.append(f"{s['share_vertical_streaks']:5.2f}")
        cols.append(f"{ac['half_width_vertical']:5.2f} {ac['half_width_horizontal']:5.2f} |")
    hough = m["glint_alone_hough"]
    cols.append(f"{float(hough['left']):.2f}/{float(hough['right']):.2f}")
    return " ".join(cols)


if __name__ == "__main__":
    main()
