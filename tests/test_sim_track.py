"""Track loading and geometry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from deepnncar.errors import UserError
from deepnncar.paths import tracks_dir
from deepnncar.sim.track import Track, load_track


def circle(cx: float, cy: float, r: float, n: int = 16, cw: bool = False) -> list[list[float]]:
    sign = -1.0 if cw else 1.0
    return [
        [cx + r * math.cos(sign * 2 * math.pi * k / n), cy + r * math.sin(sign * 2 * math.pi * k / n)] for k in range(n)
    ]


def write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "t.yaml"
    p.write_text(body)
    return p


def yaml_track(points: list[list[float]], extra: str = "", tarp: str = "[3.05, 3.66]") -> str:
    pts = "\n".join(f"  - [{x:.4f}, {y:.4f}]" for x, y in points)
    return f"name: t\nlane_width: 0.70\nline_width: 0.05\ntarp: {tarp}\nstart: 0\n{extra}centerline:\n{pts}\n"


@pytest.mark.parametrize("name", ["track1-kidney", "track2", "track3"])
def test_shipped_tracks_load_and_turn_both_ways(name: str) -> None:
    t = load_track(tracks_dir() / f"{name}.yaml")
    assert t.name == name
    assert 5.0 < t.length_m < 12.0
    dirs = {t.curve_direction_at(s) for s in np.arange(0, t.length_m, 0.05)}
    assert {"left", "right"} <= dirs
    segs = {t.segment_at(s) for s in np.arange(0, t.length_m, 0.05)}
    assert segs == {"straight", "near_curve", "in_curve"}


def test_circle_length_and_closed_loop() -> None:
    t = Track.build("c", 0.7, 0.05, (3.05, 3.66), circle(1.5, 1.8, 1.0), 0)
    assert t.length_m == pytest.approx(2 * math.pi, rel=2e-3)
    assert t.pose_at(0.0)[:2] == pytest.approx(t.pose_at(t.length_m)[:2], abs=1e-9)
    x0, y0, h0 = t.pose_at(0.0)
    assert (x0, y0) == pytest.approx((2.5, 1.8), abs=1e-6)
    assert h0 == pytest.approx(math.pi / 2, abs=0.02)  # CCW circle: starts heading +y
    assert t.curvature_at(1.0) == pytest.approx(1.0, rel=0.02)
    assert t.curve_direction_at(1.0) == "left"


def test_projection_sign_left_is_positive() -> None:
    t = Track.build("c", 0.7, 0.05, (3.05, 3.66), circle(1.5, 1.8, 1.0), 0)
    inside = t.project(2.3, 1.8)  # CCW: the centre of the circle is on the left
    outside = t.project(2.7, 1.8)
    assert inside.lateral_offset == pytest.approx(0.2, abs=1e-3)
    assert outside.lateral_offset == pytest.approx(-0.2, abs=1e-3)
    assert inside.s == pytest.approx(0.0, abs=0.01) or inside.s == pytest.approx(t.length_m, abs=0.01)
    quarter = t.project(1.5, 2.8, s_hint=1.5)
    assert quarter.s == pytest.approx(math.pi / 2, abs=0.01)


def test_clockwise_track_curves_right() -> None:
    t = Track.build("c", 0.7, 0.05, (3.05, 3.66), circle(1.5, 1.8, 1.0, cw=True), 0)
    assert t.curvature_at(1.0) < 0
    assert t.curve_direction_at(1.0) == "right"
    assert t.project(2.3, 1.8).lateral_offset < 0  # centre is on the right now


def test_good_file_loads(tmp_path: Path) -> None:
    t = load_track(write(tmp_path, yaml_track(circle(1.5, 1.8, 1.0), extra="glare_gain: 0.5\n")))
    assert t.look.glare_gain == 0.5


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        (yaml_track(circle(1.5, 1.8, 1.0), extra="colour: red\n"), "unknown key 'colour'"),
        (yaml_track(circle(1.5, 1.8, 1.0)).replace("lane_width: 0.70", "lane_width: wide"), "lane_width"),
        (yaml_track(circle(1.5, 1.8, 1.0)).replace("name: t\n", ""), "name: missing"),
        (yaml_track(circle(1.9, 1.8, 1.0)), "leaves"),  # right edge at 1.9 + 1.0 + 0.4 > 3.05
        (yaml_track(circle(1.5, 1.8, 0.5)), "tighter"),  # 0.5 m < 0.58 m
        (yaml_track(circle(1.5, 1.8, 1.0)[:3]), "at least 4"),
        (yaml_track(circle(1.5, 1.8, 1.0)).replace("start: 0", "start: 99"), "start"),
        ("- just\n- a list\n", "mapping"),
        ("name: [unclosed\n", "YAML"),
    ],
)
def test_bad_files_rejected_with_one_line(tmp_path: Path, body: str, needle: str) -> None:
    path = write(tmp_path, body)
    with pytest.raises(UserError) as info:
        load_track(path)
    msg = str(info.value)
    assert needle in msg
    assert "\n" not in msg
    assert msg.startswith(str(path))


def test_self_crossing_rejected(tmp_path: Path) -> None:
    # a figure eight on a big tarp: two lobes of radius 1.2 m
    pts = [
        [4 + 1.5 * math.sin(a), 4 + 1.5 * math.sin(a) * math.cos(a) * 2]
        for a in np.linspace(0, 2 * math.pi, 24, endpoint=False)
    ]
    with pytest.raises(UserError, match="crosses itself"):
        load_track(write(tmp_path, yaml_track(pts, tarp="[8.0, 8.0]")))


def test_overlapping_lanes_rejected(tmp_path: Path) -> None:
    # a long thin loop: the two straights are only 0.6 m apart -> their lanes overlap (needs 0.8 m)
    pts = [[1.0, 1.0], [2.0, 0.9], [3.0, 1.0], [3.6, 1.3], [3.0, 1.6], [2.0, 1.7], [1.0, 1.6], [0.4, 1.3]]
    with pytest.raises(UserError, match=r"overlap|tighter"):
        load_track(write(tmp_path, yaml_track(pts, tarp="[5.0, 5.0]")))


def test_missing_file() -> None:
    with pytest.raises(UserError, match="no such track file"):
        load_track("/nonexistent/track.yaml")


def test_octagon_track1_is_the_photo_measurement_and_drivable(tmp_path: Path) -> None:
    """configs/tracks/track1.yaml is what scripts/measure_track1_photo.py writes from the photo, and it is a
    clockwise octagon the car can turn (the kinks rounded above its minimum radius) with straighter laps than the
    kidney the first two passes used (track1-kidney)."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    out, js = tmp_path / "o.yaml", tmp_path / "o.json"
    cmd = [sys.executable, str(root / "scripts/measure_track1_photo.py"), "--out", str(out), "--json", str(js)]
    subprocess.run(cmd, check=True, capture_output=True, cwd=tmp_path)
    assert out.read_text() == (tracks_dir() / "track1.yaml").read_text()
    t = load_track(tracks_dir() / "track1.yaml")
    assert t.name == "track1" and 5.0 < t.length_m < 12.0
    assert {t.segment_at(x) for x in np.arange(0, t.length_m, 0.05)} == {"straight", "near_curve", "in_curve"}
    kidney = load_track(tracks_dir() / "track1-kidney.yaml")
    s = np.arange(0, t.length_m, 0.02)
    kappa = np.array([t.curvature_at(x) for x in s])
    assert kappa.max() < 0.2  # no left turn to speak of: every corner turns right
    assert 1.0 / -kappa.min() > 0.58  # the car's tightest turn
    share = float(np.mean([t.segment_at(x) == "straight" for x in s]))
    kidney_share = float(np.mean([kidney.segment_at(x) == "straight" for x in np.arange(0, kidney.length_m, 0.02)]))
    assert share > kidney_share


