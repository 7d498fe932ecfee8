"""``LearnedReward``: a Gymnasium wrapper whose reward is a callable on (observation, action)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

RewardFunction = Callable[[np.ndarray, np.ndarray], Any]
"""``reward_fn(observations (N, obs_dim), actions (N, act_dim)) -> rewards (N,)``, float32 inputs."""


def batch_rewards(reward_fn: RewardFunction, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """float32 ``(N,)``: ``reward_fn`` on ``N`` rows, checked to give one finite reward per row.

    Raises:
        ValueError: If ``reward_fn`` returns another number of rewards, or a non-finite one.
    """
    rewards = np.asarray(
        reward_fn(np.asarray(observations, np.float32), np.asarray(actions, np.float32)), np.float32
    ).reshape(-1)
    if rewards.shape != (len(observations),):
        raise ValueError(
            f"reward_fn returned {rewards.size} rewards for {len(observations)} (observation, action) rows"
        )
    if not np.isfinite(rewards).all():
        raise ValueError(f"reward_fn returned a non-finite reward: {rewards.tolist()}")
    return rewards


class LearnedReward(gym.Wrapper):
    """Replaces the env's reward (``0.0`` for a ``PbRL/...`` env) by ``reward_fn(obs, action)``.

    ``obs`` is the observation the action was taken in. Everything else (observation, termination,
    ``info`` with its ``step_id`` and ``episode_id``) passes through unchanged.

    Args:
        env: The env to wrap.
        reward_fn: See :data:`RewardFunction`; called with one row per step. Swap it with
            :attr:`reward_fn` when the reward model is retrained (or keep the same model object).

    Example:
        >>> import gymnasium as gym, numpy as np, pbrl_envs
        >>> from pbrl_envs.wrappers import LearnedReward
        >>> env = LearnedReward(gym.make("PbRL/Reacher-mistake0.3-v0"), lambda obs, act: -np.abs(act).sum(1))
        >>> _ = env.reset(seed=0)
        >>> _, reward, *_ = env.step(np.array([0.5, -0.25], np.float32))
        >>> reward
        -0.75
    """

    def __init__(self, env: gym.Env, reward_fn: RewardFunction) -> None:
        super().__init__(env)
        self.reward_fn = reward_fn
        self._observation: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """The env's reset; remembers the first observation."""
        observation, info = self.env.reset(**kwargs)
        self._observation = observation
        return observation, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """The env's step, with ``reward_fn(previous observation, action)`` as the reward."""
        if self._observation is None:
            raise RuntimeError("call reset() before step()")
        before = self._observation
        observation, _, terminated, truncated, info = self.env.step(action)
        self._observation = observation
        reward = batch_rewards(self.reward_fn, np.asarray(before)[None], np.asarray(action)[None])[0]
        return observation, float(reward), terminated, truncated, info
