"""Parameters of the simulated world, in a module of their own: the config imports them, and every actor reads the
config, so this must not pull in OpenCV or SciPy (the renderer and the track splines need those)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from deepnncar.sim.thermal import ThermalParams
from deepnncar.sim.vehicle import VehicleParams

DEFAULT_LIGHTS: tuple[tuple[float, float, float], ...] = tuple(
    (x, y, 2.7) for x in (-1.2, 1.5, 4.2) for y in (-1.6, 1.8, 5.2)
)  # a 3x3 grid of ceiling lamps over the lab, 2.7 m up, tarp coordinates (m)


class RenderParams(BaseModel):
    """The webcam, the tarp's look and the lab's lamps. Values measured on the real DeepNNCar's frame (scope-lab-vu/
    deep-nn-car) are marked 'frame0'; how each was read off it is in docs/simulator.md ("The camera")."""

    model_config = ConfigDict(extra="forbid")

    width: int = Field(320, ge=16, le=1920, description="image width (px), webcam 320x240, section 'DeepNNCar'")
    height: int = Field(240, ge=16, le=1080, description="image height (px)")
    lens: Literal["fisheye", "pinhole"] = Field(
        "fisheye", description="lens model: OpenCV's Kannala-Brandt fisheye, or distortion-free (docs/simulator.md)"
    )
    distortion: tuple[float, float, float, float] = Field(
        (0.0, 0.0, 0.0, 0.0), description="fisheye k1..k4 (all 0 = equidistant, r = f * theta)"
    )
    hfov_deg: float = Field(120.0, gt=10.0, lt=170.0, description="horizontal field of view across the width (deg)")
    mount_height_m: float = Field(0.22, gt=0.02, le=2.0, description="lens height above the floor (m)")
    mount_pitch_deg: float = Field(52.0, ge=0.0, lt=89.0, description="optical axis below horizontal (deg)")
    mount_forward_m: float = Field(0.30, ge=-0.5, le=1.0, description="camera ahead of the rear axle (m)")
    bumper_box_m: tuple[float, float, float, float, float, float] | None = Field(
        (-0.015, 0.0, -0.10, 0.16, -0.19, -0.17),
        description="the front bumper as a box relative to the lens: forward, left, up ranges (m); None = none",
    )
    bumper_bgr: tuple[float, float, float] = Field((28.0, 30.0, 34.0), description="bumper colour as imaged")
    vignette_radius_px: float = Field(
        193.0, gt=0.0, le=4000.0, description="radius where the image circle's illumination has halved (px), frame0"
    )
    vignette_sharpness: float = Field(46.0, ge=0.0, le=100.0, description="how fast it falls there (0 = none), frame0")
    exposure_gain: float = Field(1.0, gt=0.0, le=10.0, description="scales everything the sensor sees")
    tarp_bgr: tuple[float, float, float] = Field((75.0, 60.0, 34.0), description="blue tarp as imaged, frame0")
    tape_bgr: tuple[float, float, float] = Field((192.0, 215.0, 222.0), description="white tape as imaged, frame0")
    floor_bgr: tuple[float, float, float] = Field((40.0, 52.0, 70.0), description="lab floor as imaged")
    lamp_bgr: tuple[float, float, float] = Field(
        (0.80, 0.95, 1.0), description="colour of the lamps' glare (frame0: warm white)"
    )
    texture_m_per_px: float = Field(0.005, gt=0.0005, le=0.05, description="tarp texture resolution (m/px)")
    floor_margin_m: float = Field(2.0, ge=0.0, le=20.0, description="lab floor drawn around the tarp (m)")
    wall_distance_m: float = Field(5.0, gt=0.5, le=50.0, description="ground farther than this shows the lab wall")
    exposure_s: float = Field(0.03, ge=0.0, le=0.2, description="exposure time for motion blur (s)")
    clip_order: Literal["before_blur", "after_blur"] = Field(
        "before_blur",
        description="where the 8-bit clip falls against the exposure's motion blur: before_blur (the fifth pass's "
        "world: glare clipped at 255, then smeared, so a moving glint dims) or after_blur (as a sensor does: light "
        "integrated over the exposure, then clipped, so an over-exposed glint smears into a saturated streak); "
        "docs/simulator.md 'Sixth pass'",
    )
    noise_sigma: float = Field(1.0, ge=0.0, le=50.0, description="sensor noise std dev (grey levels), frame0")
    sharpen_amount: float = Field(
        0.5, ge=0.0, le=5.0, description="the webcam's own unsharp mask (frame0: dark halos at the tape's edges)"
    )
    lights: tuple[tuple[float, float, float], ...] = Field(
        DEFAULT_LIGHTS, description="ceiling lamps [x, y, z] in tarp coordinates (m); a track file may override"
    )
    glare_gain: float = Field(1.0, ge=0.0, le=10.0, description="specular glare strength (1 = can wash out tape)")
    glare_shininess: float = Field(150.0, ge=1.0, le=10_000.0, description="specular lobe exponent of the tarp")
    crinkle_slope: float = Field(
        0.30, ge=0.0, le=2.0, description="rms slope of the tarp's small crinkles at wrinkle_strength 1"
    )
    crinkle_cell_m: float = Field(0.05, gt=0.005, le=1.0, description="size of the crinkles (m)")
    light_unevenness: float = Field(0.12, ge=0.0, le=0.5, description="relative spread of the diffuse light")
    wrinkle_strength: float = Field(1.0, ge=0.0, le=5.0, description="wrinkle shading and crease strength")
    glare_downsample: int = Field(4, ge=1, le=16, description="glare is computed on a grid this much coarser")


# What _build_texture reads: the texture cache's key (deepnncar.sim.render.cached_texture) holds these, and a test
# checks the list against what the builder actually touches.
TEXTURE_FIELDS = (
    "texture_m_per_px",
    "floor_margin_m",
    "tarp_bgr",
    "tape_bgr",
    "floor_bgr",
    "light_unevenness",
    "crinkle_slope",
    "crinkle_cell_m",
)


class SegmentParams(BaseModel):
    """How ground truth labels the track into the paper's three segments (paper section 'Fixed and Dynamic Weights')."""

    model_config = ConfigDict(extra="forbid")

    curve_curvature: float = Field(
        0.8, gt=0.0, le=5.0, description="|kappa| (1/m) above which the centerline is 'in curve' (radius < 1.25 m)"
    )
    near_before_m: float = Field(0.5, ge=0.0, le=3.0, description="distance before a curve that counts as 'near curve'")
    near_after_m: float = Field(0.2, ge=0.0, le=3.0, description="distance after a curve that counts as 'near curve'")


class WorldParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    max_substep_s: float = Field(0.005, gt=0.0, le=0.005, description="physics sub-step (s), at most 5 ms")
    respawn_ahead_m: float = Field(
        0.15, ge=0.0, le=2.0, description="the supervisor puts the car back this far ahead of where it left (m)"
    )
    stall_timeout_s: float = Field(
        2.0, gt=0.0, le=60.0, description="stopped at neutral this long -> the supervisor intervenes (s)"
    )
    stall_speed_mps: float = Field(0.02, ge=0.0, le=0.5, description="below this the car counts as stopped (m/s)")
    stall_grace_s: float = Field(
        3.0, ge=0.0, le=60.0, description="no stall check this long after reset() (the ESC arms at neutral, 0.5-2 s)"
    )
    cpu_temp0_c: float | None = Field(None, description="initial Pi temperature (°C); None = idle steady state")
    frame_age_s: float = Field(
        0.30,
        ge=0.0,
        le=0.5,
        description=(
            "camera frame age with frame_age_model constant: a frame shows the car as it was this long before the "
            "frame is handed out (exposure, USB transfer, frames queued by cv2.VideoCapture); the third pass's "
            "fitted value, docs/simulator.md 'Latency'"
        ),
    )
    frame_age_model: Literal["constant", "capture_queue"] = Field(
        "capture_queue",
        description="constant: every frame is frame_age_s old; capture_queue: each render() is a pipeline cycle's "
        "start and gets the frame the paper's car's camera path would give it (V4L2 buffers, one-slot queue, buffer "
        "actor; deepnncar/sim/latency.py CaptureQueue), plus capture_base_s",
    )
    capture_buffers: int = Field(
        5,
        ge=2,
        le=32,
        description="capture_queue: driver buffers as the model counts them, the one handed out to read() and those "
        "refilling meanwhile: 4 for OpenCV's 4 V4L2 buffers with OpenCV 4 (it holds its last one), 5 with OpenCV 3 "
        "(it copies each frame out and re-queues the buffer at once). Fitted, docs/simulator.md 'Fifth pass'",
    )
    capture_path: Literal["actors", "direct"] = Field(
        "direct",
        description="capture_queue: actors = a camera thread, the one-slot queue and the buffer actor between the "
        "driver and the pipeline (the authors' Autonomous.py); direct = the pipeline's loop reads the camera itself "
        "each cycle (the authors' single-process driving server). Not pinned by the reference data: a free "
        "parameter of the fit, docs/simulator.md 'Fifth pass'",
    )
    capture_base_s: float = Field(
        0.05, ge=0.0, le=0.2, description="exposure (half of ~30 ms) + USB transfer (~33 ms) on top, capture_queue (s)"
    )


class SimParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    vehicle: VehicleParams = Field(default_factory=VehicleParams)
    render: RenderParams = Field(default_factory=RenderParams)
    thermal: ThermalParams = Field(default_factory=ThermalParams)
    segment: SegmentParams = Field(default_factory=SegmentParams)
    world: WorldParams = Field(default_factory=WorldParams)
