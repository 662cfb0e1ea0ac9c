"""The webcam model: lens, vignetting, bumper, glare in the lane detector's rows, blur, the texture cache's key."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from deepnncar.lab import camera_compare
from deepnncar.lane_detection import LaneDetectionParams
from deepnncar.paths import tracks_dir
from deepnncar.sim import camera
from deepnncar.sim.params import TEXTURE_FIELDS, RenderParams
from deepnncar.sim.render import Renderer, _bumper_mask, _shade_map
from deepnncar.sim.track import load_track

FAST = {"texture_m_per_px": 0.01, "floor_margin_m": 1.0}


def off_axis_point(theta: float, phi: float, dist: float = 1.0) -> np.ndarray:
    """Camera-frame point theta off the optical axis, at azimuth phi around it (0 = towards +x, image right)."""
    return np.array(
        [dist * math.sin(theta) * math.cos(phi), dist * math.sin(theta) * math.sin(phi), dist * math.cos(theta)]
    )


@pytest.mark.parametrize("theta_deg,phi_deg", [(10, 0), (35, 90), (50, 210), (58, 320)])
def test_equidistant_fisheye_puts_a_point_at_f_theta(theta_deg: float, phi_deg: float) -> None:
    p = RenderParams()  # the default lens: equidistant fisheye, r = f * theta
    theta, phi = math.radians(theta_deg), math.radians(phi_deg)
    f = camera.focal_px(p)
    assert f == pytest.approx(160 / math.radians(p.hfov_deg / 2))
    cam_pt = off_axis_point(theta, phi)
    car_pt = np.stack([cam_pt[2], -cam_pt[0], -cam_pt[1]])  # unpitched: camera z = forward, x = -left, y = -up
    unpitched = p.model_copy(update={"mount_pitch_deg": 0.0})
    u, v = camera.project_car_points(unpitched, car_pt[None])[0]
    assert (u, v) == pytest.approx((160 + f * theta * math.cos(phi), 120 + f * theta * math.sin(phi)), abs=1e-6)
    ray = camera.pixel_rays(unpitched, np.array([u]), np.array([v]))[0]  # and back: the ray through that pixel
    assert ray == pytest.approx(cam_pt, abs=1e-7)


def test_pinhole_option_is_distortion_free() -> None:
    p = RenderParams(lens="pinhole", hfov_deg=90.0, mount_pitch_deg=0.0)
    f = camera.focal_px(p)
    assert f == pytest.approx(160.0)
    u, v = camera.project_car_points(p, np.array([[1.0, -math.tan(math.radians(30)), 0.0]]))[0]
    assert (u, v) == pytest.approx((160 + f * math.tan(math.radians(30)), 120.0), abs=1e-6)


def test_distortion_coefficients_follow_kannala_brandt() -> None:
    k = (-0.05, 0.01, 0.0, 0.0)
    p = RenderParams(distortion=k, mount_pitch_deg=0.0)
    theta = math.radians(40)
    theta_d = theta * (1 + k[0] * theta**2 + k[1] * theta**4)
    u, _ = camera.project_car_points(p, np.array([[math.cos(theta), -math.sin(theta), 0.0]]))[0]
    assert u == pytest.approx(160 + camera.focal_px(p) * theta_d, abs=1e-6)


def test_floor_point_of_a_projected_floor_point_is_that_point() -> None:
    p = RenderParams()
    pts = np.array([[0.3, 0.1, -p.mount_height_m], [0.8, -0.35, -p.mount_height_m], [1.5, 0.35, -p.mount_height_m]])
    uv = camera.project_car_points(p, pts)
    fwd, left, sees = camera.floor_points(p, uv[:, 0], uv[:, 1])
    assert sees.all()
    assert np.stack([fwd, left], axis=1) == pytest.approx(pts[:, :2], abs=1e-6)


def test_the_frame_looks_steeply_down() -> None:
    p = RenderParams()
    assert camera.ground_distance_at_row(p, 0.5) < 3.0  # even the top row sees the floor near the tarp, no horizon
    assert camera.ground_distance_at_row(p, 160.0) < 0.15  # the LD's ROI rows look just ahead of the bumper


def test_vignetting_darkens_the_corners() -> None:
    p = RenderParams()
    shade = _shade_map(p)
    assert shade is not None
    assert shade[120, 160, 0] == pytest.approx(1.0, abs=1e-3)
    assert shade[0, 0, 0] < 0.4 and shade[239, 319, 0] < 0.4
    assert shade[120, 10, 0] > 0.9  # the left and right edges mid-height are still lit
    assert _shade_map(p.model_copy(update={"vignette_sharpness": 0.0})) is None
    # and in a rendered frame
    track = load_track(tracks_dir() / "track1.yaml")
    r = Renderer(track, RenderParams(**FAST))
    x, y, h = track.pose_at(2.0)
    frame = cv2.cvtColor(r.render(x, y, h, 0.0, 0.0, np.random.default_rng(0)), cv2.COLOR_BGR2GRAY)
    assert frame[:12, :12].mean() < 0.5 * frame[100:140, 140:180].mean()


def test_bumper_shows_in_the_bottom_rows_only() -> None:
    mask = _bumper_mask(RenderParams())
    assert mask is not None
    rows = np.flatnonzero(mask.any(axis=1))
    assert rows.min() > 180 and rows.max() > 225  # the real frame shows it in rows 218-235
    assert _bumper_mask(RenderParams(bumper_box_m=None)) is None
    assert _bumper_mask(RenderParams(bumper_box_m=(-0.6, -0.5, -0.1, 0.1, 0.1, 0.2))) is None  # behind, above


def _pose_render(params: RenderParams):
    track = load_track(tracks_dir() / f"{camera_compare.DEFAULT_POSE.track}.yaml")
    lit, bare = Renderer(track, params), Renderer(track, params.model_copy(update={"glare_gain": 0.0}))
    return camera_compare.pose_renderer(track, camera_compare.DEFAULT_POSE, lit, bare, wheelbase_m=0.335)


def test_glare_adds_bright_pixels_in_the_roi_rows_and_blur_lowers_the_laplacian() -> None:
    ld = LaneDetectionParams()
    sim, _ = camera_compare.sim_stats(_pose_render(RenderParams(**FAST)), ld, 0.65)
    assert sim["bright_roi_glare"] > 0.002  # glints the lane detector's mask keeps, besides the tape
    assert sim["bright_roi_tape"] > 0.0
    assert sim["bright_roi"] == pytest.approx(sim["bright_roi_tape"] + sim["bright_roi_glare"])
    assert sim["laplacian_var_moving"] < 0.6 * sim["laplacian_var"]
    no_glare, _ = camera_compare.sim_stats(_pose_render(RenderParams(**dict(FAST, glare_gain=0.0))), ld, 0.65)
    assert no_glare["bright_roi_glare"] == 0.0


def test_photometry_of_known_frames() -> None:
    ld = LaneDetectionParams()
    frame = np.zeros((240, 320, 3), np.uint8)
    frame[:, :] = (200, 100, 50)  # HSV V 200, S 191
    frame[:66] = (0, 0, 255)  # the overlay rows are left out
    stats = camera_compare.photometry(frame)
    assert stats["v_mean"] == pytest.approx(200.0) and stats["s_mean"] == pytest.approx(191.0, abs=1)
    assert stats["laplacian_var"] == pytest.approx(0.0)
    frame[:, :160] = 255  # the left half bright: 100 of the squashed frame's 200 columns
    assert camera_compare.bright_fraction(frame, ld) == pytest.approx(0.5)
    tapes = camera_compare.tape_components(frame, ld)
    assert tapes[0]["col_first"] == 0 and tapes[0]["row_first"] == 19 and tapes[0]["row_last"] == 65


def test_texture_key_holds_every_render_field_the_builder_reads(monkeypatch, tmp_path) -> None:
    from deepnncar.sim import render as render_mod

    monkeypatch.setenv("DEEPNNCAR_CACHE", str(tmp_path))
    read: set[str] = set()

    class Spy:
        def __init__(self, params: RenderParams) -> None:
            object.__setattr__(self, "_p", params)

        def __getattr__(self, name: str):
            read.add(name)
            return getattr(object.__getattribute__(self, "_p"), name)

    track = load_track(tracks_dir() / "track2.yaml")
    p = RenderParams(**FAST)
    render_mod._build_texture(track, Spy(p), np.zeros((0, 3)), 1.0, np.random.default_rng(0))
    assert read and read <= set(TEXTURE_FIELDS)
    # a per-frame field does not rebuild the texture, a texture field does
    render_mod.cached_texture(track, p, np.zeros((0, 3)), 1.0, 0)
    render_mod.cached_texture(track, p.model_copy(update={"glare_gain": 0.3}), np.zeros((0, 3)), 1.0, 0)
    assert len(list((tmp_path / "textures").glob("*.npz"))) == 1
    render_mod.cached_texture(track, p.model_copy(update={"tarp_bgr": (80.0, 60.0, 30.0)}), np.zeros((0, 3)), 1.0, 0)
    assert len(list((tmp_path / "textures").glob("*.npz"))) == 2


def test_forward_motion_blurs_the_near_floor_more_than_the_far_floor() -> None:
    from deepnncar.sim.render import _motion_blur

    g = Renderer(load_track(tracks_dir() / "track1.yaml"), RenderParams(**FAST)).geometry
    assert g.blur_px_per_m[200] > 5 * g.blur_px_per_m[20]  # image motion per metre, near vs far floor
    img = np.zeros((240, 320, 3), np.uint8)
    img[20, 50] = img[200, 150] = 255
    ky = np.where(np.arange(240) < 120, 3, 9)
    out = _motion_blur(img, 1, ky)
    assert np.count_nonzero(out[:120, 50, 0]) == 3 and np.count_nonzero(out[120:, 150, 0]) == 9
    assert np.count_nonzero(_motion_blur(img, 5, ky)[20, :, 0]) == 5  # and the yaw's blur along the rows


def test_camera_compare_command_writes_the_table_and_rejects_bad_input(tmp_path, capsys) -> None:
    import json

    from deepnncar.cli import main

    out = tmp_path / "cc.json"
    assert main(["camera-compare", "--set", "sim.render.texture_m_per_px=0.01", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["goals"]) == {"v_mean", "s_mean", "bright_roi", "laplacian_var"}
    assert result["real"]["v_mean"] == pytest.approx(106.6, abs=0.1)  # frame0, below the overlay rows
    assert result["sim"]["laplacian_var_moving"] < result["sim"]["laplacian_var"]
    capsys.readouterr()
    assert main(["camera-compare", "--reference", str(tmp_path / "none")]) == 2
    assert main(["camera-compare", "--s", "99"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "frame0.png" in err[0] and "--s" in err[1]
