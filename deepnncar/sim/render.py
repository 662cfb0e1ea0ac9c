"""The car's webcam: a fisheye lens looking steeply down at a top-down texture of the tarp.

Built once per track: the texture (blue tarp, white tape of the track's widths, floor around the tarp, wrinkles as
low-frequency shading and fold creases, uneven light from the ceiling lamps, and the slopes of the tarp's small
crinkles) and, per camera pixel, the floor point it sees in the car frame (deepnncar.sim.camera: OpenCV's fisheye
model). Per frame: transform those floor points by the car's pose into texture coordinates and `cv2.remap`; add the
lamps' specular glare, per pixel from the crinkles' normals, so it breaks into many small glints that move with the
car; blur with speed and yaw rate; draw the car's bumper; darken by the lens's vignetting and scale by the exposure;
add sensor noise from a precomputed bank.

Mount and lens (defaults in RenderParams; docs/simulator.md, "The camera", says how each was read off the real car's
frame): 0.22 m above the floor on the mast at the front, pitched 52 degrees down, a 120-degree equidistant fisheye.
Not tuned to any controller's results.
"""

from __future__ import annotations

import hashlib
import json
import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from deepnncar.atomic import atomic_path
from deepnncar.paths import cache_dir
from deepnncar.sim.camera import camera_to_car, floor_points, focal_px, pixel_rays
from deepnncar.sim.params import TEXTURE_FIELDS, RenderParams
from deepnncar.sim.track import Track


@dataclass(frozen=True)
class _Geometry:
    """Per-pixel floor points (car frame, relative to the lens's foot) for the rows that see the floor."""

    row0: int  # first image row drawn from the floor; rows above show the wall
    bands: tuple[tuple[int, int, int], ...]  # (first row, end row, mip level), rows relative to row0
    gx: np.ndarray  # (rows, width) float32, m forward
    gy: np.ndarray  # (rows, width) float32, m left
    low_gx: np.ndarray  # coarse grid for glare
    low_gy: np.ndarray
    low_v: np.ndarray  # (3, rows, cols) unit vectors from the coarse floor points to the camera
    fx: float  # px per radian near the optical axis
    blur_px_per_m: np.ndarray  # (height,) image motion (px) per metre of forward travel, row by row
    shade: np.ndarray | None  # (height, width, 1) float32: exposure x vignetting
    bumper: np.ndarray | None  # (height, width) bool: pixels that see the car's bumper
    bumper_px: tuple[np.ndarray, np.ndarray] | None  # the same pixels' (rows, columns): indexing by them is faster


TEXTURE_VERSION = 2  # bump when _build_texture changes what it draws


