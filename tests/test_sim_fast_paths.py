"""The simulator's fast paths give the very same results as the plain computations they replace: the renderer's
frames (per-lamp glare, bumper mask) and the track's projection (docs/simulator.md "Lockstep speed": the lockstep
was made faster without changing a result)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from deepnncar.paths import tracks_dir
from deepnncar.sim.params import RenderParams
from deepnncar.sim.render import Renderer
from deepnncar.sim.track import Track, TrackPoint, load_track

FAST = {"texture_m_per_px": 0.01, "floor_margin_m": 1.0}  # coarser texture: quicker to build


def reference_glare(
    r: Renderer, frame: np.ndarray, map_x: np.ndarray, map_y: np.ndarray, cam: tuple[float, float, float, float]
) -> None:
    """The glare as first written: one lamp at a time, every step its own OpenCV call."""
    cam_x, cam_y, c, s = cam
    p, g = r.params, r.geometry
    rows = frame.shape[0] - g.row0
    mx, my = np.ascontiguousarray(map_x[::2, ::2]), np.ascontiguousarray(map_y[::2, ::2])
    size = (mx.shape[1], mx.shape[0])
    slope = cv2.remap(r.slope, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    sx = c * slope[..., 0] + s * slope[..., 1]
    sy = c * slope[..., 1] - s * slope[..., 0]
    inv_n = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
    total = np.zeros(size[::-1], np.float32)
    for lx_w, ly_w, lz in r.lights.tolist():
        dx, dy = lx_w - cam_x, ly_w - cam_y
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        ux, uy = lx - g.low_gx, ly - g.low_gy
        inv = 1.0 / np.sqrt(ux * ux + uy * uy + np.float32(lz * lz))
        half = cv2.merge([g.low_v[0] + ux * inv, g.low_v[1] + uy * inv, g.low_v[2] + np.float32(lz) * inv])
        half /= np.sqrt((half * half).sum(axis=-1, keepdims=True))
        up = cv2.resize(half, size, interpolation=cv2.INTER_LINEAR)
        cos_h = cv2.multiply(
            cv2.subtract(up[..., 2], cv2.add(cv2.multiply(up[..., 0], sx), cv2.multiply(up[..., 1], sy))), inv_n
        )
        weight = 9.0 / (lx * lx + ly * ly + (p.mount_height_m + lz) ** 2)
        cv2.scaleAdd(cv2.pow(cv2.max(cos_h, 0.0), p.glare_shininess), weight, total, dst=total)
    gloss = cv2.remap(r.gloss, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.3)
    glare = cv2.multiply(total, gloss, scale=255.0 * 1.6 * r.glare_gain)
    glare = cv2.resize(glare, (p.width, rows), interpolation=cv2.INTER_LINEAR)
    glare8 = cv2.merge([cv2.convertScaleAbs(glare, alpha=float(k)) for k in r.lamp_bgr])
    cv2.add(frame[g.row0 :], glare8, dst=frame[g.row0 :])


def texture_maps(r: Renderer, x: float, y: float, heading: float) -> tuple[np.ndarray, np.ndarray, tuple[float, ...]]:
    p, g = r.params, r.geometry
    c, s = math.cos(heading), math.sin(heading)
    cam_x, cam_y = x + p.mount_forward_m * c, y + p.mount_forward_m * s
    inv = 1.0 / p.texture_m_per_px
    map_x = cv2.addWeighted(g.gx, c * inv, g.gy, -s * inv, (cam_x - r.x0) * inv)
    map_y = cv2.addWeighted(g.gx, -s * inv, g.gy, -c * inv, (r.y_top - cam_y) * inv)
    return map_x, map_y, (cam_x, cam_y, c, s)


@pytest.mark.parametrize(
    "overrides",
    [{}, {"width": 203, "height": 147, "glare_downsample": 3, "glare_shininess": 61.3, "glare_gain": 2.5}],
    ids=["default", "odd-size-fractional-lobe"],
)
def test_batched_glare_equals_the_per_lamp_computation(overrides: dict[str, object]) -> None:
    track = load_track(tracks_dir() / "track1.yaml")
    r = Renderer(track, RenderParams(**FAST, **overrides))  # type: ignore[arg-type]
    base = np.random.default_rng(3).integers(0, 200, (r.params.height, r.params.width, 3), dtype=np.uint8)
    lit = 0
    for s_m in np.linspace(0.0, track.length_m, 7, endpoint=False):
        x, y, heading = track.pose_at(float(s_m))
        map_x, map_y, cam = texture_maps(r, x, y, heading + 0.2)
        fast, ref = base.copy(), base.copy()
        r._add_glare(fast, map_x, map_y, *cam)
        reference_glare(r, ref, map_x, map_y, cam)
        assert np.array_equal(fast, ref)
        lit += int(np.count_nonzero(fast != base))
    assert lit > 0  # the glare did show: the comparison compared something


def test_bumper_pixels_are_the_bumper_mask() -> None:
    g = Renderer(load_track(tracks_dir() / "track1.yaml"), RenderParams(**FAST)).geometry
    assert g.bumper is not None and g.bumper_px is not None
    drawn = np.zeros_like(g.bumper)
    drawn[g.bumper_px] = True
    assert np.array_equal(drawn, g.bumper)


def reference_project(track: Track, x: float, y: float, s_hint: float) -> TrackPoint:
    """project() as first written: the window around the hint by index arithmetic, then the table's arrays."""
    n = len(track._s)
    w = int(0.6 / track._ds) + 1
    idx = (track._nearest_index(s_hint) + np.arange(-w, w + 1)) % n
    d2 = (track._x[idx] - x) ** 2 + (track._y[idx] - y) ** 2
    i = int(idx[int(np.argmin(d2))])
    best: tuple[float, float] | None = None
    for a in ((i - 1) % n, i):
        b = (a + 1) % n
        ax, ay = track._x[a], track._y[a]
        ex, ey = track._x[b] - ax, track._y[b] - ay
        t = min(1.0, max(0.0, ((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey)))
        d2_a = (x - (ax + t * ex)) ** 2 + (y - (ay + t * ey)) ** 2
        if best is None or d2_a < best[0]:
            best = (d2_a, float(track._s[a] + t * track._ds))
    assert best is not None
    s = best[1] % track.length_m
    i0 = int(s / track._ds) % n
    f = s / track._ds - int(s / track._ds)
    j = (i0 + 1) % n
    cx = float(track._x[i0] + f * (track._x[j] - track._x[i0]))
    cy = float(track._y[i0] + f * (track._y[j] - track._y[i0]))
    dh = (track._heading[j] - track._heading[i0] + math.pi) % (2 * math.pi) - math.pi
    heading = (float(track._heading[i0] + f * dh) + math.pi) % (2 * math.pi) - math.pi
    lateral = -math.sin(heading) * (x - cx) + math.cos(heading) * (y - cy)
    kappa = float(track._kappa[i0] + f * (track._kappa[j] - track._kappa[i0]))
    return TrackPoint(s, lateral, heading, kappa)


def test_projection_with_a_hint_equals_the_array_computation() -> None:
    track = load_track(tracks_dir() / "track3.yaml")
    rng = np.random.default_rng(5)
    # everywhere along the track, and bunched at the start line, where the search window wraps around the table
    arcs = np.concatenate([rng.uniform(0.0, track.length_m, 300), rng.uniform(-0.8, 0.8, 100) % track.length_m])
    for s in arcs.tolist():
        x, y, heading = track.pose_at(s)
        off = float(rng.uniform(-0.4, 0.4))
        px, py = x - off * math.sin(heading), y + off * math.cos(heading)
        hint = (s + float(rng.normal(0.0, 0.05))) % track.length_m
        assert track.project(px, py, s_hint=hint) == reference_project(track, px, py, hint)
