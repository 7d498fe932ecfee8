"""Shared helpers: cheap envs and seeded rollouts."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import pbrl_envs  # noqa: E402, F401  (registers the ids)

FAST_TASK = "Reacher"
"""Gymnasium MuJoCo Reacher: 50-step episodes, 25-step segments, ~10k steps/s."""


def rollout(env: gym.Env, steps: int, seed: int | None = 0, action_seed: int = 0) -> list[dict]:
    """Take ``steps`` random steps (resetting at episode ends) and return every step's info."""
    rng = np.random.default_rng(action_seed)
    infos = []
    if seed is not None or env.unwrapped._needs_reset:
        env.reset(seed=seed)
    space = env.action_space
    for _ in range(steps):
        action = rng.uniform(space.low, space.high).astype(np.float32)
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            env.reset()
    return infos


@pytest.fixture
def reacher() -> gym.Env:
    """A Reacher env with a mistake teacher, 400 steps (8 episodes) taken."""
    env = gym.make(f"PbRL/{FAST_TASK}-mistake0.3-v0")
    rollout(env, 400)
    yield env
    env.close()
