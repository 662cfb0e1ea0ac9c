"""Collect LEC training data in the simulator, in-process and in lockstep at the camera's 30 Hz.

Two drivers. `human` (the default) is a person at the desk client (deepnncar.sim.human: reaction delay, a lagging,
wobbling thumb, the stick's dead zone, an uneven trigger); the label is what their stick commanded, as the paper's
data was labelled, and their own delay and wobble take the car off the centreline. `expert` is the pure-pursuit
expert, which drives from ground truth: now and then the car perturbs itself with a short steering offset so the
data shows the car off the centreline and the expert's correction; its recorded label is always the expert's
steering for that frame, never the perturbed command. The set speed changes every few seconds within `speeds`, and
the recorded speed is what the opto-coupler measures (deepnncar.speed.SpeedEstimator on the simulated pulses), as
the LEC sees it on the car. After an out-of-track event the world's supervisor puts the car back (counted in the log).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from tqdm import tqdm

from deepnncar.actuation import ActuationParams
from deepnncar.errors import UserError
from deepnncar.lec.dataset import DatasetRecorder
from deepnncar.speed import SpeedEstimator
from deepnncar.units import throttle_mps_to_duty

TICK_WRAP = 1 << 32


class CollectParams(BaseModel):
    """How the expert's demonstrations are varied."""

    model_config = ConfigDict(extra="forbid")
    frame_rate_hz: float = Field(30.0, gt=0, le=240, description="camera rate (paper 'Sensors': 30 FPS)")
    speed_hold_s: tuple[float, float] = Field((3.0, 8.0), description="each set speed is held this long (uniform)")
    perturb_rate_hz: float = Field(0.25, ge=0, le=10, description="perturbations started per second (Poisson)")
    perturb_duration_s: tuple[float, float] = Field((0.3, 0.8), description="length of one perturbation (uniform)")
    perturb_offset_duty: tuple[float, float] = Field((1.5, 4.0), description="|steering offset| added, duty %")
    random_start: bool = Field(True, description="start each track at a random place on its centreline")
    debounce_us: int = Field(5000, ge=0, description="opto-coupler debounce")
    speed_timeout_s: float = Field(1.0, gt=0, description="speed 0 after this long without a pulse (original code)")


def _split_frames(frames: int, n_tracks: int) -> list[int]:
    base, extra = divmod(frames, n_tracks)
    return [base + (1 if i < extra else 0) for i in range(n_tracks)]


class _Driver:
    """The expert plus the perturbation and speed schedule (randomness only from rng)."""

    def __init__(
        self,
        expert: Any,
        params: CollectParams,
        speeds: tuple[float, float],
        curve: Sequence[Any],
        steering_range: tuple[float, float],
        rng: np.random.Generator,
    ) -> None:
        self.expert = expert
        self.p = params
        self.speeds = speeds
        self.curve = curve
        self.steering_range = steering_range
        self.rng = rng
        self.target_mps = 0.0
        self.next_speed_change_s = -1.0
        self.perturb_until_s = -1.0
        self.offset = 0.0

    def throttle_duty(self, t: float) -> float:
        if t >= self.next_speed_change_s:
            self.target_mps = float(self.rng.uniform(*self.speeds))
            self.next_speed_change_s = t + float(self.rng.uniform(*self.p.speed_hold_s))
        return throttle_mps_to_duty(self.target_mps, self.curve)

    def commands(self, truth: Any, dt: float) -> tuple[float, float, bool]:
        """(expert label, steering to apply, perturbed?) for this frame."""
        label = float(self.expert.steering_duty(truth))
        t = truth.time_s
        if t >= self.perturb_until_s and self.rng.random() < self.p.perturb_rate_hz * dt:
            self.perturb_until_s = t + float(self.rng.uniform(*self.p.perturb_duration_s))
            self.offset = float(self.rng.uniform(*self.p.perturb_offset_duty)) * float(self.rng.choice([-1.0, 1.0]))
        perturbed = t < self.perturb_until_s
        lo, hi = self.steering_range
        applied = min(hi, max(lo, label + self.offset)) if perturbed else label
        return label, applied, perturbed


class _HumanAtDesk:
    """deepnncar.sim.human.HumanDriver behind the _Driver interface: label = applied = the stick's command."""

    def __init__(self, human: Any, curve: Sequence[Any], dt: float) -> None:
        self.human = human
        self.curve = curve
        self.dt = dt

    def throttle_duty(self, t: float) -> float:
        return throttle_mps_to_duty(self.human.speed_mps(t, self.dt), self.curve)

    def commands(self, truth: Any, dt: float) -> tuple[float, float, bool]:
        stick = float(self.human.steering_duty(truth, dt))
        return stick, stick, False


