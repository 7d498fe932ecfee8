"""``LearnedRewardVecEnv``: :class:`pbrl_envs.wrappers.LearnedReward` for a stable-baselines3 ``VecEnv``."""

from __future__ import annotations

import numpy as np

from pbrl_envs.extras import require

# Before stable-baselines3 (and torch, which it imports) is imported, so that a missing one names the extra.
require("agent", ("stable_baselines3", "torch"), "pbrl_envs.wrappers.LearnedRewardVecEnv")

from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper  # noqa: E402
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn  # noqa: E402

from pbrl_envs.wrappers.reward import RewardFunction, batch_rewards  # noqa: E402


class LearnedRewardVecEnv(VecEnvWrapper):
    """Each sub-env's reward becomes ``reward_fn(obs, action)``, computed for all sub-envs in one call.

    ``obs`` is the observation each action was taken in: after an episode end, the ``VecEnv``'s reset
    observation, so the last transition of an episode is scored on the observation before it, as the env
    recorded it. Wrap the raw ``VecEnv`` (below any ``VecNormalize``), so that ``reward_fn`` sees what the
    env's segments hold.

    Args:
        venv: A ``VecEnv`` of ``PbRL/...`` envs (e.g. SB3's ``DummyVecEnv``).
        reward_fn: See :data:`pbrl_envs.wrappers.RewardFunction`; called with one row per sub-env.

    Example:
        >>> import gymnasium as gym, numpy as np, pbrl_envs
        >>> from stable_baselines3.common.vec_env import DummyVecEnv
        >>> from pbrl_envs.wrappers import LearnedRewardVecEnv
        >>> venv = DummyVecEnv([lambda: gym.make("PbRL/Reacher-mistake0.3-v0")] * 2)
        >>> venv = LearnedRewardVecEnv(venv, lambda obs, act: act.sum(1))
        >>> _ = venv.reset()
        >>> _, rewards, _, _ = venv.step(np.array([[0.5, 0.5], [0.25, -1.0]], np.float32))
        >>> rewards.tolist()
        [1.0, -0.75]
    """

    def __init__(self, venv: VecEnv, reward_fn: RewardFunction) -> None:
        super().__init__(venv)
        self.reward_fn = reward_fn
        self._observations: np.ndarray | None = None
        self._actions: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        """The ``VecEnv``'s reset; remembers the observations."""
        self._observations = self.venv.reset()
        return self._observations

    def step_async(self, actions: np.ndarray) -> None:
        """Send the actions on, keeping them for the rewards."""
        if self._observations is None:
            raise RuntimeError("call reset() before step()")
        self._actions = np.asarray(actions)
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """The ``VecEnv``'s step, with the learned rewards."""
        observations, _, dones, infos = self.venv.step_wait()
        rewards = batch_rewards(
            self.reward_fn, self._observations, self._actions.reshape(self.num_envs, -1)
        )
        self._observations = observations
        return observations, rewards, dones, infos