def _table_of(track: Track) -> dict[str, np.ndarray]:
    return {"s": track._s, "x": track._x, "y": track._y, "heading": track._heading, "kappa": track._kappa}


def test_the_arc_length_table_is_cached_and_a_damaged_entry_rebuilt(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The spline's table is kept in the cache (a second load needs no SciPy); the cached table is the built one, bit
    for bit, and a damaged entry is built again."""
    monkeypatch.setenv("DEEPNNCAR_CACHE", str(tmp_path / "cache"))
    built = load_track(tracks_dir() / "track1.yaml")
    entries = list((tmp_path / "cache" / "tracks").glob("*.npz"))
    assert len(entries) == 1
    cached = load_track(tracks_dir() / "track1.yaml")
    assert cached.length_m == built.length_m
    for name, values in _table_of(built).items():
        assert np.array_equal(_table_of(cached)[name], values), name
    entries[0].write_bytes(b"not an npz")
    again = load_track(tracks_dir() / "track1.yaml")
    assert np.array_equal(again._x, built._x)
    with np.load(entries[0], allow_pickle=False) as rewritten:
        assert np.array_equal(rewritten["x"], built._x)


def test_a_cached_track_loads_without_scipy(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    env = {**os.environ, "DEEPNNCAR_CACHE": str(tmp_path / "cache")}
    code = (
        "import sys; from deepnncar.paths import tracks_dir; from deepnncar.sim.track import load_track; "
        "load_track(tracks_dir() / 'track1.yaml'); print('scipy' in sys.modules)"
    )
    runs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
        for _ in (1, 2)
    ]
    assert [r.stdout.strip() for r in runs] == ["True", "False"], [r.stderr for r in runs]


def test_a_passed_geometry_check_is_remembered_and_a_failed_one_is_not(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`up`'s check and the world actor load the same track one after the other: the geometry check, a pure function
    of the table and the widths, runs once for them; other widths are checked again, and a failure every time."""
    import deepnncar.sim.track as track_module

    monkeypatch.setenv("DEEPNNCAR_CACHE", str(tmp_path / "cache"))
    checked: list[float] = []
    real = track_module._check_geometry

    def counting(table: dict, lane_width: float, *rest: object) -> None:
        checked.append(lane_width)
        real(table, lane_width, *rest)  # type: ignore[arg-type]

    monkeypatch.setattr(track_module, "_check_geometry", counting)
    first = load_track(tracks_dir() / "track1.yaml")
    second = load_track(tracks_dir() / "track1.yaml")
    assert checked == [first.lane_width] and second.length_m == first.length_m
    assert len(list((tmp_path / "cache" / "tracks").glob("*.geometry-ok"))) == 1
    pts = circle(1.5, 1.8, 1.0)
    Track.build("c", 0.70, 0.05, (3.05, 3.66), pts)
    Track.build("c", 0.60, 0.05, (3.05, 3.66), pts)
    Track.build("c", 0.60, 0.05, (3.05, 3.66), pts)
    assert checked[1:] == [0.70, 0.60]
    with pytest.raises(UserError, match="leaves"):
        Track.build("c", 0.70, 0.05, (2.0, 2.0), pts)  # the same table on a smaller tarp: checked, and fails
    with pytest.raises(UserError, match="leaves"):
        Track.build("c", 0.70, 0.05, (2.0, 2.0), pts)
    assert checked[3:] == [0.70, 0.70]
