"""A Gymnasium env over the lockstep simulator: camera frames in, steering and throttle duty out.

One step is one camera frame (1/30 s). The reward is the metres gained along the track, minus one per out-of-track
event; an out-of-track event ends the episode (the world puts the car back, as the paper's supervisor did).
Importing this module registers `DeepNNCar-v0`, whose episodes Gymnasium's TimeLimit truncates after
MAX_EPISODE_STEPS frames; `gym.make("deepnncar.sim.gym_env:DeepNNCar-v0")` imports and makes it in one call.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from deepnncar.build import build_world
from deepnncar.config import Config, load_config
from deepnncar.sim.world import GroundTruth, World

OUT_OF_TRACK_PENALTY = 1.0
MAX_EPISODE_STEPS = 3000  # 100 s at 30 frames/s: several laps of the default track


class DeepNNCarEnv(gym.Env[dict[str, Any], np.ndarray]):
    # Gymnasium declares metadata an instance attribute, so no ClassVar
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 30}  # noqa: RUF012

    def __init__(self, config: Config | None = None, render_mode: str | None = None) -> None:
        self.cfg = config or load_config()
        self.render_mode = render_mode
        a = self.cfg.actuation
        lo, hi = a.steering_duty_range
        self._low = np.array([lo, a.neutral_throttle_duty], np.float32)
        self._high = np.array([hi, a.throttle_max_duty], np.float32)
        self.action_space = spaces.Box(low=self._low, high=self._high, dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (240, 320, 3), np.uint8),
                "speed_mps": spaces.Box(0.0, 5.0, (1,), np.float32),
            }
        )
        self._dt = 1.0 / self.cfg.lockstep.frame_rate_hz
        self._world: World | None = None
        self._frame: np.ndarray | None = None

    def _observe(self) -> dict[str, np.ndarray]:
        assert self._world is not None
        self._frame = self._world.render()
        speed = np.array([min(self._world.truth().speed_mps, 5.0)], np.float32)
        return {"image": self._frame, "speed_mps": speed}

    @staticmethod
    def _info(truth: GroundTruth) -> dict[str, Any]:
        return {
            "lateral_offset_m": truth.lateral_offset_m,
            "segment": truth.segment,
            "laps": truth.laps,
            "out_of_track": truth.out_of_track,
            "distance_m": truth.distance_m,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        world_seed = int(self.np_random.integers(0, 2**31 - 1))
        run = self.cfg.run.model_copy(update={"seed": world_seed})
        self._world = build_world(self.cfg.model_copy(update={"run": run}))
        start = (options or {}).get("s")
        self._world.reset(float(start) if start is not None else None)
        return self._observe(), self._info(self._world.truth())

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        assert self._world is not None, "call reset() first"
        steer, throttle = np.clip(np.asarray(action, np.float64), self._low, self._high)
        before = self._world.truth()
        self._world.apply_pwm(float(steer), float(throttle))
        self._world.step(self._dt)
        after = self._world.truth()
        crashed = after.out_of_track > before.out_of_track
        reward = (after.distance_m - before.distance_m) - OUT_OF_TRACK_PENALTY * (
            after.out_of_track - before.out_of_track
        )
        return self._observe(), float(reward), bool(crashed), False, self._info(after)  # TimeLimit truncates

    def render(self) -> np.ndarray | None:
        return self._frame if self.render_mode == "rgb_array" else None


gym.register(id="DeepNNCar-v0", entry_point="deepnncar.sim.gym_env:DeepNNCarEnv", max_episode_steps=MAX_EPISODE_STEPS)
