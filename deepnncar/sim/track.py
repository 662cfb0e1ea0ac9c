"""Track files and track geometry: a closed lane of white tape on the 10'x12' blue tarp.

A track file (YAML) gives the centerline as a closed loop of points in tarp coordinates (metres, x right, y up).
A smooth periodic cubic spline passes through them; it is resampled by arc length so that every query is a table
look-up. Arc length `s` is measured from the start line (centerline point `start`) in the travel direction, which is
the order of the points.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, NamedTuple, cast

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from deepnncar.atomic import atomic_path
from deepnncar.config import parse_yaml
from deepnncar.errors import UserError
from deepnncar.paths import cache_dir
from deepnncar.sim.params import SegmentParams

Segment = Literal["straight", "near_curve", "in_curve"]
CurveDirection = Literal["left", "right"]

# The car's tightest turn: wheelbase 0.335 m at the paper's ±30° steering (see deepnncar.sim.vehicle).
DEFAULT_MIN_RADIUS_M = 0.335 / math.tan(math.radians(30.0))

_SAMPLE_DS_M = 0.01  # arc-length table resolution
TABLE_VERSION = 1  # bump when _tabulate changes what it computes (the cached tables are keyed on it)
TABLE_KEYS = ("s", "x", "y", "heading", "kappa", "length")
GEOMETRY_VERSION = 1  # bump when _check_geometry changes what it accepts (its passes are remembered, keyed on it)
_PROJECT_WINDOW_M = 0.6  # local search half-width when a hint is given (parts of a track are >= 0.8 m apart)

Num = Annotated[float, Field(strict=True)]


class _TrackFile(BaseModel):
    """The YAML schema. Optional keys tune the look of the tarp (see deepnncar.sim.render)."""

    model_config = ConfigDict(extra="forbid")

    name: Annotated[str, Field(strict=True, min_length=1)]
    lane_width: Annotated[float, Field(strict=True, gt=0.0, le=3.0)]
    line_width: Annotated[float, Field(strict=True, gt=0.0, le=0.5)]
    tarp: tuple[Num, Num]
    start: Annotated[int, Field(strict=True, ge=0)]
    centerline: list[tuple[Num, Num]]
    # optional look: ceiling lights [x, y, z] in tarp coordinates (m), glare and wrinkle strength, texture seed
    lights: list[tuple[Num, Num, Num]] | None = None
    glare_gain: Annotated[float, Field(strict=True, ge=0.0, le=10.0)] | None = None
    wrinkle_strength: Annotated[float, Field(strict=True, ge=0.0, le=5.0)] | None = None
    wrinkle_seed: Annotated[int, Field(strict=True, ge=0)] | None = None


class TrackPoint(NamedTuple):
    s: float  # arc length from the start line, m, in [0, length_m)
    lateral_offset: float  # m, + = left of the travel direction
    heading: float  # rad, CCW from +x, of the centerline at s
    curvature: float  # 1/m, + = turning left


@dataclasses.dataclass(frozen=True)
class TrackLook:
    """Optional per-track appearance keys; None means the renderer's default."""

    lights: tuple[tuple[float, float, float], ...] | None = None
    glare_gain: float | None = None
    wrinkle_strength: float | None = None
    wrinkle_seed: int | None = None


