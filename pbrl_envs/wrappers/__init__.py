"""Wrappers that every PbRL algorithm needs: the learned reward in place of the hidden one.

- :class:`LearnedReward`: a Gymnasium wrapper; ``step`` returns ``reward_fn(obs, action)``.
- :class:`LearnedRewardVecEnv`: the same for a stable-baselines3 ``VecEnv`` (imported on first use, so
  that ``pbrl_envs.wrappers`` itself imports neither stable-baselines3 nor torch).

``reward_fn`` works on batches: float32 observations ``(N, obs_dim)`` and actions ``(N, act_dim)`` give
rewards ``(N,)``. The observation is the one the action was taken in, as in
:meth:`pbrl_envs.PbRLEnv.segments`, so the wrapper's reward of step ``i`` is ``reward_fn`` of that
step's row of its segment, and a replay buffer relabelled with the same function agrees with it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pbrl_envs.wrappers.reward import LearnedReward, RewardFunction

if TYPE_CHECKING:
    from pbrl_envs.wrappers.vec_reward import LearnedRewardVecEnv

__all__ = ["LearnedReward", "LearnedRewardVecEnv", "RewardFunction"]


def __getattr__(name: str) -> Any:
    if name == "LearnedRewardVecEnv":
        from pbrl_envs.wrappers.vec_reward import LearnedRewardVecEnv

        return LearnedRewardVecEnv
    raise AttributeError(f"module 'pbrl_envs.wrappers' has no attribute {name!r}")
