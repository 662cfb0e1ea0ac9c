"""A pure-pursuit driver that steers from ground truth: the 'human' for data collection in the simulator."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

from deepnncar.sim.track import Track
from deepnncar.sim.vehicle import VehicleParams
from deepnncar.sim.world import GroundTruth
from deepnncar.units import steering_deg_to_duty


class ExpertParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    lookahead_m: float = Field(0.45, gt=0.05, le=3.0, description="pure-pursuit lookahead at standstill (m)")
    lookahead_gain_s: float = Field(0.3, ge=0.0, le=5.0, description="extra lookahead per m/s of speed (s)")
    vehicle: VehicleParams = Field(default_factory=VehicleParams)


class PurePursuitExpert:
    def __init__(self, track: Track, params: ExpertParams | None = None) -> None:
        self.track = track
        self.params = params or ExpertParams()

    def steering_deg(self, truth: GroundTruth, line_offset_m: float = 0.0) -> float:
        """Steering angle in the paper's convention (+ = right), clamped to the servo's range; aims at the line
        line_offset_m left of the centreline (0: the centreline)."""
        p, vp = self.params, self.params.vehicle
        lookahead = p.lookahead_m + p.lookahead_gain_s * max(truth.speed_mps, 0.0)
        half = vp.wheelbase_m / 2.0
        rx = truth.x - half * math.cos(truth.heading)  # pure pursuit steers the rear axle
        ry = truth.y - half * math.sin(truth.heading)
        gx, gy, gh = self.track.pose_at(truth.s + lookahead)
        gx, gy = gx - line_offset_m * math.sin(gh), gy + line_offset_m * math.cos(gh)
        dx, dy = gx - rx, gy - ry
        alpha = math.atan2(dy, dx) - truth.heading
        dist = max(math.hypot(dx, dy), 1e-6)
        delta_left = math.atan2(2.0 * vp.wheelbase_m * math.sin(alpha), dist)
        deg = -math.degrees(delta_left)
        return max(-vp.max_steer_deg, min(vp.max_steer_deg, deg))

    def steering_duty(self, truth: GroundTruth, line_offset_m: float = 0.0) -> float:
        """Steering duty % in [10, 20] (10 = full left)."""
        vp = self.params.vehicle
        duty = steering_deg_to_duty(self.steering_deg(truth, line_offset_m), vp.steering_duty_range, vp.max_steer_deg)
        lo, hi = sorted(vp.steering_duty_range)
        return max(lo, min(hi, duty))
