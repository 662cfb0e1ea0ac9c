"""The camera: frame format, determinism, lane-detector ROI geometry, glare, motion blur."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from sim_shapes import stadium

from deepnncar.paths import tracks_dir
from deepnncar.sim.params import SimParams
from deepnncar.sim.render import Renderer, RenderParams
from deepnncar.sim.track import Track, load_track
from deepnncar.sim.world import World

FAST = {"texture_m_per_px": 0.01, "floor_margin_m": 1.0}  # coarser texture: quicker to build


@pytest.fixture(scope="module")
def straight_track() -> Track:
    return Track.build("stadium", 0.70, 0.05, (8.0, 5.0), stadium(), 0)


def rear_pose(track: Track, s: float, offset: float = 0.0) -> tuple[float, float, float]:
    x, y, h = track.pose_at(s)
    x, y = x - offset * math.sin(h), y + offset * math.cos(h)
    return x - 0.1675 * math.cos(h), y - 0.1675 * math.sin(h), h


def roi_counts(frame: np.ndarray) -> tuple[int, int, int]:
    """The paper's LD view: squash to 200x66, grey, white pixels (>= 215) in rows 30-60 of each ROI."""
    grey = cv2.cvtColor(cv2.resize(frame, (200, 66)), cv2.COLOR_BGR2GRAY)
    band = grey[30:61] >= 215
    return int(band[:, :61].sum()), int(band[:, 61:139].sum()), int(band[:, 139:].sum())


def test_frame_shape_and_dtype() -> None:
    w = World(load_track(tracks_dir() / "track1.yaml"), SimParams.model_validate({"render": FAST}), seed=0)
    frame = w.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not blank


def test_deterministic_for_a_seed(straight_track: Track) -> None:
    params = SimParams.model_validate({"render": FAST})
    frames = []
    for seed in (7, 7, 8):
        w = World(straight_track, params, seed=seed)
        w.apply_pwm(16.0, 15.62)
        w.step(0.5)
        frames.append(w.render())
    assert np.array_equal(frames[0], frames[1])
    assert not np.array_equal(frames[0], frames[2])  # sensor noise depends on the seed


def test_tape_lines_land_in_lane_detector_rois_on_a_straight(straight_track: Track) -> None:
    r = Renderer(straight_track, RenderParams(glare_gain=0.0))
    rng = np.random.default_rng(0)
    left, middle, right = roi_counts(r.render(*rear_pose(straight_track, 1.5), 0.0, 0.0, rng))
    assert left >= 40 and right >= 40
    assert middle == 0
    # off-centre to the left: the left tape moves towards the middle of the frame, the right one out of its ROI
    _left2, middle2, right2 = roi_counts(r.render(*rear_pose(straight_track, 1.5, offset=0.25), 0.0, 0.0, rng))
    assert middle2 > 0 and right2 < right


def test_glare_sits_at_the_mirror_point_and_moves_with_the_car(straight_track: Track) -> None:
    from deepnncar.sim.camera import project_car_points

    lamp_ahead = ((1.5 + 0.3 + 0.1 + 3.0, 1.5, 2.7),)  # 3 m ahead of the camera at s = 0.1 (heading +x)
    # a flat tarp (no wrinkles, so no crinkles): one highlight, at the lamp's mirror point
    base = dict(
        FAST,
        noise_sigma=0.0,
        lights=lamp_ahead,
        light_unevenness=0.0,
        wrinkle_strength=0.0,
        vignette_sharpness=0.0,
        sharpen_amount=0.0,
    )
    lit = Renderer(straight_track, RenderParams(**base))
    dark = Renderer(straight_track, RenderParams(**dict(base, glare_gain=0.0)))
    rng = np.random.default_rng(0)
    rows = []
    for s in (0.1, 0.6):
        pose = rear_pose(straight_track, s)
        diff = lit.render(*pose, 0.0, 0.0, rng).astype(int) - dark.render(*pose, 0.0, 0.0, rng).astype(int)
        glare = diff.sum(axis=2)
        assert glare.max() > 150  # a strong highlight
        rows.append(int(np.argmax(glare.max(axis=1))))
        col = int(np.argmax(glare.max(axis=0)))
        assert abs(col - 160) < 20  # straight ahead, like the lamp
    assert rows[1] > rows[0]  # lamp nearer -> mirror point nearer the camera -> lower in the frame
    p = RenderParams()
    for s, row in zip((0.1, 0.6), rows, strict=True):
        cam_x = rear_pose(straight_track, s)[0] + p.mount_forward_m
        mirror = (lamp_ahead[0][0] - cam_x) * p.mount_height_m / (p.mount_height_m + 2.7)
        expected = project_car_points(p, np.array([[mirror, 0.0, -p.mount_height_m]]))[0, 1]
        assert row == pytest.approx(expected, abs=12)


