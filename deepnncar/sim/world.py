"""The simulated world: car + track + camera + Pi temperature, with the paper's human supervisor.

Pure and in-process: time advances only through `step(dt)`. The real-time world process drives it from the system
monotonic clock (pass `t0_us`); lockstep runs call it directly.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from deepnncar.sim.latency import CaptureQueue
from deepnncar.sim.params import SimParams
from deepnncar.sim.render import Renderer
from deepnncar.sim.thermal import Thermal
from deepnncar.sim.track import CurveDirection, Segment, Track
from deepnncar.sim.vehicle import Vehicle


class _Pose(NamedTuple):
    time_us: int
    x: float  # rear axle
    y: float
    heading: float
    speed: float
    steer_deg: float  # wheel angle (the yaw rate for motion blur follows from it)


MAX_QUEUED_AGE_S = 1.5  # poses kept for the capture queue: 6 cycles of the slowest logged T_R (190 ms) and more
WRINKLE_STREAM = 0x3A7  # the wrinkles' own random stream (same seed), apart from the camera's noise


class _PipelineTime(Protocol):
    def next_s(self) -> float: ...


@dataclass(frozen=True)
class GroundTruth:
    time_s: float  # world clock (time_us / 1e6)
    x: float  # car centre, m, tarp coordinates
    y: float
    heading: float  # rad, CCW from +x
    speed_mps: float
    steering_deg: float  # actual servo angle, paper convention (+ = right)
    s: float  # arc length from the start line (m)
    lateral_offset_m: float  # + = left of the centerline
    segment: Segment
    curve_direction: CurveDirection | None
    laps: int
    out_of_track: int  # count of out-of-track events so far
    interventions: int  # count of stall interventions so far
    distance_m: float  # travelled in total
    temperature_c: float  # simulated Pi SoC temperature


class World:
    def __init__(self, track: Track, params: SimParams, seed: int, t0_us: int = 0) -> None:
        self.params = params
        self.track = track if track.segment_params == params.segment else track.with_segment_params(params.segment)
        self._rng = np.random.default_rng(seed)
        # the pack's charge differs from run to run; the seed draws it
        self.vehicle = Vehicle(
            params.vehicle,
            battery_v=float(self._rng.uniform(*params.vehicle.battery_v_range)),
            rng=np.random.default_rng([seed, WRINKLE_STREAM]),
        )
        self._renderer: Renderer | None = None  # built on the first render(): physics-only runs skip it
        wp = params.world
        t0_c = wp.cpu_temp0_c if wp.cpu_temp0_c is not None else params.thermal.steady_state_c(0.0)
        self.thermal = Thermal(params.thermal, t0_c)
        # poses of the last frame_age_s (one per physics sub-step), so a frame can show the car as it was
        self._queue = (
            CaptureQueue(wp.capture_buffers, camera_thread=wp.capture_path == "actors")
            if wp.frame_age_model == "capture_queue"
            else None
        )
        kept_s = wp.frame_age_s if self._queue is None else wp.capture_base_s + MAX_QUEUED_AGE_S
        self._history: deque[_Pose] = deque(maxlen=int(kept_s / wp.max_substep_s) + 3)
        self._t0_us = int(t0_us)
        self.last_frame_age_s: float | None = None  # the age charged to the last frame rendered
        self._elapsed_us = 0
        self._cpu_load = 0.0
        self._out_of_track = 0
        self._interventions = 0
        self._distance = 0.0
        self._wheel_distance = 0.0  # since the last tachometer pulse
        self.reset()

    # ---- clock ----------------------------------------------------------------------------------------------------
    @property
    def time_us(self) -> int:
        return self._t0_us + self._elapsed_us

    @property
    def time_s(self) -> float:
        return self.time_us / 1e6

    @property
    def elapsed_s(self) -> float:
        """Seconds simulated since the world was made (the capture queue's clock)."""
        return self._elapsed_us / 1e6

    @property
    def renderer(self) -> Renderer:
        if self._renderer is None:
            self._renderer = Renderer(self.track, self.params.render)
        return self._renderer

    def prepare_camera(self) -> None:
        """Build the renderer now rather than in the first render(): its maps take about 0.2 s, which a real-time
        run would otherwise pay inside its first frame. Draws nothing from the world's random stream."""
        self._renderer = self.renderer

    @property
    def temperature_c(self) -> float:
        return self.thermal.temperature_c

    # ---- control --------------------------------------------------------------------------------------------------
    def reset(self, s: float | None = None) -> None:
        """Place the car on the centerline at arc length s (default: the start line), heading along it, stopped.
        Counters (laps, out-of-track, interventions, distance) restart from zero."""
        s0 = self.track.wrap(0.0 if s is None else s)
        x, y, heading = self.track.pose_at(s0)
        self.vehicle.place(x, y, heading, 0.0)
        self.vehicle.state.steer_deg = 0.0
        self.vehicle.state.servo_deg = 0.0
        self.vehicle.state.wrinkle_deg = 0.0
        self.vehicle.set_pwm(15.0, 15.0)
        self._s = s0
        self._progress = s0  # unwrapped forward progress from the start line
        self._laps = 0
        self._out_of_track = 0
        self._interventions = 0
        self._distance = 0.0
        self._stopped_us = 0
        self._grace_until_us = self._elapsed_us + int(self.params.world.stall_grace_s * 1e6)
        self._lateral = 0.0
        self._restart_history()

    def apply_pwm(self, steering_duty: float, throttle_duty: float) -> None:
        """Targets for the servo and the motor (duty-cycle percent, as on the car's GPIO)."""
        self.vehicle.set_pwm(steering_duty, throttle_duty)

    def set_cpu_load(self, load: float) -> None:
        """CPU load in [0, 1] that heats the simulated Pi from now on."""
        self._cpu_load = min(max(float(load), 0.0), 1.0)

    def step(self, dt: float) -> list[int]:
        """Advance dt seconds; returns the tachometer pulse ticks (µs, world clock) that fell in this step."""
        total_us = max(0, round(dt * 1e6))
        max_us = max(1, int(self.params.world.max_substep_s * 1e6))
        ticks: list[int] = []
        done = 0
        while done < total_us:
            sub = min(max_us, total_us - done)
            self._substep(sub, ticks)
            done += sub
        self.thermal.step(total_us / 1e6, self._cpu_load)
        return ticks

    def render(self, age_s: float | None = None) -> np.ndarray:
        """The camera frame handed out now: it shows the car as it was frame_age_s ago, or as old as the camera
        path makes it (frame_age_model capture_queue: this call is a cycle's start), or since it was last placed,
        if that is more recent: the supervisor lifting the car is seen at once. With `age_s` the caller has charged
        the camera path itself (direct_read_age_s, or a QueuedFrameAges at the camera's rate) and the frame is
        that old."""
        self.last_frame_age_s = self.next_frame_age_s() if age_s is None else age_s
        pose = self.camera_pose(self.last_frame_age_s)
        yaw_rate = pose.speed * self.vehicle.curvature(pose.speed, pose.steer_deg)
        return self.renderer.render(pose.x, pose.y, pose.heading, pose.speed, yaw_rate, self._rng)

    @property
    def queues_frames(self) -> bool:
        """frame_age_model capture_queue: each pipeline cycle takes the frame the paper's camera path holds for it."""
        return self._queue is not None

    def take_frame(self) -> tuple[float, float]:
        """A pipeline cycle starts now: (the age its frame will have when the cycle can start, how long it waits
        for that frame: more than 0 only when the camera has none ready). The constant model: (frame_age_s, 0)."""
        wp = self.params.world
        if self._queue is None:
            return wp.frame_age_s, 0.0
        now = self._elapsed_us / 1e6
        captured, start = self._queue.take(now)
        return wp.capture_base_s + min(max(start - captured, 0.0), MAX_QUEUED_AGE_S), max(start - now, 0.0)

    def next_frame_age_s(self) -> float:
        """How old the frame handed out now is; with the capture queue, each call is one pipeline cycle (one that
        cannot wait: a frame not there yet counts as the newest there is)."""
        wp = self.params.world
        if self._queue is None:
            return wp.frame_age_s
        now = self._elapsed_us / 1e6
        captured, _ = self._queue.take(now)
        return wp.capture_base_s + min(max(now - captured, 0.0), MAX_QUEUED_AGE_S)

    def direct_read_age_s(self) -> float:
        """How old a frame is for a loop that reads the camera itself, as the authors' data-collection mode did
        (`Webcam.py`, mode 1: no camera thread, no one-slot queue, the driver's buffers drained at the camera's
        rate; docs/simulator.md "Latency"): the exposure and the transfer, capture_base_s; frame_age_s for the
        constant model, which charges every frame the same age."""
        wp = self.params.world
        return wp.frame_age_s if self._queue is None else wp.capture_base_s

    def camera_pose(self, age_s: float | None = None) -> _Pose:
        """The newest recorded pose at least age_s (default frame_age_s) old, else the oldest one kept."""
        age = self.params.world.frame_age_s if age_s is None else age_s
        want_us = self.time_us - round(age * 1e6)
        chosen = self._history[0]
        for pose in reversed(self._history):
            if pose.time_us <= want_us:
                chosen = pose
                break
        return chosen

    def truth(self) -> GroundTruth:
        st = self.vehicle.state
        x, y = self.vehicle.centre
        return GroundTruth(
            time_s=self.time_s,
            x=x,
            y=y,
            heading=st.heading,
            speed_mps=st.speed,
            steering_deg=st.steer_deg,
            s=self._s,
            lateral_offset_m=self._lateral,
            segment=self.track.segment_at(self._s),
            curve_direction=self.track.curve_direction_at(self._s),
            laps=self._laps,
            out_of_track=self._out_of_track,
            interventions=self._interventions,
            distance_m=self._distance,
            temperature_c=self.thermal.temperature_c,
        )

    # ---- internals ------------------------------------------------------------------------------------------------
    def _substep(self, sub_us: int, ticks: list[int]) -> None:
        dt = sub_us / 1e6
        start_us = self.time_us
        dist = self.vehicle.step(dt)
        self._elapsed_us += sub_us
        self._record_pose()
        self._distance += dist
        self._tachometer(dist, start_us, sub_us, ticks)
        self._track_progress()
        half = self.track.half_outer_width
        if abs(self._lateral) > half:
            self._out_of_track += 1
            self._respawn()
        self._watch_stall(sub_us)

    def _tachometer(self, dist: float, start_us: int, sub_us: int, ticks: list[int]) -> None:
        """One pulse per wheel revolution; its time interpolated within the sub-step."""
        per = self.params.vehicle.metres_per_pulse
        before = self._wheel_distance
        self._wheel_distance += dist
        while self._wheel_distance >= per:
            self._wheel_distance -= per
            frac = (per - before) / dist if dist > 0 else 1.0
            ticks.append(start_us + round(min(max(frac, 0.0), 1.0) * sub_us))
            before -= per

    def _track_progress(self) -> None:
        x, y = self.vehicle.centre
        tp = self.track.project(x, y, s_hint=self._s)
        length = self.track.length_m
        ds = (tp.s - self._s + length / 2) % length - length / 2
        self._advance(ds)
        self._s = tp.s
        self._lateral = tp.lateral_offset

    def _advance(self, ds: float) -> None:
        """Forward progress; a lap counts once each time progress reaches a new multiple of the track length."""
        self._progress += ds
        laps_now = math.floor(self._progress / self.track.length_m)
        if laps_now > self._laps:
            self._laps = laps_now

    def _respawn(self) -> None:
        """The supervisor puts the car on the centerline a little ahead, facing along the track, stopped."""
        ahead = self.params.world.respawn_ahead_m
        s_new = self.track.wrap(self._s + ahead)
        self._advance(ahead)
        x, y, heading = self.track.pose_at(s_new)
        self.vehicle.place(x, y, heading, 0.0)
        self._s = s_new
        self._lateral = 0.0
        self._stopped_us = 0
        self._restart_history()

    def _record_pose(self) -> None:
        st = self.vehicle.state
        self._history.append(_Pose(self.time_us, st.x, st.y, st.heading, st.speed, self.vehicle.effective_steer_deg))

    def _restart_history(self) -> None:
        self._history.clear()
        self._record_pose()

    def _watch_stall(self, sub_us: int) -> None:
        wp = self.params.world
        stopped = self.vehicle.state.speed < wp.stall_speed_mps and self.vehicle.target_speed == 0.0
        if not stopped or self._elapsed_us < self._grace_until_us:
            self._stopped_us = 0
            return
        self._stopped_us += sub_us
        if self._stopped_us >= int(wp.stall_timeout_s * 1e6):
            self._interventions += 1
            self._respawn()


class CameraRateFrameAges:
    """Frame ages for a caller that renders at the camera's rate while the pipeline runs cycles of its own, as the
    real-time world actor does (`deepnncar up --hal sim`): with frame_age_model capture_queue, cycles of T_R drawn
    from `pipeline_time` (the strategy's, as the lockstep's and `--hold-pipeline-time`'s) start one after another,
    each takes its frame from the world's capture queue, and a frame rendered now is as old as the current cycle's.
    With the constant model, every frame is frame_age_s old."""

    def __init__(self, world: World, pipeline_time: _PipelineTime) -> None:
        self._world = world
        self._pipeline_time = pipeline_time
        self._next_cycle_s = 0.0  # on the world's elapsed clock
        self._age_s = world.params.world.frame_age_s

    def age_s(self) -> float:
        """The age of the frame rendered now; starts the pipeline's cycles that are due."""
        world = self._world
        if world.params.world.frame_age_model == "constant":
            return world.params.world.frame_age_s
        now = world.elapsed_s
        while self._next_cycle_s <= now:
            self._age_s = world.next_frame_age_s()
            self._next_cycle_s = max(self._next_cycle_s + self._pipeline_time.next_s(), now)
        return self._age_s
