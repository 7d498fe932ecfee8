"""RIME's warm start: the reward model regresses the k-NN state entropy while SAC pre-trains on it.

Two targets (``warm_start.target``), both run after each SAC gradient step of pre-training:

- ``official`` (train_RIME.py, which produced the paper's tables; the default): ``updates`` (5) Adam
  steps, each on a fresh replay batch of ``batch_size`` rows (SAC's batch) with its own k-NN against the
  whole buffer, of the members' summed MSE to :func:`rime_agent.intrinsic.official_target`, normalised
  by the statistics of SAC's batches. Its amplitude is about 2.5x smaller than the paper's target on
  Button-press, so the warm-started model's return differences rarely exceed tau_upper. The batches'
  k-NN distances are looked up in a :class:`rime_agent.intrinsic_cache.BufferKNN` kept up to date with
  the buffer (the same distances up to float rounding, without a ``(batch, N)`` distance matrix and its
  top-k per batch); ``cached_knn=False`` computes each batch's own (the code before the cache).
- ``paper`` (Algorithm 1): one step of half the MSE on SAC's own batch and the reward SAC received,
  ``clip((x - mean) / (3 std), -1, 1)``.

Example:
    >>> import numpy as np, torch
    >>> from rime_agent import RIMEConfig
    >>> from rime_agent.config import WarmStartConfig
    >>> from rime_agent.buffer import PbRLReplayBuffer
    >>> from rime_agent.intrinsic import StateEntropyReward
    >>> from rime_agent.reward_training import build_reward_learner
    >>> from rime_agent.warm_start import WarmStart
    >>> from gymnasium import spaces
    >>> box = spaces.Box(-1, 1, (3,), np.float32)
    >>> buf = PbRLReplayBuffer(100, box, box, seed=0)
    >>> rng = np.random.default_rng(0)
    >>> for i in range(50):
    ...     buf.add_step(rng.normal(size=3).astype(np.float32), np.zeros(3, np.float32),
    ...                  np.zeros(3, np.float32), done=False, timeout=False, step_id=i, episode=0)
    >>> cfg = RIMEConfig(warm_start=WarmStartConfig(updates=5, batch_size=16))
    >>> model, trainer = build_reward_learner(cfg, 3, 3, torch.Generator().manual_seed(0))
    >>> intrinsic = StateEntropyReward(log_distance=False)
    >>> warm = WarmStart(cfg.warm_start, trainer, intrinsic, buf, np.random.default_rng(1))
    >>> obs, act = torch.as_tensor(buf.observations[:16, 0]), torch.as_tensor(buf.actions[:16, 0])
    >>> sac_reward = intrinsic(obs, torch.as_tensor(buf.observations[:50, 0]))  # SAC's batch: statistics
    >>> warm.step(obs, act, sac_reward) > 0  # five steps on fresh batches; their mean loss
    True
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from rime_agent.buffer import PbRLReplayBuffer
from rime_agent.intrinsic import StateEntropyReward
from rime_agent.intrinsic_cache import BufferKNN
from rime_agent.reward_training import RewardTrainer

if TYPE_CHECKING:
    from rime_agent.config import WarmStartConfig


class WarmStart:
    """The warm start's regression steps, one call per SAC gradient step of pre-training.

    Args:
        config: The ``warm_start`` section (``updates`` and ``batch_size`` resolved for ``official``).
        trainer: Owns the reward model and its optimiser (shared with the preference training).
        intrinsic: SAC's k-NN reward, whose running statistics normalise the official target.
        buffer: The replay buffer the fresh batches are drawn from.
        rng: Draws the fresh batches' rows (its own stream, so SAC's batches are unchanged).
        cached_knn: Look the fresh batches' k-NN distances up in a :class:`BufferKNN` while the buffer
            has not wrapped (else, and with ``False``, each batch's own
            :func:`rime_agent.intrinsic.knn_distance`).
    """

    def __init__(
        self,
        config: WarmStartConfig,
        trainer: RewardTrainer,
        intrinsic: StateEntropyReward,
        buffer: PbRLReplayBuffer,
        rng: np.random.Generator,
        cached_knn: bool = True,
    ) -> None:
        self.config, self.trainer, self.intrinsic = config, trainer, intrinsic
        self.buffer, self.rng = buffer, rng
        self.knn = BufferKNN(intrinsic.k, intrinsic.chunk) if cached_knn else None
        self.updates = int(config.updates or 1)
        self.batch_size = config.batch_size

    def step(self, obs: torch.Tensor, actions: torch.Tensor, sac_reward: torch.Tensor) -> float:
        """The target's regression steps after one SAC update on ``(obs, actions, sac_reward)``; mean loss.

        Args:
            obs: float ``(B, obs_dim)``: SAC's batch.
            actions: float ``(B, act_dim)``.
            sac_reward: float ``(B,)``: the normalised intrinsic reward SAC received for it.
        """
        if self.config.target == "paper":
            return self.trainer.warm_start_step(obs, actions, sac_reward, scale=0.5)
        stored = torch.as_tensor(self.buffer.observations[: len(self.buffer), 0], device=obs.device)
        size = self.batch_size or len(obs)
        knn = None if self.knn is None or self.buffer.full else self.knn
        if knn is not None:
            knn.sync(stored)  # the rows appended since the last step
        losses = []
        for _ in range(self.updates):
            rows = self.rng.integers(0, len(self.buffer), size=size)
            index = torch.from_numpy(rows).to(stored.device)
            fresh_obs = stored[index]
            fresh_act = torch.as_tensor(self.buffer.actions[rows, 0], device=obs.device)
            if knn is None:
                target = self.intrinsic.target(fresh_obs, stored)
            else:
                target = self.intrinsic.target_of_distance(knn.distances(index))
            losses.append(self.trainer.warm_start_step(fresh_obs, fresh_act, target, scale=1.0))
        return float(np.mean(losses))

    def state_dict(self) -> dict[str, Any]:
        """The fresh batches' generator state."""
        return {"rng": json.dumps(self.rng.bit_generator.state)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (the k-NN lists are rebuilt from the buffer at the next step)."""
        self.rng.bit_generator.state = json.loads(state["rng"])
        if self.knn is not None:
            self.knn.reset()
