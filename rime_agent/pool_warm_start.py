"""RIME's warm start on a fixed set of segments' states, without RL: the agent's own warm-start pieces.

In the agent, RIME's warm start (:class:`rime_agent.warm_start.WarmStart`) runs after each SAC gradient
step of the unsupervised pre-training, on the replay buffer that pre-training fills. Without RL (the
reward track, ``benchmarks/reward_robustness.py``) there is no pre-training; :func:`warm_start_on_segments`
runs the same pieces on a buffer holding given segments' states instead: a :class:`PbRLReplayBuffer` with
every step of the segments (one episode per segment), whose ``sample_reward`` hook gives each sampled
batch the agent's :class:`StateEntropyReward` (k-NN against the whole buffer; ``pretrain.log_distance``
as resolved: the raw distance for ``warm_start.target official``, its log for ``paper``), and
:class:`WarmStart`. Each of the ``calls`` draws SAC's batch (``sac.batch_size`` rows with the buffer's
sampler, as SAC's gradient step does, which updates the reward's running statistics), then runs
``WarmStart.step`` on that batch and the reward it got: official, ``warm_start.updates`` Adam steps on
fresh batches with their own k-NN; paper, one step on SAC's batch. What differs from the agent: the
buffer is fixed (no entropy-seeking policy grows it), and no SAC update runs between the calls.

Example:
    >>> import numpy as np, torch
    >>> from rime_agent import RIMEConfig
    >>> from rime_agent.reward_training import build_reward_learner
    >>> config = RIMEConfig.preset("smoke", "rime").override({"reward.hidden_dim": 8, "sac.batch_size": 8,
    ...                                                       "warm_start.batch_size": 8})
    >>> _, trainer = build_reward_learner(config, 3, 2, torch.Generator().manual_seed(0))
    >>> rng = np.random.default_rng(0)
    >>> obs, act = rng.normal(size=(6, 5, 3)), rng.uniform(-1, 1, size=(6, 5, 2))
    >>> out = warm_start_on_segments(obs, act, config, trainer, 20, np.random.SeedSequence(0).spawn(2))
    >>> out["ws_reward_count"], out["ws_loss_last"] >= 0
    (160, True)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np
import torch

from rime_agent.buffer import PbRLReplayBuffer
from rime_agent.intrinsic import StateEntropyReward
from rime_agent.reward_training import RewardTrainer
from rime_agent.warm_start import WarmStart

if TYPE_CHECKING:
    from rime_agent.config import RIMEConfig


def warm_start_on_segments(
    obs: np.ndarray, act: np.ndarray, config: RIMEConfig, trainer: RewardTrainer, calls: int,
    seeds: Sequence[np.random.SeedSequence],
) -> dict[str, float]:  # fmt: skip
    """RIME's warm start, ``calls`` pre-training calls, on the states of segments ``(S, H, obs_dim)``.

    Args:
        obs: The segments' observations ``(S, H, obs_dim)``.
        act: Their actions ``(S, H, act_dim)``.
        config: The resolved config (its ``warm_start``, ``pretrain`` and ``sac.batch_size``).
        trainer: Owns the reward model and its optimiser; the warm start trains them in place.
        calls: Calls, i.e. SAC gradient steps of pre-training (at least 1).
        seeds: Two: the buffer's sampler (SAC's batches) and ``WarmStart``'s fresh batches.

    Returns:
        ``ws_loss_first`` and ``ws_loss_last``: the mean loss of the first and last 100 calls;
        ``ws_reward_std``: the std of the last SAC batch's normalised reward; ``ws_reward_count``: the
        values the reward's running statistics have seen (``calls`` SAC batches).

    Raises:
        ValueError: ``calls`` is not an int >= 1, or the segments' shapes do not match.
    """
    if isinstance(calls, bool) or not isinstance(calls, int) or calls < 1:
        raise ValueError(f"warm-start calls must be an int >= 1, got {calls!r}")
    obs, act = np.asarray(obs, np.float32), np.asarray(act, np.float32)
    if obs.ndim != 3 or act.ndim != 3 or obs.shape[:2] != act.shape[:2]:
        raise ValueError(f"warm start: segments of shape {obs.shape} and actions {act.shape} do not match")
    next_obs = np.concatenate([obs[:, 1:], obs[:, -1:]], axis=1)  # within the segment; never sampled here
    obs_dim, act_dim = obs.shape[-1], act.shape[-1]
    buffer = PbRLReplayBuffer(
        obs.shape[0] * obs.shape[1],
        gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
        gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
        seed=int(seeds[0].generate_state(1)[0]),
    )
    for segment in range(obs.shape[0]):
        for t in range(obs.shape[1]):
            buffer.add_step(obs[segment, t], next_obs[segment, t], act[segment, t], done=False, timeout=False,
                            step_id=segment * obs.shape[1] + t, episode=segment)  # fmt: skip
    pretrain = config.pretrain
    intrinsic = StateEntropyReward(
        pretrain.knn_k, pretrain.knn_chunk, bool(pretrain.log_distance), config.warm_start.delta
    )
    batch: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []

    def sample_reward(o: torch.Tensor, a: torch.Tensor, stored: torch.Tensor) -> torch.Tensor:
        reward = intrinsic(o, stored)  # as the agent's _intrinsic_reward: SAC's batch sets the statistics
        batch[:] = [(o, a, reward)]
        return reward

    buffer.sample_reward = sample_reward
    warm = WarmStart(config.warm_start, trainer, intrinsic, buffer, np.random.default_rng(seeds[1]))
    losses = []
    for _ in range(calls):
        buffer.sample(config.sac.batch_size)
        losses.append(warm.step(*batch[0]))
    return {"ws_loss_first": float(np.mean(losses[:100])), "ws_loss_last": float(np.mean(losses[-100:])),
            "ws_reward_std": float(batch[0][2].std()), "ws_reward_count": intrinsic.stats.count}  # fmt: skip