class Track:
    """A validated closed track. Build with `load_track` or `Track.build`."""

    def __init__(
        self,
        name: str,
        lane_width: float,
        line_width: float,
        tarp: tuple[float, float],
        points: np.ndarray,
        table: dict[str, np.ndarray],
        look: TrackLook,
        segment_params: SegmentParams,
    ) -> None:
        self.name = name
        self.lane_width = lane_width
        self.line_width = line_width
        self.tarp = tarp
        self.points = points
        self.look = look
        self.segment_params = segment_params
        self._s = table["s"]
        self._x = table["x"]
        self._y = table["y"]
        self._heading = table["heading"]  # unwrapped
        self._kappa = table["kappa"]
        # the same tables as Python floats for the scalar queries (each physics sub-step makes several): indexing a
        # list is many times faster than indexing an array, and float64 arithmetic is the same IEEE arithmetic
        self._s_l: list[float] = self._s.tolist()
        self._x_l: list[float] = self._x.tolist()
        self._y_l: list[float] = self._y.tolist()
        self._heading_l: list[float] = self._heading.tolist()
        self._kappa_l: list[float] = self._kappa.tolist()
        self.length_m = float(table["length"][0])
        self._ds = self.length_m / len(self._s)
        self._window = int(_PROJECT_WINDOW_M / self._ds) + 1  # project()'s search half-width with a hint, samples
        self._segment_codes, self._direction_codes = _label_segments(self._kappa, self._ds, segment_params)

    # ---- construction -------------------------------------------------------------------------------------------
    @classmethod
    def build(
        cls,
        name: str,
        lane_width: float,
        line_width: float,
        tarp: tuple[float, float],
        centerline: Sequence[Sequence[float]],
        start: int = 0,
        *,
        look: TrackLook | None = None,
        segment_params: SegmentParams | None = None,
        min_radius_m: float = DEFAULT_MIN_RADIUS_M,
        where: str = "track",
    ) -> Track:
        """Fit the spline, check the geometry (raises UserError naming `where`), and tabulate it."""
        points = np.asarray(centerline, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2 or len(points) < 4:
            raise UserError(where, "centerline: needs at least 4 [x, y] points")
        if not 0 <= start < len(points):
            raise UserError(where, f"start: {start} is not an index into the {len(points)} centerline points")
        table = _tabulate(points, start, where)
        _check_geometry_once(table, lane_width, line_width, tarp, min_radius_m, where)
        return cls(
            name, lane_width, line_width, tarp, points, table, look or TrackLook(), segment_params or SegmentParams()
        )

    def with_segment_params(self, params: SegmentParams) -> Track:
        """The same track labelled with other segment thresholds (shares the geometry tables)."""
        table = {
            "s": self._s,
            "x": self._x,
            "y": self._y,
            "heading": self._heading,
            "kappa": self._kappa,
            "length": np.array([self.length_m]),
        }
        return Track(self.name, self.lane_width, self.line_width, self.tarp, self.points, table, self.look, params)

    # ---- queries ------------------------------------------------------------------------------------------------
    @property
    def half_outer_width(self) -> float:
        """Centerline to the outer edge of a tape line: beyond this the car's centre is out of track."""
        return self.lane_width / 2.0 + self.line_width

    def wrap(self, s: float) -> float:
        return float(s % self.length_m)

    def pose_at(self, s: float) -> tuple[float, float, float]:
        """(x, y, heading) of the centerline at arc length s (any real s; wraps)."""
        i, f = self._locate(s)
        j = (i + 1) % len(self._s)
        xs, ys, hs = self._x_l, self._y_l, self._heading_l
        x = xs[i] + f * (xs[j] - xs[i])
        y = ys[i] + f * (ys[j] - ys[i])
        dh = _wrap_angle(hs[j] - hs[i])
        return float(x), float(y), _wrap_angle(float(hs[i] + f * dh))

    def curvature_at(self, s: float) -> float:
        i, f = self._locate(s)
        j = (i + 1) % len(self._s)
        ks = self._kappa_l
        return float(ks[i] + f * (ks[j] - ks[i]))

    def segment_at(self, s: float) -> Segment:
        code = int(self._segment_codes[self._nearest_index(s)])
        return ("straight", "near_curve", "in_curve")[code]

    def curve_direction_at(self, s: float) -> CurveDirection | None:
        """Direction of the curve the car is in or near; None on a straight."""
        code = int(self._direction_codes[self._nearest_index(s)])
        return None if code == 0 else ("left" if code > 0 else "right")

    def project(self, x: float, y: float, s_hint: float | None = None) -> TrackPoint:
        """Nearest centerline point to (x, y). With s_hint, search only near it (stays on the same part of a track
        whose parts pass close to each other)."""
        n = len(self._s)
        if s_hint is None:
            idx = np.arange(n)
        else:
            w = self._window
            first = self._nearest_index(s_hint) - w
            if first >= 0 and first + 2 * w + 1 <= n:  # the window does not wrap: a slice, the same samples in order
                near = slice(first, first + 2 * w + 1)
                d2 = (self._x[near] - x) ** 2 + (self._y[near] - y) ** 2
                return self._refine(first + int(d2.argmin()), x, y)
            idx = (first + np.arange(2 * w + 1)) % n
        d2 = (self._x[idx] - x) ** 2 + (self._y[idx] - y) ** 2
        i = int(idx[int(np.argmin(d2))])
        return self._refine(i, x, y)

    def sample(self, ds: float = _SAMPLE_DS_M) -> np.ndarray:
        """Centerline as an (n, 4) array of [s, x, y, heading] every ~ds metres (for drawing)."""
        n = max(8, round(self.length_m / ds))
        out = np.empty((n, 4))
        for k, s in enumerate(np.linspace(0.0, self.length_m, n, endpoint=False)):
            out[k] = (s, *self.pose_at(float(s)))
        return out

    # ---- internals ----------------------------------------------------------------------------------------------
    def _locate(self, s: float) -> tuple[int, float]:
        u = (s % self.length_m) / self._ds
        i = int(u)
        return i % len(self._s), u - i

    def _nearest_index(self, s: float) -> int:
        return round((s % self.length_m) / self._ds) % len(self._s)

    def _refine(self, i: int, x: float, y: float) -> TrackPoint:
        """Project onto the better of the two table segments next to sample i."""
        n = len(self._s)
        best: tuple[float, float] | None = None  # (distance squared, s)
        xs, ys = self._x_l, self._y_l
        for a in ((i - 1) % n, i):
            b = (a + 1) % n
            ax, ay = xs[a], ys[a]
            ex, ey = xs[b] - ax, ys[b] - ay
            t = min(1.0, max(0.0, ((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey)))
            px, py = ax + t * ex, ay + t * ey
            d2 = (x - px) ** 2 + (y - py) ** 2
            if best is None or d2 < best[0]:
                best = (d2, float(self._s_l[a] + t * self._ds))
        assert best is not None
        s = self.wrap(best[1])
        cx, cy, heading = self.pose_at(s)
        lateral = -math.sin(heading) * (x - cx) + math.cos(heading) * (y - cy)
        return TrackPoint(s, lateral, heading, self.curvature_at(s))


def load_track(
    path: str | Path,
    *,
    segment_params: SegmentParams | None = None,
    min_radius_m: float = DEFAULT_MIN_RADIUS_M,
) -> Track:
    """Read and validate a track file; a bad one raises UserError(path, '<key>: <problem>')."""
    where = str(path)
    try:
        raw: Any = parse_yaml(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise UserError(where, "no such track file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(where, f"cannot read: {exc}") from exc
    except yaml.YAMLError as exc:
        raise UserError(where, f"not valid YAML: {str(exc).splitlines()[0]}") from exc
    if not isinstance(raw, dict):
        raise UserError(where, "expected a mapping with keys name, lane_width, line_width, tarp, start, centerline")
    try:
        spec = _TrackFile.model_validate(raw)
    except ValidationError as exc:
        raise UserError(where, _one_line(exc)) from exc
    look = TrackLook(
        lights=tuple(spec.lights) if spec.lights is not None else None,
        glare_gain=spec.glare_gain,
        wrinkle_strength=spec.wrinkle_strength,
        wrinkle_seed=spec.wrinkle_seed,
    )
    return Track.build(
        spec.name,
        spec.lane_width,
        spec.line_width,
        spec.tarp,
        spec.centerline,
        spec.start,
        look=look,
        segment_params=segment_params,
        min_radius_m=min_radius_m,
        where=where,
    )


def _one_line(exc: ValidationError) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"]) or "(top)"
    if err["type"] == "extra_forbidden":
        return f"unknown key '{loc}'"
    if err["type"] == "missing":
        return f"{loc}: missing required key"
    return f"{loc}: {err['msg']} (got {err.get('input')!r})"


def _wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _tabulate(points: np.ndarray, start: int, where: str) -> dict[str, np.ndarray]:
    """Periodic spline through the points, resampled uniformly in arc length with s = 0 at points[start]."""
    pts = np.roll(points, -start, axis=0)
    closed = np.vstack([pts, pts[:1]])
    chords = np.hypot(*np.diff(closed, axis=0).T)
    if np.any(chords < 1e-3):
        k = int(np.argmin(chords))
        raise UserError(where, f"centerline: points {(k + start) % len(pts)} and next coincide")
    cached = _cached_table(closed)
    if cached is not None:
        return cached
    u = np.concatenate([[0.0], np.cumsum(chords)])
    try:
        from scipy.interpolate import CubicSpline  # here, not at the top: only a track build needs SciPy
    except ImportError as err:  # the car's install has no simulator (docs/car-setup.md)
        raise UserError(where, "the simulated track needs SciPy: pip install 'deepnncar[sim]'") from err

    spline = CubicSpline(u, closed, bc_type="periodic")
    # arc length s(u) by trapezoid integration of |c'(u)| on a fine grid
    uf = np.linspace(0.0, u[-1], max(4000, int(u[-1] / 0.001)))
    speed = np.hypot(*spline(uf, 1).T)
    sf = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(uf))])
    length = float(sf[-1])
    n = round(length / _SAMPLE_DS_M)
    s = np.linspace(0.0, length, n, endpoint=False)
    us = np.interp(s, sf, uf)
    p, d1, d2 = spline(us), spline(us, 1), spline(us, 2)
    heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.hypot(d1[:, 0], d1[:, 1]) ** 3
    table = {"s": s, "x": p[:, 0], "y": p[:, 1], "heading": heading, "kappa": kappa, "length": np.array([length])}
    _store_table(closed, table)
    return table


def _table_path(closed: np.ndarray) -> Path:
    key = hashlib.sha256(json.dumps({"v": TABLE_VERSION, "ds": _SAMPLE_DS_M, "points": closed.tolist()}).encode())
    return cache_dir() / "tracks" / f"{key.hexdigest()[:24]}.npz"


def _cached_table(closed: np.ndarray) -> dict[str, np.ndarray] | None:
    """The table built earlier from the same points, or None. Memoised on disk because the spline needs SciPy, whose
    import takes about a second and 50 MB in every process that builds a track (the world actor, `up`'s check):
    docs/results.md, "Start-up"."""
    try:
        with np.load(_table_path(closed), allow_pickle=False) as cached:
            table = {name: cached[name] for name in TABLE_KEYS}
    except (OSError, KeyError, ValueError):
        return None  # not cached yet, or a damaged entry: build it again
    n = len(table["s"])
    if n == 0 or any(len(table[k]) != n for k in TABLE_KEYS if k != "length"):
        return None
    return table


def _store_table(closed: np.ndarray, table: dict[str, np.ndarray]) -> None:
    path = _table_path(closed)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, durable=False) as tmp, tmp.open("wb") as f:
            np.savez(f, **cast(dict[str, Any], table))  # (numpy's stub would read a key as allow_pickle)
    except OSError:
        pass  # a read-only home is fine: the spline is built every time


