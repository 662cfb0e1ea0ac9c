from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import deepnncar.sim.gym_env  # registers DeepNNCar-v0
from deepnncar.sim.gym_env import DeepNNCarEnv


def test_passes_gymnasiums_own_checker() -> None:
    env = DeepNNCarEnv()
    check_env(env, skip_render_check=True)


def test_registered_with_a_time_limit() -> None:
    assert gym.spec("DeepNNCar-v0").max_episode_steps == deepnncar.sim.gym_env.MAX_EPISODE_STEPS
    env = gym.make("DeepNNCar-v0", max_episode_steps=3)
    check_env(env.unwrapped, skip_render_check=True)  # what make() builds passes too
    env.reset(seed=1)
    steps = [env.step(np.array([15.0, 15.0], np.float32)) for _ in range(3)]  # standing still at neutral
    ends = [(terminated, truncated) for _, _, terminated, truncated, _ in steps]
    assert ends == [(False, False), (False, False), (False, True)]


def test_driving_straight_off_a_curve_ends_the_episode_with_a_penalty() -> None:
    env = gym.make("DeepNNCar-v0", max_episode_steps=2000)
    obs, info = env.reset(seed=1)
    assert obs["image"].shape == (240, 320, 3)
    total, terminated, truncated, steps = 0.0, False, False, 0
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(np.array([15.0, 15.62], np.float32))
        total += reward
        steps += 1
    assert terminated and info["out_of_track"] == 1
    assert steps < 2000
    assert reward < 0  # the out-of-track step pays the penalty


def test_same_seed_same_frames() -> None:
    a, b = DeepNNCarEnv(), DeepNNCarEnv()
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    assert np.array_equal(oa["image"], ob["image"])
