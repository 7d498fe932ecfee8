"""SB3's ``ReplayBuffer`` with the two reward hooks of the PEBBLE pipeline, step ids and a seeded sampler.

- During pre-training ``sample_reward`` is set: every sampled batch's reward is computed at sample time
  (the k-NN state entropy against every state in the buffer).
- Afterwards ``labeller`` is set: :meth:`relabel` rewrites every stored reward with r_hat after each feedback
  session, and transitions added since are labelled in one batch when a sampled batch first needs one.
  A labeller may also return a per-transition bonus (RUNE's ensemble std): it is stored next to the
  reward, and a sampled batch's reward is ``reward + bonus_weight * bonus``.

Each row also records the env's step id and the agent's episode number, so segments can be named by
step id and must lie inside one episode.

Example:
    >>> import numpy as np, torch
    >>> from gymnasium import spaces
    >>> from rime_agent.buffer import PbRLReplayBuffer
    >>> box = spaces.Box(-1, 1, (2,), np.float32)
    >>> buf = PbRLReplayBuffer(10, box, box, device="cpu", seed=0)
    >>> for i in range(3):
    ...     buf.add_step(np.full(2, i, np.float32), np.zeros(2, np.float32), np.zeros(2, np.float32),
    ...                  done=False, timeout=False, step_id=100 + i, episode=0)
    >>> buf.labeller = lambda obs, act: obs[:, 0] * 2
    >>> batch = buf.sample(4)
    >>> torch.equal(batch.rewards.squeeze(1), 2 * batch.observations[:, 0])
    True
    >>> buf.chronological()[1].tolist()  # step ids in order
    [100, 101, 102]
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

Labeller = Callable[[np.ndarray, np.ndarray], "np.ndarray | tuple[np.ndarray, np.ndarray]"]
"""``(obs (N, obs_dim), act (N, act_dim)) -> rewards (N,)``, or ``(rewards (N,), bonus (N,))``."""
SampleReward = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
"""``(batch obs (B, obs_dim), batch actions (B, act_dim), all stored obs (N, obs_dim)) -> rewards (B,)``."""

_ARRAYS = (
    "observations",
    "next_observations",
    "actions",
    "rewards",
    "bonus",
    "dones",
    "timeouts",
    "step_ids",
    "episodes",
)


class PbRLReplayBuffer(ReplayBuffer):
    """A single-env replay buffer whose rewards come from the agent, not the env.

    Args:
        buffer_size: Capacity.
        observation_space: The env's observation space.
        action_space: The env's action space.
        device: Torch device of sampled batches.
        n_envs: Must be 1.
        optimize_memory_usage: Must be False.
        handle_timeout_termination: Bootstrap through time-limit truncations (SB3's default).
        seed: Seeds the sampler's ``np.random.Generator`` (SB3's own buffer uses global ``np.random``).
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: torch.device | str = "cpu",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        seed: int | None = None,
    ) -> None:
        if n_envs != 1 or optimize_memory_usage:
            raise ValueError("PbRLReplayBuffer supports n_envs=1 without optimize_memory_usage")
        super().__init__(
            buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination
        )
        self.step_ids = np.full(self.buffer_size, -1, dtype=np.int64)
        self.episodes = np.full(self.buffer_size, -1, dtype=np.int64)
        self.bonus = np.zeros(self.buffer_size, dtype=np.float32)
        self.bonus_weight = 0.0
        """Weight of the stored bonus in sampled rewards (RUNE's beta_t; 0: no bonus)."""
        self.rng = np.random.default_rng(seed)
        self.sample_reward: SampleReward | None = None
        self.labeller: Labeller | None = None
        self.label_chunk = 65536
        self.labelled = 0
        """Transitions added so far whose reward is r_hat (those after it are labelled on the next sample)."""
        self.added = 0
        """Transitions added over the buffer's life."""

    def __len__(self) -> int:
        return self.buffer_size if self.full else self.pos

    def add_step(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        done: bool,
        timeout: bool,
        step_id: int,
        episode: int,
    ) -> None:
        """Store one transition (reward 0 until labelled) with its env step id and episode number."""
        self.step_ids[self.pos] = step_id
        self.episodes[self.pos] = episode
        self.add(
            obs[None],
            next_obs[None],
            action[None],
            np.zeros(1),
            np.array([done]),
            [{"TimeLimit.truncated": timeout}],
        )
        self.added += 1

    def chronological(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows of the held transitions oldest first, with their step ids and episodes: three ``(N,)``."""
        rows = (
            np.arange(self.pos, self.pos + self.buffer_size) % self.buffer_size
            if self.full
            else np.arange(self.pos)
        )
        return rows, self.step_ids[rows], self.episodes[rows]

    def relabel(self) -> None:
        """Rewrite every held reward with the labeller, ``label_chunk`` transitions per call."""
        if self.labeller is None:
            raise RuntimeError("relabel() needs a labeller")
        rows = np.arange(len(self))
        self._label_rows(rows)
        self.labelled = self.added

    def _label_rows(self, rows: np.ndarray) -> None:
        assert self.labeller is not None
        for i in range(0, len(rows), self.label_chunk):
            chunk = rows[i : i + self.label_chunk]
            labels = self.labeller(self.observations[chunk, 0], self.actions[chunk, 0])
            if isinstance(labels, tuple):
                labels, self.bonus[chunk] = labels
            self.rewards[chunk, 0] = labels

    def label_new(self) -> None:
        """Label the transitions added since the last (re)labelling."""
        pending = min(self.added - self.labelled, len(self))
        if self.labeller is None or pending <= 0:
            return
        self._label_rows((self.pos - pending + np.arange(pending)) % self.buffer_size)
        self.labelled = self.added

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:
        """A uniform batch drawn with the buffer's own generator; rewards from the active hook.

        Transitions added since the last relabelling are labelled, all at once, only when the batch
        contains one of them: the reward of every sampled transition is r_hat, at a fraction of the
        cost of labelling each new transition on its own.
        """
        rows = self.rng.integers(0, len(self), size=batch_size)
        pending = min(self.added - self.labelled, len(self))
        if self.labeller is not None and pending > 0:
            age = (self.pos - 1 - rows) % self.buffer_size  # 0: the newest transition
            if (age < pending).any():
                self.label_new()
        return self._get_samples(rows, env)

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
        obs = self.to_torch(self.observations[batch_inds, 0])
        actions = self.to_torch(self.actions[batch_inds, 0])
        rewards = self.to_torch(self.rewards[batch_inds, 0])
        if self.bonus_weight:
            rewards = rewards + self.bonus_weight * self.to_torch(self.bonus[batch_inds])
        if self.sample_reward is not None:
            stored = torch.as_tensor(self.observations[: len(self), 0], device=self.device)
            rewards = self.sample_reward(obs, actions, stored)
        dones = self.dones[batch_inds, 0] * (1 - self.timeouts[batch_inds, 0])
        return ReplayBufferSamples(
            observations=obs,
            actions=actions,
            next_observations=self.to_torch(self.next_observations[batch_inds, 0]),
            dones=self.to_torch(dones).reshape(-1, 1),
            rewards=rewards.reshape(-1, 1).float(),
        )

    def state_dict(self) -> dict[str, np.ndarray]:
        """The held rows in storage order, the write position, counters and the sampler's state."""
        n = len(self)
        state = {name: getattr(self, name)[:n] for name in _ARRAYS}
        state["counters"] = np.array([self.pos, int(self.full), self.added, self.labelled], dtype=np.int64)
        state["rng"] = np.array(json.dumps(self.rng.bit_generator.state))
        return state

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`state_dict` into a buffer of the same capacity (the same rows sample the same)."""
        n = len(state["step_ids"])
        state = {"bonus": np.zeros(n, np.float32), **state}  # checkpoints from before RUNE have none
        if n > self.buffer_size or (n == self.buffer_size) != bool(state["counters"][1]):
            raise ValueError(f"saved buffer holds {n} transitions, this one has capacity {self.buffer_size}")
        for name in _ARRAYS:
            getattr(self, name)[:n] = state[name]
        pos, full, self.added, self.labelled = (int(v) for v in state["counters"])
        self.pos, self.full = pos, bool(full)
        self.rng.bit_generator.state = json.loads(str(state["rng"]))