def _check_geometry_once(
    table: dict[str, np.ndarray],
    lane_width: float,
    line_width: float,
    tarp: tuple[float, float],
    min_radius_m: float,
    where: str,
) -> None:
    """_check_geometry, remembered in the cache beside the tables: it is a pure function of the table and the
    widths, so a table that passed once with the same ones passes again. `up`'s check of the run's files and the
    world actor load the same track one after the other, both on the start-up's path, and the check is most of a
    cached track's load (50-170 ms here: docs/results.md, issue 13). A failure is never remembered."""
    params = {"v": GEOMETRY_VERSION, "lane": lane_width, "line": line_width, "tarp": list(tarp), "r": min_radius_m}
    key = hashlib.sha256(json.dumps(params).encode())
    for name in TABLE_KEYS:
        key.update(np.ascontiguousarray(table[name], dtype=np.float64).tobytes())
    passed = cache_dir() / "tracks" / f"{key.hexdigest()[:24]}.geometry-ok"
    if passed.is_file():
        return
    _check_geometry(table, lane_width, line_width, tarp, min_radius_m, where)
    try:
        passed.parent.mkdir(parents=True, exist_ok=True)
        passed.touch()
    except OSError:
        pass  # a read-only home is fine: the geometry is checked every time


def _check_geometry(
    table: dict[str, np.ndarray],
    lane_width: float,
    line_width: float,
    tarp: tuple[float, float],
    min_radius_m: float,
    where: str,
) -> None:
    x, y, kappa, s = table["x"], table["y"], table["kappa"], table["s"]
    length = float(table["length"][0])
    half = lane_width / 2.0 + line_width  # centerline to the outer edge of the tape
    if tarp[0] <= 0 or tarp[1] <= 0:
        raise UserError(where, f"tarp: width and height must be positive, got {list(tarp)}")
    # The lane's outer edge stays inside the tarp iff the centerline stays `half` away from its borders.
    margin = np.minimum.reduce([x - half, tarp[0] - half - x, y - half, tarp[1] - half - y])
    k = int(np.argmin(margin))
    if margin[k] < 0:
        raise UserError(
            where,
            f"centerline: the lane (with its tape) leaves the {tarp[0]} x {tarp[1]} m tarp near "
            f"({x[k]:.2f}, {y[k]:.2f}) by {-margin[k]:.2f} m",
        )
    turn_net = (table["heading"][-1] - table["heading"][0]) + (
        _wrap_angle(float(table["heading"][0] - table["heading"][-1]))
    )
    _check_crossing(x, y, s, where)
    _check_overlap(x, y, s, length, half, where)
    if abs(abs(turn_net) - 2 * math.pi) > 0.5:
        raise UserError(where, "centerline: the loop does not turn once around (it must not cross itself)")
    r_need = max(min_radius_m, half)
    k = int(np.argmax(np.abs(kappa)))
    if abs(kappa[k]) * r_need > 1.0:
        raise UserError(
            where,
            f"centerline: curve radius {1.0 / abs(kappa[k]):.2f} m near ({x[k]:.2f}, {y[k]:.2f}) is tighter "
            f"than the car's minimum turning radius {r_need:.2f} m",
        )


