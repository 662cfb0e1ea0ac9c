"""A person driving the simulated car from the desk client: the driver the paper's training data came from.

The paper's LEC was trained on frames recorded while a person drove the car with a gamepad ("Operating Modes",
data-collection), so its labels are that person's stick, not a perfect controller. This model of the person:

- sees the car late: the livestream's latency plus a human's reaction time (`reaction_s`), so each decision is made
  on the car's state that long ago;
- aims along the track as a pure-pursuit driver would (they look ahead along the lane), from that stale view;
- anticipates (`anticipation`): a practised driver does not steer for where the car was but for where it is, by
  carrying the stale view forward over their own delay with the commands they have given since (an internal model
  of the car, the Smith-predictor account of how people cancel their reaction time in tracking tasks; in preview
  tracking their effective delay falls to a small fraction of the reaction time). The prediction uses the stale speed
  and the bicycle model, so it errs where the car slides, sags or the servo lags;
- holds no centreline (none is taped): the line they aim along wanders slowly and smoothly within the lane
  (`line_wander_m`, `line_wander_tau_s`, smoothed over `line_smooth_s`: a person drifts from one line to another,
  they do not jump), as a person keeps the car between the tapes rather than on an exact line;
- moves the thumb with a lag (`hand_lag_s`) and an unsteady hand: an Ornstein-Uhlenbeck wobble (`stick_noise_duty`,
  `stick_noise_tau_s`) on top of the intended position;
- reads 0 inside the stick's dead zone (the desk client's `deadzone`, docs/client.md);
- holds the trigger unevenly: a target speed redrawn every few seconds, and a slow wobble of the trigger around it.

The label written to the dataset is what the stick commanded (what the desk client records), never the ground
truth's ideal steering. Randomness only from the rng handed in.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from itertools import pairwise

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from deepnncar.sim.expert import ExpertParams, PurePursuitExpert
from deepnncar.sim.track import Track
from deepnncar.sim.world import GroundTruth
from deepnncar.units import steering_duty_to_deg


class HumanParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reaction_s: float = Field(
        0.35, ge=0.0, le=2.0, description="livestream latency (~0.1 s) + human reaction to a visual cue (~0.25 s)"
    )
    lookahead_m: float = Field(0.55, gt=0.05, le=3.0, description="where along the lane the person aims (m)")
    lookahead_gain_s: float = Field(0.5, ge=0.0, le=5.0, description="extra aim distance per m/s (s)")
    anticipation: bool = Field(
        True, description="predict the car's state over the delay from the stick's own commands (an internal model)"
    )
    line_wander_m: float = Field(
        0.0, ge=0.0, le=0.3, description="std of the line the person aims along, left of the centreline (m)"
    )
    line_wander_tau_s: float = Field(4.0, gt=0.0, le=60.0, description="correlation time of that line (s)")
    line_smooth_s: float = Field(1.0, ge=0.0, le=10.0, description="the line drifts, smoothed over this long (s)")
    hand_lag_s: float = Field(0.12, ge=0.0, le=2.0, description="thumb's first-order lag (s)")
    stick_noise_duty: float = Field(
        0.25, ge=0.0, le=5.0, description="std of the hand's wobble, duty % (5 % of the throw; see docs/lec.md)"
    )
    stick_noise_tau_s: float = Field(0.4, gt=0.0, le=10.0, description="correlation time of the wobble (s)")
    deadzone: float = Field(0.08, ge=0.0, lt=0.5, description="stick dead zone, fraction of full deflection")
    speed_hold_s: tuple[float, float] = Field((3.0, 8.0), description="each target speed is held this long")
    trigger_noise_mps: float = Field(0.04, ge=0.0, le=0.5, description="std of the trigger's wobble (m/s)")
    trigger_noise_tau_s: float = Field(1.0, gt=0.0, le=10.0, description="correlation time of that wobble (s)")


class HumanDriver:
    """Steering and speed from a person at the desk; call `steering_duty` then `speed_mps` once per frame."""

    def __init__(
        self,
        track: Track,
        params: HumanParams,
        expert: ExpertParams,
        speeds: tuple[float, float],
        steering_range: tuple[float, float],
        rng: np.random.Generator,
    ) -> None:
        self.p = params
        self.aim = PurePursuitExpert(
            track,
            expert.model_copy(update={"lookahead_m": params.lookahead_m, "lookahead_gain_s": params.lookahead_gain_s}),
        )
        self.speeds = speeds
        self.steering_range = steering_range
        self.rng = rng
        self._seen: deque[GroundTruth] = deque()
        self._stick = (steering_range[0] + steering_range[1]) / 2.0  # the thumb's position, duty %
        self._wobble = 0.0
        self._line_target_m = 0.0
        self._line_m = 0.0
        self._target_mps = 0.0
        self._trigger = 0.0
        self._next_speed_change_s = -1.0
        self._issued: deque[tuple[float, float]] = deque()  # (time_s, steering duty) the stick has sent
        self._wheelbase_m = expert.vehicle.wheelbase_m
        self._max_steer_deg = expert.vehicle.max_steer_deg
        self._track = track

    def _stale_view(self, truth: GroundTruth) -> GroundTruth:
        """The newest state at least reaction_s old (the first one until then)."""
        self._seen.append(truth)
        late = self.p.reaction_s - 1e-3  # 1 ms slack: frame clocks step in whole µs (33333 µs at 30 Hz)
        while len(self._seen) > 1 and truth.time_s - self._seen[1].time_s >= late:
            self._seen.popleft()
        return self._seen[0]

    def _predicted(self, seen: GroundTruth, now_s: float) -> GroundTruth:
        """The stale view carried forward to now_s + hand_lag_s along the bicycle model with the steering the stick
        has sent since (past now, the last one), at the stale speed: the person's internal model of the car."""
        horizon = now_s + self.p.hand_lag_s
        x, y, h, v = seen.x, seen.y, seen.heading, max(seen.speed_mps, 0.0)
        times = [seen.time_s, *(ti for ti, _ in self._issued if seen.time_s < ti <= now_s), horizon]
        for t0, t1 in pairwise(times):
            step = t1 - t0
            deg = steering_duty_to_deg(self._duty_at(t0), self.steering_range, self._max_steer_deg)
            yaw = -v * math.tan(math.radians(deg)) / self._wheelbase_m  # + deg = right = clockwise
            x += v * step * math.cos(h + 0.5 * yaw * step)
            y += v * step * math.sin(h + 0.5 * yaw * step)
            h += yaw * step
        point = self._track.project(x, y, s_hint=seen.s)
        return replace(seen, x=x, y=y, heading=h, s=point.s, lateral_offset_m=point.lateral_offset, time_s=horizon)

    def _duty_at(self, t: float) -> float:
        """The stick's command in force at time t (the last one sent at or before t)."""
        lo, hi = self.steering_range
        duty = (lo + hi) / 2.0
        for ti, d in self._issued:
            if ti > t:
                break
            duty = d
        return duty

    @staticmethod
    def _ou(x: float, sigma: float, tau: float, dt: float, rng: np.random.Generator) -> float:
        a = math.exp(-dt / tau)
        return a * x + sigma * math.sqrt(1.0 - a * a) * float(rng.standard_normal())

    def steering_duty(self, truth: GroundTruth, dt: float) -> float:
        """The stick's steering this frame, duty %: what the desk client sends and records."""
        p = self.p
        lo, hi = self.steering_range
        centre, span = (lo + hi) / 2.0, (hi - lo) / 2.0
        seen = self._stale_view(truth)
        if p.line_wander_m > 0:  # no draw when off, so the random stream is the same as without the option
            self._line_target_m = self._ou(self._line_target_m, p.line_wander_m, p.line_wander_tau_s, dt, self.rng)
        drift = 1.0 - math.exp(-dt / p.line_smooth_s) if p.line_smooth_s > 0 else 1.0
        self._line_m += drift * (self._line_target_m - self._line_m)
        view = self._predicted(seen, truth.time_s) if p.anticipation else seen
        intended = self.aim.steering_duty(view, self._line_m)
        follow = 1.0 - math.exp(-dt / p.hand_lag_s) if p.hand_lag_s > 0 else 1.0
        self._stick += follow * (intended - self._stick)
        self._wobble = self._ou(self._wobble, p.stick_noise_duty, p.stick_noise_tau_s, dt, self.rng)
        deflection = max(-1.0, min(1.0, (self._stick + self._wobble - centre) / span))
        if abs(deflection) < p.deadzone:
            deflection = 0.0
        sent = centre + deflection * span
        self._issued.append((truth.time_s, sent))
        while self._issued and truth.time_s - self._issued[0][0] > p.reaction_s + 0.5:
            self._issued.popleft()
        return sent

    def speed_mps(self, time_s: float, dt: float) -> float:
        """The speed the trigger asks for this frame (m/s), within the collection's speed range."""
        p = self.p
        if time_s >= self._next_speed_change_s:
            self._target_mps = float(self.rng.uniform(*self.speeds))
            self._next_speed_change_s = time_s + float(self.rng.uniform(*p.speed_hold_s))
        self._trigger = self._ou(self._trigger, p.trigger_noise_mps, p.trigger_noise_tau_s, dt, self.rng)
        lo, hi = self.speeds
        return max(lo, min(hi, self._target_mps + self._trigger))