def test_motion_blur_grows_with_speed(straight_track: Track) -> None:
    r = Renderer(straight_track, RenderParams(**dict(FAST, noise_sigma=0.0, glare_gain=0.0)))
    rng = np.random.default_rng(0)
    pose = rear_pose(straight_track, 1.5)
    sharpness = [
        cv2.Laplacian(cv2.cvtColor(r.render(*pose, v, 0.0, rng), cv2.COLOR_BGR2GRAY), cv2.CV_32F).var()
        for v in (0.0, 0.3, 1.0)
    ]
    assert sharpness[0] > sharpness[1] > sharpness[2]


def test_texture_is_cached_on_disk_and_reused(tmp_path, monkeypatch) -> None:
    from deepnncar.sim import render as render_mod

    monkeypatch.setenv("DEEPNNCAR_CACHE", str(tmp_path))
    track = load_track(tracks_dir() / "track2.yaml")
    first = render_mod.Renderer(track, render_mod.RenderParams())
    files = list((tmp_path / "textures").glob("*.npz"))
    assert len(files) == 1
    calls = []
    monkeypatch.setattr(render_mod, "_build_texture", lambda *_a, **_k: calls.append(1))
    second = render_mod.Renderer(track, render_mod.RenderParams())
    assert calls == [] and np.array_equal(first.texture, second.texture)


def test_clip_after_blur_smears_an_over_exposed_glint_into_a_saturated_streak() -> None:
    """clip_order "after_blur" (docs/simulator.md "Sixth pass"): a glint far above full scale, integrated over an
    exposure that moves it ky rows, is saturated on all ky rows; clipped first, the same smear is dim."""
    from deepnncar.sim.render import _expose_then_clip, _motion_blur

    ky = 7
    frame = np.full((40, 20, 3), 60, np.uint8)
    glare = np.zeros((40, 20), np.float32)
    glare[20, 10] = 2000.0  # grey levels before the lamp colour, ~8x full scale
    white = np.ones(3, np.float32)
    ky_rows = np.full(40, ky)
    after = _expose_then_clip(frame, 0, glare, white, 1, ky_rows)
    column = after[:, 10, 0]
    assert int((column == 255).sum()) == ky  # (6 x 60 + 2060) / 7 = 345 -> 255 on every row it reaches
    clipped_first = frame.copy()
    clipped_first[20, 10] = 255
    before = _motion_blur(clipped_first, 1, ky_rows)
    assert int(before[:, 10, 0].max()) == round((6 * 60 + 255) / 7)  # 88: the smear of a clipped glint is dim
    # a glint below full scale is not brightened: the same energy, spread the same way, in either order
    glare[20, 10] = 100.0
    faint = _expose_then_clip(frame, 0, glare, white, 1, ky_rows)[:, 10, 0]
    assert int(faint.max()) == round((6 * 60 + 160) / 7)


def test_clip_order_changes_nothing_at_rest_and_adds_bright_glints_when_moving(straight_track: Track) -> None:
    """At rest there is no smear, so both orders give the same frame; moving, clipping after the blur keeps more
    glint pixels at the lane detector's white threshold than clipping first."""
    first = Renderer(straight_track, RenderParams(**FAST))
    after = Renderer(straight_track, RenderParams(**FAST, clip_order="after_blur"))
    x, y, h = rear_pose(straight_track, 1.0)
    rest = [r.render(x, y, h, 0.0, 0.0, np.random.default_rng(0)) for r in (first, after)]
    assert np.array_equal(rest[0], rest[1])
    moving = [r.render(x, y, h, 0.65, 0.0, np.random.default_rng(0)) for r in (first, after)]
    assert not np.array_equal(moving[0], moving[1])
    bright = [int((cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) >= 215).sum()) for f in moving]
    assert bright[1] > bright[0]
