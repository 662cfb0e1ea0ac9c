"""Measure the real track 1 from the authors' photo of the three tracks and write it as an octagon track file.

The photo (data/real-car/tracks.png, left panel) is taken obliquely. The tarp's own corners are outside the frame, so
the homography maps the four long sides of the outer tape (their inner edges, extended) to a rectangle parallel to the
10' x 12' tarp, with the outer tape's outer edge at the tarp's edge ("the track fills the tarp"; --margin moves it
in). The points are tape edges read off a 3x zoom of the panel with a 20-px grid (original pixel coordinates); the
inner tape's outer edge is its measured inner edge moved out by the 5 cm tape width. The rectified inner loop's sides
come out parallel to the outer ones within 2 deg (a check of the rectangle assumption).

The written centerline is the idealised octagon midway between the tapes (mean lane width, mean chamfer), with each
45-deg kink rounded by an arc of radius --radius (the circle tangent to a long side and the chamfer's middle is
chamfer / (2 tan 22.5 deg)); it is sampled every 0.25 m, through which the simulator's spline passes
(see deepnncar/sim/track.py).

Usage: python scripts/measure_track1_photo.py [--margin 0] [--radius 0.85] [--out configs/tracks/track1.yaml]
       [--json docs/fit/diagnosis/track1-octagon-measure.json]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np

TARP_M = (3.05, 3.66)  # 10' x 12'
TAPE_M = 0.05
PANEL_PX = 285  # the left panel (track 1) of the three-photo strip
# inner edge of the outer tape: two points on each long side (px)
OUTER_SIDES = {
    "top": [(117, 4), (200, 13)],
    "right": [(255, 42), (277, 208)],
    "bottom": [(13, 238), (203, 270)],
    "left": [(60, 21), (2, 113)],
}
# inner edge of the outer tape at the ends of its chamfers (px); the bottom-left one is cut by the frame
OUTER_CHAMFERS = {"TL": [(60, 21), (117, 4)], "TR": [(200, 13), (255, 42)], "BR": [(277, 208), (203, 270)]}
# inner edge of the inner tape, its eight vertices in travel order from the top-left (px)
INNER = [(108, 35), (140, 29), (198, 37), (210, 60), (210, 173), (165, 193), (78, 182), (60, 152)]


def _meet(a: list[tuple[int, int]], b: list[tuple[int, int]]) -> np.ndarray:
    la, lb = (np.cross([*a[0], 1.0], [*a[1], 1.0]), np.cross([*b[0], 1.0], [*b[1], 1.0]))
    h = np.cross(la, lb)
    return h[:2] / h[2]


def homography(margin: float) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    s = OUTER_SIDES
    src = np.array([_meet(s["top"], s["left"]), _meet(s["top"], s["right"]), _meet(s["bottom"], s["right"]),
                    _meet(s["bottom"], s["left"])], np.float32)  # fmt: skip
    x0, y0 = margin + TAPE_M, margin + TAPE_M
    x1, y1 = TARP_M[0] - x0, TARP_M[1] - y0
    dst = np.array([(x0, y1), (x1, y1), (x1, y0), (x0, y0)], np.float32)  # the photo's top is the tarp's far (+y) side
    return cv2.getPerspectiveTransform(src, dst), (x0, x1, y0, y1)


def _warp(h: np.ndarray, pts: list[tuple[int, int]]) -> np.ndarray:
    return cv2.perspectiveTransform(np.array(pts, np.float32).reshape(-1, 1, 2), h).reshape(-1, 2).astype(float)


def measure(margin: float) -> dict[str, object]:
    h, (x0, x1, y0, y1) = homography(margin)
    inner = _warp(h, INNER)
    sides = np.roll(inner, -1, axis=0) - inner
    lengths = np.hypot(sides[:, 0], sides[:, 1])
    headings = np.degrees(np.arctan2(sides[:, 1], sides[:, 0]))
    lanes = {  # inner edge of the outer tape to the outer edge of the inner tape
        "left": float(inner[[0, 7], 0].min() - TAPE_M - x0),
        "right": float(x1 - inner[[3, 4], 0].max() - TAPE_M),
        "top": float(y1 - inner[[0, 1, 2], 1].max() - TAPE_M),
        "bottom": float(inner[[5, 6], 1].min() - TAPE_M - y0),
    }
    outer_chamfers = {k: float(np.hypot(*np.diff(_warp(h, v), axis=0)[0])) for k, v in OUTER_CHAMFERS.items()}
    return {
        "homography_px_to_m": h.tolist(),
        "outer_inner_edge_rect_m": [x0, x1, y0, y1],
        "inner_inner_edge_m": inner.round(3).tolist(),
        "inner_side_lengths_m": lengths.round(3).tolist(),
        "inner_side_headings_deg": headings.round(1).tolist(),
        "inner_chamfers_m": lengths[[0, 2, 4, 6]].round(3).tolist(),
        "outer_chamfers_m": {k: round(v, 3) for k, v in outer_chamfers.items()},
        "lane_widths_m": {k: round(v, 3) for k, v in lanes.items()},
    }


def octagon(width: float, height: float, leg: float, radius: float, origin: tuple[float, float]) -> np.ndarray:
    """Centerline, clockwise from the middle of the bottom side: straights and 45-deg arcs, sampled every 1 cm."""
    sides = [width - 2 * leg, leg * math.sqrt(2), height - 2 * leg, leg * math.sqrt(2)] * 2
    t = radius * math.tan(math.radians(22.5))  # an arc of 45 deg takes t off each neighbouring straight
    x, y, heading = origin[0] + width / 2.0, origin[1], math.pi  # bottom middle, heading -x (clockwise)
    pts = []
    ds = 0.01
    for k, side in enumerate(sides):
        run = side - 2 * t if k else side / 2.0 - t  # the first straight starts at its middle
        for _ in range(max(0, round(run / ds))):
            pts.append((x, y))
            x, y = x + ds * math.cos(heading), y + ds * math.sin(heading)
        arc = math.radians(45.0)
        n = round(arc * radius / ds)
        for _ in range(n):
            pts.append((x, y))
            heading -= arc / n  # right-hand turn
            x, y = x + radius * arc / n * math.cos(heading), y + radius * arc / n * math.sin(heading)
    run = sides[0] / 2.0 - t
    for _ in range(round(run / ds)):
        pts.append((x, y))
        x, y = x + ds * math.cos(heading), y + ds * math.sin(heading)
    return np.array(pts)


def resample(pts: np.ndarray, step: float) -> np.ndarray:
    seg = np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = round(s[-1] / step)
    targets = np.arange(n) * s[-1] / n
    closed = np.vstack([pts, pts[:1]])
    return np.column_stack([np.interp(targets, s, closed[:, 0]), np.interp(targets, s, closed[:, 1])])


def write_rectified(path: Path, margin: float, centerline: np.ndarray, lane: float, px_per_m: float = 150.0) -> None:
    """The photo's panel seen from above (1 m = px_per_m px, y up), the written centreline and lane edges in red."""
    h, _ = homography(margin)
    flip = np.array([[px_per_m, 0, 0], [0, -px_per_m, TARP_M[1] * px_per_m], [0, 0, 1]])
    size = (round(TARP_M[0] * px_per_m), round(TARP_M[1] * px_per_m))
    panel = cv2.imread(str(Path(__file__).resolve().parents[1] / "data/real-car/tracks.png"))[:, :PANEL_PX]
    top = cv2.warpPerspective(panel, flip @ h, size)
    normal = np.roll(centerline, -1, axis=0) - np.roll(centerline, 1, axis=0)
    normal = np.column_stack([-normal[:, 1], normal[:, 0]]) / np.hypot(normal[:, 0], normal[:, 1])[:, None]
    for off in (0.0, lane / 2.0, -lane / 2.0):
        line = (centerline + off * normal) @ flip[:2, :2].T + flip[:2, 2]
        cv2.polylines(top, [np.round(line).astype(np.int32).reshape(-1, 1, 2)], True, (0, 0, 255), 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), top)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--margin", type=float, default=0.0, help="tarp edge to the outer tape's outer edge, m")
    p.add_argument("--radius", type=float, default=0.85, help="arc radius at each 45-deg kink of the centerline, m")
    p.add_argument("--lane", type=float, help="lane width to write instead of the measured mean (a what-if), m")
    p.add_argument("--name", default="track1")
    p.add_argument("--out", type=Path, default=Path("configs/tracks/track1.yaml"))
    p.add_argument("--rectified", type=Path, help="also write the panel warped to the tarp, centreline drawn (PNG)")
    p.add_argument("--json", type=Path, default=Path("docs/fit/diagnosis/track1-octagon-measure.json"))
    a = p.parse_args()
    m = measure(a.margin)
    lane = a.lane or round(float(np.mean(list(m["lane_widths_m"].values()))), 2)
    chamfer_outer = float(np.mean(list(m["outer_chamfers_m"].values())))  # inner edge of the outer tape
    chamfer_inner = float(np.mean(m["inner_chamfers_m"])) + 2 * TAPE_M * math.tan(math.radians(22.5))  # outer edge
    chamfer = (chamfer_outer + chamfer_inner) / 2.0
    leg = chamfer / math.sqrt(2)
    inset = a.margin + TAPE_M + lane / 2.0 + 0.02  # 2 cm to spare: the tarp is not perfectly flat either
    width, height = TARP_M[0] - 2 * inset, TARP_M[1] - 2 * inset
    if 2 * a.radius * math.tan(math.radians(22.5)) > chamfer:
        p.error(f"--radius {a.radius}: the two arcs do not fit on a {chamfer:.2f} m chamfer")  # exit code 2
    pts = resample(octagon(width, height, leg, a.radius, (inset, inset)), 0.25)
    m["centerline"] = {
        "lane_width_m": lane,
        "rect_m": [inset, inset + width, inset, inset + height],
        "chamfer_m": round(chamfer, 3),
        "long_straights_m": [
            round(width - 2 * leg - 2 * a.radius * math.tan(math.radians(22.5)), 3),
            round(height - 2 * leg - 2 * a.radius * math.tan(math.radians(22.5)), 3),
        ],
        "chamfer_straight_m": round(chamfer - 2 * a.radius * math.tan(math.radians(22.5)), 3),
        "kink_radius_m": a.radius,
        "kink_cut_m": round(a.radius * (1 / math.cos(math.radians(22.5)) - 1), 3),
        "length_m": round(float(len(pts) * 0.25), 2),
    }
    if a.rectified:
        write_rectified(a.rectified, a.margin, pts, lane)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(m, indent=2) + "\n")
    c = m["centerline"]
    head = [
        "# Track 1 as measured on the real DeepNNCar (scope-lab-vu/deep-nn-car): photo data/real-car/tracks.png,",
        "# left panel, rectified by scripts/measure_track1_photo.py",
        "# (measurements: docs/fit/diagnosis/track1-octagon-measure.json).",
        f"# An octagon: a {c['rect_m'][1] - c['rect_m'][0]:.2f} x {c['rect_m'][3] - c['rect_m'][2]:.2f} m rectangle"
        f" (centerline) with 45-deg chamfers of {c['chamfer_m']:.2f} m, driven clockwise;",
        f"# each kink rounded by an arc of R {a.radius} m (cuts {c['kink_cut_m'] * 100:.0f} cm inside the kink);"
        f" long straights {c['long_straights_m'][0]:.2f} and {c['long_straights_m'][1]:.2f} m.",
        "# Sampled every 0.25 m; the simulator's periodic spline passes through these points.",
        f"name: {a.name}",
        f"lane_width: {lane:.2f}      # m, between the inner edges of the two tape lines (photo: "
        + ", ".join(f"{k} {v:.2f}" for k, v in m["lane_widths_m"].items())
        + ")",
        f"line_width: {TAPE_M}      # m, width of each white tape line",
        f"tarp: [{TARP_M[0]}, {TARP_M[1]}]    # m, the 10' x 12' blue tarp (x right, y up)",
        "start: 0              # laps start at centerline[0] (middle of the bottom side); the car faces centerline[1]",
        "centerline:",
    ]
    a.out.write_text("\n".join(head + [f"  - [{x:.3f}, {y:.3f}]" for x, y in pts]) + "\n")
    print(json.dumps({k: v for k, v in m.items() if k != "homography_px_to_m"}, indent=1))


if __name__ == "__main__":
    main()