DRIVERS = ("human", "expert")


def collect(
    tracks: Sequence[str | Path],
    frames: int,
    out_dir: str | Path,
    seed: int = 0,
    speeds: tuple[float, float] = (0.25, 0.65),
    progress: bool = True,
    params: CollectParams | None = None,
    sim_params: Any = None,
    actuation: ActuationParams | None = None,
    make_speed_estimator: Callable[[], SpeedEstimator] | None = None,
    log: Callable[[str], None] = print,
    driver: str = "human",
    human: Any = None,
) -> int:
    """Record `frames` frames split evenly over `tracks` (track file paths) into out_dir; returns records written.

    out_dir may be new, empty, or an existing dataset of our format (appended to); anything else is refused.
    """
    from deepnncar.sim.expert import ExpertParams, PurePursuitExpert
    from deepnncar.sim.human import HumanDriver, HumanParams
    from deepnncar.sim.params import SimParams
    from deepnncar.sim.track import load_track
    from deepnncar.sim.world import World

    params = params or CollectParams()
    actuation = actuation or ActuationParams()
    if driver not in DRIVERS:
        raise UserError("--driver", f"must be one of {', '.join(DRIVERS)}, got {driver!r}")
    if frames < 1:
        raise UserError("collect", f"--frames must be >= 1, got {frames}")
    if not tracks:
        raise UserError("collect", "no track given")
    lo, hi = speeds
    if not 0.0 < lo <= hi <= 1.0:
        raise UserError("collect", f"speeds must satisfy 0 < low <= high <= 1 m/s, got {speeds}")
    loaded = [load_track(Path(t)) for t in tracks]  # fail on a bad track before writing anything
    sim_params = sim_params if sim_params is not None else SimParams()
    vehicle = sim_params.vehicle
    curve = vehicle.throttle_curve  # the simulated motor's map from set speed to duty
    if make_speed_estimator is None:

        def make_speed_estimator() -> SpeedEstimator:
            return SpeedEstimator(
                vehicle.wheel_diameter_m, vehicle.pulses_per_rev, params.debounce_us, params.speed_timeout_s
            )

    rng = np.random.default_rng(seed)
    dt = 1.0 / params.frame_rate_hz
    written = 0
    with DatasetRecorder(out_dir) as recorder, tqdm(total=frames, desc="collect", disable=not progress) as bar:
        start_count = recorder.count
        for k, (track, n_frames) in enumerate(zip(loaded, _split_frames(frames, len(loaded)), strict=True)):
            world = World(track, sim_params, seed=seed + k)
            world.reset(s=float(rng.uniform(0.0, track.length_m)) if params.random_start else None)
            if driver == "human":
                person = HumanDriver(
                    track,
                    human or HumanParams(),
                    ExpertParams(vehicle=vehicle),
                    speeds,
                    actuation.steering_duty_range,
                    rng,
                )
                driving: Any = _HumanAtDesk(person, curve, dt)
            else:
                expert = PurePursuitExpert(track, ExpertParams(vehicle=vehicle))
                driving = _Driver(expert, params, speeds, curve, actuation.steering_duty_range, rng)
            estimator = make_speed_estimator()
            for _ in range(n_frames):
                truth = world.truth()
                image = world.render(world.direct_read_age_s())  # collection reads the camera directly
                speed_mps = estimator.speed_mps(int(world.time_us) % TICK_WRAP)
                throttle = driving.throttle_duty(truth.time_s)
                label, applied, perturbed = driving.commands(truth, dt)
                recorder.write(
                    image,
                    label,
                    throttle,
                    speed_mps,
                    truth.time_s,
                    track=track.name,
                    truth_speed_mps=float(truth.speed_mps),
                    lateral_offset_m=float(truth.lateral_offset_m),
                    segment=str(truth.segment),
                    perturbed=perturbed,
                    applied_steering_duty=applied,
                    driver=driver,
                )
                written += 1
                bar.update(1)
                world.apply_pwm(applied, throttle)
                for tick in world.step(dt):
                    estimator.on_pulse(int(tick) % TICK_WRAP)
            end = world.truth()
            log(
                f"{track.name}: {n_frames} frames, {end.out_of_track} out-of-track events, "
                f"{end.interventions} stall interventions, {end.distance_m:.1f} m driven"
            )
        log(f"{out_dir}: {recorder.count} records ({recorder.count - start_count} new)")
    return written
