"""The webcam's lens and mount: pixel <-> ray <-> floor point, for the renderer and for anyone who needs to know where
a pixel looks (the lane-detection scorer's look-ahead, the camera-compare command).

Two lens models, both from OpenCV so the maths is a well-kept library's: "fisheye" is OpenCV's Kannala-Brandt model
(`cv2.fisheye`: r = f * theta_d, theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8); with all
k = 0 it is the equidistant projection, whose barrel distortion grows with the angle off axis); "pinhole" is the
distortion-free r = f tan(theta). The focal length follows from the horizontal field of view across the frame's width.

Frames: camera x right, y down, z along the optical axis; car frame x forward, y left, z up, origin on the floor
under the lens. The camera is pitched `mount_pitch_deg` down about its x axis.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from deepnncar.sim.params import RenderParams


def _theta_d(theta: float, k: tuple[float, float, float, float]) -> float:
    t2 = theta * theta
    return theta * (1.0 + k[0] * t2 + k[1] * t2**2 + k[2] * t2**3 + k[3] * t2**4)


def focal_px(p: RenderParams) -> float:
    """Focal length (px) that puts the frame's left and right edges at +-hfov/2 off axis."""
    half = math.radians(p.hfov_deg) / 2.0
    if p.lens == "pinhole":
        return (p.width / 2.0) / math.tan(half)
    return (p.width / 2.0) / _theta_d(half, p.distortion)


def intrinsics(p: RenderParams) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV camera matrix K and distortion vector D (4 fisheye coefficients; zeros for the pinhole)."""
    f = focal_px(p)
    k = np.array([[f, 0.0, p.width / 2.0], [0.0, f, p.height / 2.0], [0.0, 0.0, 1.0]])
    d = np.array(p.distortion if p.lens == "fisheye" else (0.0, 0.0, 0.0, 0.0), dtype=np.float64).reshape(4, 1)
    return k, d


def pixel_rays(p: RenderParams, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit rays (..., 3) in the camera frame through pixel positions u, v (px, pixel centres at +0.5)."""
    k, d = intrinsics(p)
    pts = np.stack([np.asarray(u, np.float64).ravel(), np.asarray(v, np.float64).ravel()], axis=1)[:, None, :]
    if p.lens == "fisheye":
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        norm = cv2.fisheye.undistortPoints(pts, k, d, criteria=crit)[:, 0, :]
    else:
        norm = (pts[:, 0, :] - k[:2, 2]) / k[0, 0]
    rays = np.concatenate([norm, np.ones((len(norm), 1))], axis=1)
    rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)  # not /=: numpy's stubs refuse it on a union dtype
    return rays.reshape(*np.shape(u), 3)


def camera_to_car(p: RenderParams, rays_cam: np.ndarray) -> np.ndarray:
    """Rotate camera-frame vectors (..., 3) into the car frame (x forward, y left, z up)."""
    pitch = math.radians(p.mount_pitch_deg)
    cp, sp = math.cos(pitch), math.sin(pitch)
    xc, yc, zc = rays_cam[..., 0], rays_cam[..., 1], rays_cam[..., 2]
    fwd = zc * cp - yc * sp
    up = -yc * cp - zc * sp
    return np.stack([fwd, -xc, up], axis=-1)


def car_to_camera(p: RenderParams, pts_car: np.ndarray) -> np.ndarray:
    """Inverse of camera_to_car, for points (..., 3) relative to the lens."""
    pitch = math.radians(p.mount_pitch_deg)
    cp, sp = math.cos(pitch), math.sin(pitch)
    fwd, left, up = pts_car[..., 0], pts_car[..., 1], pts_car[..., 2]
    return np.stack([-left, -fwd * sp - up * cp, fwd * cp - up * sp], axis=-1)


def project_car_points(p: RenderParams, pts_car: np.ndarray) -> np.ndarray:
    """Pixel positions (N, 2) of car-frame points (N, 3) relative to the lens (all in front of it)."""
    k, d = intrinsics(p)
    cam = car_to_camera(p, np.asarray(pts_car, np.float64)).reshape(-1, 1, 3)
    zero = np.zeros(3)
    if p.lens == "fisheye":
        out, _ = cv2.fisheye.projectPoints(cam, zero, zero, k, d)
    else:
        out, _ = cv2.projectPoints(cam, zero, zero, k, np.zeros(5))
    return out.reshape(-1, 2)


def floor_points(p: RenderParams, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, left, sees_floor) of the floor point each pixel looks at, relative to the lens's foot (m).
    Rays at or above the horizon, or meeting the floor beyond wall_distance_m, are clamped to wall_distance_m."""
    car = camera_to_car(p, pixel_rays(p, u, v))
    down = -car[..., 2]
    t = np.where(down > 1e-9, p.mount_height_m / np.maximum(down, 1e-9), np.inf)
    horiz = np.hypot(car[..., 0], car[..., 1])
    sees = t * horiz <= p.wall_distance_m
    t = np.where(sees, t, p.wall_distance_m / np.maximum(horiz, 1e-9))
    return t * car[..., 0], t * car[..., 1], sees


def ground_distance_at_row(p: RenderParams, row: float) -> float:
    """How far ahead of the lens's foot (m) the frame's centre column looks at camera row `row` (px from the top)."""
    fwd, _, sees = floor_points(p, np.array([p.width / 2.0]), np.array([row]))
    return float(fwd[0]) if bool(sees[0]) else math.inf