class Renderer:
    """Draws camera frames of one track. Build once (about a second); `render` is the per-frame call."""

    def __init__(self, track: Track, params: RenderParams) -> None:
        self.track = track
        self.params = params
        look = track.look
        self.lights = np.array(look.lights if look.lights is not None else params.lights, dtype=float).reshape(-1, 3)
        self.glare_gain = look.glare_gain if look.glare_gain is not None else params.glare_gain
        wrinkle = look.wrinkle_strength if look.wrinkle_strength is not None else params.wrinkle_strength
        seed = look.wrinkle_seed if look.wrinkle_seed is not None else zlib.crc32(track.name.encode())
        self.geometry = _camera_geometry(params)
        self.texture, self.gloss, self.slope = cached_texture(track, params, self.lights, wrinkle, seed)
        # mip levels against aliasing of far tape (remap samples a single texel neighbourhood)
        self.mips = [self.texture]
        for _ in range(max(level for _, _, level in self.geometry.bands)):
            self.mips.append(cv2.pyrDown(self.mips[-1]))
        self.x0 = -params.floor_margin_m  # texture column 0 <-> tarp x = x0
        self.y_top = track.tarp[1] + params.floor_margin_m  # texture row 0 <-> tarp y = y_top
        self.floor_bgr = tuple(float(c) for c in self.texture[0, 0])
        self.wall = _build_wall(self.geometry, np.random.default_rng(seed + 1))
        self.noise_pos, self.noise_neg = _noise_bank(params, np.random.default_rng(seed + 2))
        self.lamp_bgr = np.array(params.lamp_bgr, np.float32)
        self.bumper_bgr = np.array(params.bumper_bgr, np.uint8)

    def render(
        self, x_rear: float, y_rear: float, heading: float, speed_mps: float, yaw_rate: float, rng: np.random.Generator
    ) -> np.ndarray:
        """BGR uint8 (height, width, 3) frame for the car's rear-axle pose (tarp coordinates) and motion."""
        p, g = self.params, self.geometry
        c, s = math.cos(heading), math.sin(heading)
        cam_x = x_rear + p.mount_forward_m * c
        cam_y = y_rear + p.mount_forward_m * s
        inv = 1.0 / p.texture_m_per_px
        map_x = cv2.addWeighted(g.gx, c * inv, g.gy, -s * inv, (cam_x - self.x0) * inv)
        map_y = cv2.addWeighted(g.gx, -s * inv, g.gy, -c * inv, (self.y_top - cam_y) * inv)
        frame: np.ndarray = np.empty((p.height, p.width, 3), np.uint8)
        for r0, r1, level in g.bands:
            dst = frame[g.row0 + r0 : g.row0 + r1]
            if level == 0:
                cv2.remap(
                    self.texture,
                    map_x[r0:r1],
                    map_y[r0:r1],
                    cv2.INTER_LINEAR,
                    dst=dst,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=self.floor_bgr,
                )
            else:
                k = 1.0 / (1 << level)  # texel centres: coarse = (fine + 0.5) * k - 0.5
                mx = cv2.addWeighted(map_x[r0:r1], k, map_x[r0:r1], 0.0, 0.5 * k - 0.5)
                my = cv2.addWeighted(map_y[r0:r1], k, map_y[r0:r1], 0.0, 0.5 * k - 0.5)
                cv2.remap(
                    self.mips[level],
                    mx,
                    my,
                    cv2.INTER_LINEAR,
                    dst=dst,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=self.floor_bgr,
                )
        self._draw_wall(frame, heading)
        kx = 1 + round(abs(yaw_rate) * p.exposure_s * g.fx)
        ky_rows = 1 + np.rint(abs(speed_mps) * p.exposure_s * g.blur_px_per_m).astype(int)
        if p.clip_order == "after_blur" and (kx > 1 or ky_rows.max() > 1):  # no smear: the order does not matter
            glare = self._glare(map_x, map_y, cam_x, cam_y, c, s)
            frame = _expose_then_clip(frame, g.row0, glare, self.lamp_bgr, kx, ky_rows)
        else:
            self._add_glare(frame, map_x, map_y, cam_x, cam_y, c, s)
            frame = _motion_blur(frame, kx, ky_rows)
        if g.bumper_px is not None:  # rides with the camera: never motion-blurred
            frame[g.bumper_px] = self.bumper_bgr
        frame = cv2.multiply(frame, g.shade, dtype=cv2.CV_8U) if g.shade is not None else frame
        if p.noise_sigma > 0:
            oy = int(rng.integers(0, self.noise_pos.shape[0] - p.height + 1))
            ox = int(rng.integers(0, self.noise_pos.shape[1] - p.width + 1))
            cv2.add(frame, self.noise_pos[oy : oy + p.height, ox : ox + p.width], dst=frame)
            cv2.subtract(frame, self.noise_neg[oy : oy + p.height, ox : ox + p.width], dst=frame)
        if p.sharpen_amount > 0:  # the webcam's processing sharpens its output: frame + a (frame - blurred)
            soft = cv2.GaussianBlur(frame, (0, 0), 1.0)
            frame = cv2.addWeighted(frame, 1.0 + p.sharpen_amount, soft, -p.sharpen_amount, 0.0)
        return frame

    def _draw_wall(self, frame: np.ndarray, heading: float) -> None:
        row0 = self.geometry.row0
        if row0 == 0:
            return
        width = self.params.width
        pano_w = self.wall.shape[1]
        start = round(width / 2 + heading * self.geometry.fx)
        cols = (start - np.arange(width)) % pano_w
        frame[:row0] = self.wall[:, cols]

    def _add_glare(
        self, frame: np.ndarray, map_x: np.ndarray, map_y: np.ndarray, cam_x: float, cam_y: float, c: float, s: float
    ) -> None:
        """The glints added to the 8-bit frame in the lamps' colour, each channel rounded and clipped at 255 (clip
        order "before_blur")."""
        glare = self._glare(map_x, map_y, cam_x, cam_y, c, s)
        if glare is None:
            return
        row0 = self.geometry.row0
        glare8 = cv2.merge([cv2.convertScaleAbs(glare, alpha=float(k)) for k in self.lamp_bgr])  # rounds, saturates
        cv2.add(frame[row0:], glare8, dst=frame[row0:])

    def _glare(
        self, map_x: np.ndarray, map_y: np.ndarray, cam_x: float, cam_y: float, c: float, s: float
    ) -> np.ndarray | None:
        """Specular glints of the lamps, float32 (floor rows, width) in grey levels before the lamp colour, not
        clipped: per pixel, the half vector between lamp and camera (from the coarse grid) against the crinkled
        tarp's normal, through a Phong lobe, times the gloss. A flat tarp gives one highlight at each lamp's mirror
        point; the crinkles scatter it into many small glints. None when there is no glare."""
        p, g = self.params, self.geometry
        if self.glare_gain <= 0 or len(self.lights) == 0:
            return None
        rows = p.height - g.row0
        # the glints are evaluated on every second pixel and row, then upsampled: a glint spans several pixels, and
        # the lane detector sees the frame squashed to 200x66 anyway
        mx, my = np.ascontiguousarray(map_x[::2, ::2]), np.ascontiguousarray(map_y[::2, ::2])
        size = (mx.shape[1], mx.shape[0])
        slope = cv2.remap(self.slope, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        sx_w, sy_w = slope[..., 0], slope[..., 1]
        # world slopes -> car frame; the normal is (-sx, -sy, 1) / |.|
        sx = c * sx_w + s * sy_w
        sy = c * sy_w - s * sx_w
        inv_n = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
        lamps, weights = self._lamps_in_car_frame(cam_x, cam_y, c, s)
        half = _half_vectors(g, lamps)
        # upsampled plane by plane (OpenCV gives each plane the same values as a 3-channel resize, but a resize of
        # many channels at once rounds differently); planes keep the products below on contiguous memory
        up = np.empty((3, len(lamps), size[1], size[0]), np.float32)
        for coarse, fine in zip(half.reshape(-1, *half.shape[2:]), up.reshape(-1, size[1], size[0]), strict=True):
            cv2.resize(coarse, size, dst=fine, interpolation=cv2.INTER_LINEAR)
        # cos_h = up_z - (up_x sx + up_y sy), times 1/|n|: in place, in that order of operations
        cos_h, along_y = up[0], up[1]
        cos_h *= sx
        along_y *= sy
        cos_h += along_y
        np.subtract(up[2], cos_h, out=cos_h)
        cos_h *= inv_n
        cos_h = cv2.max(cos_h.reshape(-1, size[0]), 0.0).reshape(cos_h.shape)  # a third of numpy's NaN-aware maximum
        total = np.zeros(size[::-1], np.float32)
        for lamp_cos, weight in zip(cos_h, weights, strict=True):
            # lamp by lamp, each on a frame-sized array, in this order: OpenCV's vector paths (pow with a fractional
            # exponent, scaleAdd's fused multiply-add) round differently from its scalar tail, so the array's shape
            # and the order of the lamps are part of the result
            cv2.scaleAdd(cv2.pow(lamp_cos, p.glare_shininess), weight, total, dst=total)
        gloss = cv2.remap(self.gloss, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.3)
        glare = cv2.multiply(total, gloss, scale=255.0 * 1.6 * self.glare_gain)
        return cv2.resize(glare, (p.width, rows), interpolation=cv2.INTER_LINEAR)

    def _lamps_in_car_frame(self, cam_x: float, cam_y: float, c: float, s: float) -> tuple[np.ndarray, list[float]]:
        """Each lamp relative to the lens's foot in the car frame, as float32 (lamps, 4): x, y, z and z squared (in
        double, then rounded: as the per-lamp code did), and its brightness weight, falling with the lamp's distance
        along the reflected path (inverse square, 3 m reference)."""
        h = self.params.mount_height_m
        lamps: list[tuple[float, float, float, float]] = []
        weights: list[float] = []
        for lx_w, ly_w, lz in self.lights.tolist():  # Python floats: numpy scalars would promote to float64
            dx, dy = lx_w - cam_x, ly_w - cam_y
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            lamps.append((lx, ly, lz, lz * lz))
            weights.append(9.0 / (lx * lx + ly * ly + (h + lz) ** 2))
        return np.array(lamps, np.float32), weights


def _half_vectors(g: _Geometry, lamps: np.ndarray) -> np.ndarray:
    """Unit half vectors between each lamp and the camera on the coarse grid, as planes (3, lamps, rows, cols)
    float32. All lamps in one array, in place where it can be: the grid is small, so per-lamp numpy calls and
    temporaries would cost more than their arithmetic. The operations and their order are the per-lamp formula's:
    u = lamp - floor point, h = v + u / |u|, h / |h|."""
    lx, ly, lz, lz2 = (lamps[:, k, None, None] for k in range(4))
    ux, uy = lx - g.low_gx, ly - g.low_gy
    inv = ux * ux
    inv += uy * uy
    inv += lz2
    np.sqrt(inv, out=inv)
    np.divide(np.float32(1.0), inv, out=inv)
    half = np.empty((3, *ux.shape), np.float32)
    for k, u in enumerate((ux, uy, lz)):
        np.multiply(u, inv, out=half[k])
        half[k] += g.low_v[k]
    norm = half[0] * half[0]
    norm += half[1] * half[1]
    norm += half[2] * half[2]
    np.sqrt(norm, out=norm)
    half /= norm
    return half


def _camera_geometry(p: RenderParams) -> _Geometry:
    fx = focal_px(p)
    vv = np.arange(p.height) + 0.5
    gx_col, _, sees_col = floor_points(p, np.full(p.height, p.width / 2.0), vv)
    floor_rows = np.flatnonzero(sees_col)
    row0 = int(floor_rows[0]) if len(floor_rows) else p.height
    uu, vg = np.meshgrid(np.arange(p.width) + 0.5, np.arange(row0, p.height) + 0.5)
    gx, gy, _ = floor_points(p, uu, vg)
    h = p.mount_height_m
    ds = p.glare_downsample
    lu, lv = np.meshgrid(np.arange(0, p.width, ds) + ds / 2, np.arange(row0, p.height, ds) + ds / 2)
    lgx, lgy, _ = floor_points(p, lu, lv)
    lgx, lgy = lgx.astype(np.float32), lgy.astype(np.float32)
    vec = np.stack([-lgx, -lgy, np.full_like(lgx, h)])
    vec /= np.linalg.norm(vec, axis=0, keepdims=True)
    # texels per pixel along the row (the larger of the row step and the column step) picks the mip level
    step_v = np.abs(np.diff(gx[:, p.width // 2], append=gx[-1, p.width // 2]))
    step_u = np.abs(gy[:, p.width // 2] - gy[:, p.width // 2 + 1])
    foot = np.maximum(step_v, step_u) / p.texture_m_per_px
    levels = np.clip(np.floor(np.log2(np.maximum(foot, 1e-6))), 0, 3).astype(int)
    levels[-1] = levels[-2] if len(levels) > 1 else levels[-1]
    bands: list[tuple[int, int, int]] = []
    for i, lv in enumerate(levels):
        if bands and bands[-1][2] == lv:
            bands[-1] = (bands[-1][0], i + 1, int(lv))
        else:
            bands.append((i, i + 1, int(lv)))
    # image motion per metre of forward travel, row by row (centre column): the near floor streaks, the far one less
    step = np.abs(np.diff(gx_col, append=gx_col[-1] + (gx_col[-1] - gx_col[-2])))
    blur = np.where(sees_col, 1.0 / np.maximum(step, 1e-6), 0.0)
    blur[:row0] = blur[row0] if row0 < p.height else 0.0  # the wall: as the farthest floor row
    bumper = _bumper_mask(p)
    return _Geometry(
        row0,
        tuple(bands),
        gx.astype(np.float32),
        gy.astype(np.float32),
        lgx,
        lgy,
        vec,
        fx,
        blur,
        _shade_map(p),
        bumper,
        None if bumper is None else _pixels(bumper),
    )


def _pixels(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, columns) of a 2-D mask's set pixels."""
    rows, cols = np.nonzero(mask)
    return rows, cols


def _expose_then_clip(
    frame: np.ndarray, row0: int, glare: np.ndarray | None, lamp_bgr: np.ndarray, kx: int, ky_rows: np.ndarray
) -> np.ndarray:
    """The sensor's order (clip_order "after_blur"): the light, glare included and unclipped, is integrated over
    the exposure (the motion blur), then converted to 8 bits once, rounding and saturating at 255. A glint brighter
    than full scale therefore stays saturated along as much of its smear as its energy covers: a streak along the
    image motion, where clipping first would spread 255 and dim it. Without a smear the order does not matter, and
    Renderer.render then takes the clip-first path (it rounds each channel's glare on its own)."""
    light = frame.astype(np.float32)
    if glare is not None:
        light[row0:] += cv2.merge([glare * float(k) for k in lamp_bgr])
    return cv2.convertScaleAbs(_motion_blur(light, kx, ky_rows))


def _motion_blur(frame: np.ndarray, kx: int, ky_rows: np.ndarray) -> np.ndarray:
    """Box blur over the exposure: kx px along the rows (yaw), and per row ky_rows[r] px down the columns (forward
    travel moves near floor points faster across the image than far ones). Rows with the same ky share one blur."""
    if kx <= 1 and ky_rows.max() <= 1:
        return frame
    out = np.empty_like(frame)
    height = frame.shape[0]
    edges = np.flatnonzero(np.diff(ky_rows)) + 1
    for r0, r1 in zip(np.r_[0, edges], np.r_[edges, height], strict=True):
        ky = int(ky_rows[r0])
        a, b = max(0, r0 - ky), min(height, r1 + ky)  # the kernel's reach beyond the band
        out[r0:r1] = cv2.blur(frame[a:b], (kx, ky))[r0 - a : r0 - a + (r1 - r0)] if (kx > 1 or ky > 1) else frame[r0:r1]
    return out


def _shade_map(p: RenderParams) -> np.ndarray | None:
    """Exposure x vignetting, (height, width, 3) float32. The real webcam's frame is evenly lit out to about 170 px
    from the centre and falls to black in the corners: the lens's image circle (mechanical vignetting), modelled as
    1 / (1 + (r / r_half)^n). None when it is all ones."""
    if p.vignette_sharpness <= 0 and p.exposure_gain == 1.0:
        return None
    yy, xx = np.mgrid[0 : p.height, 0 : p.width].astype(np.float32) + 0.5
    r = np.hypot(xx - p.width / 2.0, yy - p.height / 2.0)
    gain = np.float32(p.exposure_gain) / (1.0 + (r / p.vignette_radius_px) ** p.vignette_sharpness)
    return cv2.merge([gain, gain, gain]).astype(np.float32)


def _bumper_mask(p: RenderParams) -> np.ndarray | None:
    """Pixels whose ray from the lens passes through the bumper's box (slab test), or None without a bumper."""
    if p.bumper_box_m is None:
        return None
    f0, f1, l0, l1, z0, z1 = p.bumper_box_m
    uu, vv = np.meshgrid(np.arange(p.width) + 0.5, np.arange(p.height) + 0.5)
    d = camera_to_car(p, pixel_rays(p, uu, vv))
    t_near = np.zeros(d.shape[:2])
    t_far = np.full(d.shape[:2], np.inf)
    for axis, (lo, hi) in enumerate(((f0, f1), (l0, l1), (z0, z1))):
        comp = d[..., axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = lo / comp, hi / comp
        inside = lo <= 0.0 <= hi  # the lens lies between the slab's planes
        near = np.where(np.abs(comp) > 1e-12, np.minimum(ta, tb), np.where(inside, -np.inf, np.inf))
        far = np.where(np.abs(comp) > 1e-12, np.maximum(ta, tb), np.where(inside, np.inf, -np.inf))
        t_near, t_far = np.maximum(t_near, near), np.minimum(t_far, far)
    mask = t_near <= t_far
    return mask if mask.any() else None


def _smooth_noise(shape: tuple[int, int], cell_px: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean, unit-std noise with features about cell_px texels across."""
    small = (max(2, int(shape[0] / cell_px) + 2), max(2, int(shape[1] / cell_px) + 2))
    coarse = rng.standard_normal(small).astype(np.float32)
    up = cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    return (up - up.mean()) / (up.std() + 1e-6)


def texture_cache_dir() -> Path:
    """Where built tarp textures are kept (deepnncar.paths.cache_dir)."""
    return cache_dir() / "textures"


def cached_texture(
    track: Track, p: RenderParams, lights: np.ndarray, wrinkle: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_build_texture, memoised on disk: building one takes seconds, and every world process and lockstep run of
    the same track needs the same one. The key covers everything the texture depends on (TEXTURE_FIELDS of the
    render parameters, not the per-frame ones, so fitting e.g. the glare gain does not rebuild it)."""
    render = p.model_dump(mode="json")
    key_src = json.dumps(
        {
            "v": TEXTURE_VERSION,
            "centerline": np.round(track.sample(0.05), 6).tolist(),
            "widths": [track.lane_width, track.line_width],
            "tarp": list(track.tarp),
            "render": {name: render[name] for name in TEXTURE_FIELDS},
            "lights": lights.tolist(),
            "wrinkle": wrinkle,
            "seed": seed,
        },
        sort_keys=True,
    )
    path = texture_cache_dir() / f"{hashlib.sha256(key_src.encode()).hexdigest()[:24]}.npz"
    try:
        with np.load(path, allow_pickle=False) as cached:
            return cached["texture"], cached["gloss"], cached["slope"]
    except (OSError, KeyError, ValueError):
        pass  # not cached yet, or a damaged entry: build it again
    texture, gloss, slope = _build_texture(track, p, lights, wrinkle, np.random.default_rng(seed))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, durable=False) as tmp, tmp.open("wb") as f:
            np.savez(f, texture=texture, gloss=gloss, slope=slope)
    except OSError:
        pass  # a read-only home is fine: we just build it every time
    return texture, gloss, slope


def _build_texture(
    track: Track, p: RenderParams, lights: np.ndarray, wrinkle: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Top-down BGR uint8 texture of tarp + tape + floor, its gloss (float32, 0..1) and the crinkles' slopes
    (float32 (h, w, 2): dz/dx, dz/dy in tarp coordinates)."""
    res, m = p.texture_m_per_px, p.floor_margin_m
    tw, th = track.tarp
    w_px, h_px = math.ceil((tw + 2 * m) / res), math.ceil((th + 2 * m) / res)
    # texel centres in tarp coordinates
    xs = -m + (np.arange(w_px) + 0.5) * res
    ys = th + m - (np.arange(h_px) + 0.5) * res
    x_grid, y_grid = np.meshgrid(xs.astype(np.float32), ys.astype(np.float32))
    on_tarp: np.ndarray = ((x_grid >= 0) & (x_grid <= tw) & (y_grid >= 0) & (y_grid <= th)).astype(np.float32)
    on_tarp = cv2.GaussianBlur(on_tarp, (3, 3), 0)

    # tape: the two lane lines, drawn anti-aliased with sub-pixel precision
    tape = np.zeros((h_px, w_px), np.uint8)
    sm = track.sample(0.01)
    shift = 4
    offset = track.lane_width / 2.0 + track.line_width / 2.0
    for side in (1.0, -1.0):
        px = sm[:, 1] - side * offset * np.sin(sm[:, 3])
        py = sm[:, 2] + side * offset * np.cos(sm[:, 3])
        pts = np.stack([(px + m) / res - 0.5, (th + m - py) / res - 0.5], axis=1)
        pts_i = np.round(pts * (1 << shift)).astype(np.int32)
        cv2.polylines(tape, [pts_i], True, 255, max(1, round(track.line_width / res)), cv2.LINE_AA, shift)
    tape_f = tape.astype(np.float32) / 255.0

    floor = np.array(p.floor_bgr, np.float32)
    tarp = np.array(p.tarp_bgr, np.float32)
    tape_c = np.array(p.tape_bgr, np.float32)
    shape = (h_px, w_px)
    floor_n = 1.0 + 0.04 * _smooth_noise(shape, 0.3 / res, rng) + 0.03 * rng.standard_normal(shape).astype(np.float32)
    tarp_n = 1.0 + 0.015 * rng.standard_normal(shape).astype(np.float32)
    albedo = (floor[None, None] * floor_n[..., None]) * (1 - on_tarp[..., None])
    albedo += on_tarp[..., None] * ((1 - tape_f[..., None]) * tarp * tarp_n[..., None] + tape_f[..., None] * tape_c)

    shading = _wrinkle_shading(shape, res, tw, th, x_grid, y_grid, wrinkle, rng) * on_tarp + (1 - on_tarp)
    light = _diffuse_light(x_grid, y_grid, lights, p.light_unevenness)
    img = albedo * (shading * light)[..., None]
    texture = np.clip(img, 0, 255).astype(np.uint8)

    hf = _smooth_noise(shape, 0.03 / res, rng)
    gloss_tarp = np.clip(0.75 + 0.25 * hf * min(1.0, wrinkle) + 0.3 * (shading - 1.0), 0.0, 1.0)
    gloss = on_tarp * ((1 - tape_f) * gloss_tarp + tape_f * 0.8) + (1 - on_tarp) * 0.3
    slope = _crinkle_slopes(shape, res, p.crinkle_cell_m, p.crinkle_slope * wrinkle, rng) * on_tarp[..., None]
    return texture, gloss.astype(np.float32), slope.astype(np.float32)


def _crinkle_slopes(
    shape: tuple[int, int], res: float, cell_m: float, rms: float, rng: np.random.Generator
) -> np.ndarray:
    """Slopes (dz/dx, dz/dy) of the tarp's small crinkles: smooth random bumps at two scales (cell_m and 2.5 x
    cell_m), scaled to the given rms slope. Each bump's facet mirrors a lamp into the camera over a small patch."""
    if rms <= 0:
        return np.zeros((*shape, 2), np.float32)
    height = _smooth_noise(shape, cell_m / res, rng) + 0.8 * _smooth_noise(shape, 2.5 * cell_m / res, rng)
    gy_rows, gx_cols = np.gradient(height)  # per texel; rows run towards -y
    sx, sy = gx_cols / res, -gy_rows / res
    scale = rms / (float(np.sqrt(np.mean(sx * sx + sy * sy))) + 1e-9)
    return np.stack([sx * scale, sy * scale], axis=-1).astype(np.float32)


def _wrinkle_shading(
    shape: tuple[int, int],
    res: float,
    tw: float,
    th: float,
    x: np.ndarray,
    y: np.ndarray,
    strength: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Multiplicative shading of the tarp: broad undulations, finer wrinkles and fold creases."""
    if strength <= 0:
        return np.ones(shape, np.float32)
    broad = _smooth_noise(shape, 0.5 / res, rng)
    fine = _smooth_noise(shape, 0.12 / res, rng)
    shade = 1.0 + strength * (0.035 * broad + 0.025 * fine)
    # the tarp was folded for storage: creases at halves and quarters, a bright ridge beside a dark groove
    creases = [("x", tw * f) for f in (0.25, 0.5, 0.75)] + [("y", th * f) for f in (1 / 3, 2 / 3)]
    for axis, pos in creases:
        coord = x[0:1, :] if axis == "x" else y[:, 0:1]  # 1-D profile, broadcast over the other axis
        d = coord - (pos + rng.normal(0, 0.03))
        profile = np.exp(-((d / 0.012) ** 2)) * -1.0 + np.exp(-(((d - 0.02) / 0.015) ** 2)) * 0.6
        shade += strength * 0.06 * profile
    # a few random diagonal wrinkles
    for _ in range(6):
        ang = rng.uniform(0, math.pi)
        cx, cy = rng.uniform(0, tw), rng.uniform(0, th)
        length = rng.uniform(0.3, 1.2)
        # only the window around the wrinkle (2 lengths each way) is touched
        c0, c1 = _window(x[0], cx, 2 * length)
        r0, r1 = _window(y[:, 0], cy, 2 * length)
        xw, yw = x[r0:r1, c0:c1] - cx, y[r0:r1, c0:c1] - cy
        along = xw * math.cos(ang) + yw * math.sin(ang)
        across = -xw * math.sin(ang) + yw * math.cos(ang)
        envelope = np.exp(-((along / length) ** 2))
        ridge = np.exp(-((across / 0.01) ** 2)) - 0.5 * np.exp(-((across / 0.03) ** 2))
        shade[r0:r1, c0:c1] += strength * 0.05 * envelope * ridge
    return shade.astype(np.float32)


def _window(coords: np.ndarray, centre: float, half: float) -> tuple[int, int]:
    """Index range of a monotone coordinate vector within centre ± half."""
    inside = np.flatnonzero(np.abs(coords - centre) <= half)
    return (int(inside[0]), int(inside[-1]) + 1) if len(inside) else (0, 0)


def _diffuse_light(x: np.ndarray, y: np.ndarray, lights: np.ndarray, unevenness: float) -> np.ndarray:
    """Smooth gain field: ambient plus each lamp's cos/r^2 irradiance, normalised to mean 1."""
    e = np.full(x.shape, 0.6, np.float32)
    for lx, ly, lz in lights:
        d2 = (x - lx) ** 2 + (y - ly) ** 2 + lz * lz
        e += (lz * lz * lz) / d2**1.5
    e /= e.mean()
    return (1.0 + unevenness * (e - 1.0) / (e.std() + 1e-6)).astype(np.float32)


def _build_wall(g: _Geometry, rng: np.random.Generator) -> np.ndarray:
    """A 360° strip of lab wall for the rows above the floor: off-white paint, doors and cabinets."""
    rows = max(g.row0, 1)
    width = round(2 * math.pi * g.fx)
    wall = np.empty((rows, width, 3), np.float32)
    wall[:] = (196.0, 200.0, 204.0)
    x = 0
    while x < width:
        w = int(rng.integers(15, 90))
        if rng.random() < 0.45:
            colour = rng.uniform(60, 170, size=3)
            top = int(rng.integers(0, max(1, rows // 2 + 1)))
            wall[top:, x : x + w] = colour
        x += w + int(rng.integers(10, 80))
    wall[-max(1, rows // 8) :] *= 0.75  # skirting shadow where the wall meets the floor
    wall *= 1.0 + 0.03 * rng.standard_normal(wall.shape[:2])[..., None]
    return np.clip(wall, 0, 255).astype(np.uint8)


def _noise_bank(p: RenderParams, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian sensor noise split into its positive and negative parts, larger than a frame for random crops."""
    n = rng.normal(0.0, p.noise_sigma, size=(p.height + 64, p.width + 64, 3))
    return np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8)