def _coarse(x: np.ndarray, y: np.ndarray, s: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return x[::step], y[::step], s[::step]


def _check_crossing(x: np.ndarray, y: np.ndarray, s: np.ndarray, where: str) -> None:
    """Proper intersections between non-adjacent chords of the (2 cm) polyline."""
    cx, cy, _ = _coarse(x, y, s, 2)
    a = np.stack([cx, cy], axis=1)
    b = np.roll(a, -1, axis=0)
    n = len(a)

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    ai, bi = a[:, None, :], b[:, None, :]
    aj, bj = a[None, :, :], b[None, :, :]
    o1, o2 = orient(ai, bi, aj), orient(ai, bi, bj)
    o3, o4 = orient(aj, bj, ai), orient(aj, bj, bi)
    hit = (o1 * o2 < 0) & (o3 * o4 < 0)
    idx = np.arange(n)
    gap = np.abs(idx[:, None] - idx[None, :])
    hit &= np.minimum(gap, n - gap) > 1
    if hit.any():
        i = int(np.argwhere(hit)[0][0])
        raise UserError(where, f"centerline: crosses itself near ({cx[i]:.2f}, {cy[i]:.2f})")


def _check_overlap(x: np.ndarray, y: np.ndarray, s: np.ndarray, length: float, half: float, where: str) -> None:
    """Two parts of the track far apart along it must not come so close that their lanes (with tape) overlap."""
    cx, cy, cs = _coarse(x, y, s, 2)
    d = np.hypot(cx[:, None] - cx[None, :], cy[:, None] - cy[None, :])
    sep = np.abs(cs[:, None] - cs[None, :])
    sep = np.minimum(sep, length - sep)
    # On an arc of radius >= half, points closer than 2*half are within pi/2 * 2*half of each other along it.
    bad = (sep > math.pi * half) & (d < 2.0 * half)
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise UserError(
            where,
            f"centerline: lanes of two parts of the track overlap near ({cx[i]:.2f}, {cy[i]:.2f}) and "
            f"({cx[j]:.2f}, {cy[j]:.2f}); they must be {2 * half:.2f} m apart",
        )


def _label_segments(kappa: np.ndarray, ds: float, p: SegmentParams) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample codes: segment 0 straight / 1 near curve / 2 in curve; direction +1 left / -1 right / 0 none."""
    n = len(kappa)
    in_curve = np.abs(kappa) > p.curve_curvature
    seg = np.where(in_curve, 2, 0).astype(np.int8)
    direction = np.where(in_curve, np.sign(kappa), 0).astype(np.int8)
    if not in_curve.any():
        return seg, direction
    before = round(p.near_before_m / ds)
    after = round(p.near_after_m / ds)
    curve_idx = np.flatnonzero(in_curve)
    for i in np.flatnonzero(~in_curve):
        # distance (in samples) forward to the next curve and back to the previous one, on the loop
        fwd = (curve_idx - i) % n
        back = (i - curve_idx) % n
        jf, jb = int(np.argmin(fwd)), int(np.argmin(back))
        if fwd[jf] <= before:
            seg[i], direction[i] = 1, np.sign(kappa[curve_idx[jf]])
        elif back[jb] <= after:
            seg[i], direction[i] = 1, np.sign(kappa[curve_idx[jb]])
    return seg, direction
