r"""A third-party PbRL algorithm in one file, written only against the public ``pbrl_envs`` API.

``PrefSAC`` is the simplest honest PbRL agent, in the spirit of Christiano et al. (2017) on an
off-policy learner: SAC (stable-baselines3) on a learned reward. Every ``session_every`` steps it draws
segment pairs uniformly from the agent's recent experience (segments inside one episode, named by their
first step id), asks the env's teacher, fits one Bradley-Terry reward network on every label so far
(0.5 labels as soft targets, skipped ones dropped) and relabels SAC's replay buffer. No pre-training, no
ensemble, no query selection, no denoising: it is a baseline, and an example of how little the benchmark
asks of an algorithm (a factory ``(env, seed, config)``, ``learn`` and ``predict``).

Run it next to RIME through the benchmark runner:

    pbrl-bench run --algos rime,examples/third_party_algorithm.py:PrefSAC \\
        --envs PbRL/Walker-walk-mistake0.3-v0 --seeds 0-2 --preset cpu --out results/mine

or register it from your own package's ``pyproject.toml``::

    [project.entry-points."pbrl_envs.algorithms"]
    prefsac = "my_package.prefsac:PrefSAC"
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from torch import nn

from pbrl_envs import AlgorithmConfig

SIZES = {"smoke": ((64, 64), 64, 64), "demo": ((256, 256), 256, 256), "cpu": ((256, 256), 256, 256)}
"""Per preset: SAC hidden sizes, SAC batch, reward-network width (``paper``: the DMControl SAC table)."""


class LearnedReward(gym.Wrapper):
    """Replaces the (hidden, zero) reward by the reward network's, and remembers each step's episode."""

    def __init__(self, env: gym.Env, reward: RewardNet) -> None:
        super().__init__(env)
        self.reward = reward
        self.step_ids: list[int] = []
        self.episodes: list[int] = []
        self.episode = 0

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """The env's step with ``r_hat(obs, action)`` as the reward."""
        obs_before = self.last_obs
        obs, _, terminated, truncated, info = self.env.step(action)
        self.step_ids.append(int(info["step_id"]))
        self.episodes.append(self.episode)
        self.episode += terminated or truncated
        self.last_obs = obs
        reward = float(self.reward.rewards(obs_before[None], np.asarray(action)[None])[0])
        return obs, reward, terminated, truncated, info

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """The env's reset."""
        self.last_obs, info = self.env.reset(**kwargs)
        return self.last_obs, info


class RewardNet(nn.Module):
    """``r_hat(s, a)``: an MLP with a tanh output, trained with the Bradley-Terry loss."""

    def __init__(self, obs_dim: int, act_dim: int, width: int, generator: torch.Generator) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim + act_dim, width), nn.LeakyReLU(), nn.Linear(width, width), nn.LeakyReLU(),
            nn.Linear(width, 1), nn.Tanh(),
        )  # fmt: skip
        for layer in self.net:
            if isinstance(layer, nn.Linear):
                nn.init.kaiming_uniform_(layer.weight, a=np.sqrt(5), generator=generator)
                nn.init.zeros_(layer.bias)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Rewards ``(..., 1)`` of observations ``(..., obs_dim)`` and actions ``(..., act_dim)``."""
        return self.net(torch.cat([obs, actions], dim=-1))

    @torch.no_grad()
    def rewards(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """float32 rewards ``(N,)`` of ``(N, obs_dim)`` observations and ``(N, act_dim)`` actions."""
        out = self(torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(actions, dtype=torch.float32))
        return out.squeeze(-1).numpy()


class PrefSAC:
    """SAC on a Bradley-Terry reward learned from uniformly drawn segment pairs.

    Args:
        env: A ``PbRL/...`` env (possibly wrapped, e.g. by the benchmark runner).
        seed: Seeds SAC, the reward network and the query draws.
        config: The runner's :class:`pbrl_envs.AlgorithmConfig`. ``overrides`` may set ``sessions``
            (default 10), ``epochs`` (passes over the labels per session, default 20) and
            ``recent_steps`` (how far back segments are drawn from, default 20,000).
    """

    def __init__(self, env: gym.Env, seed: int, config: AlgorithmConfig) -> None:
        if config.threads:
            torch.set_num_threads(config.threads)
        unknown = sorted(set(config.overrides) - {"sessions", "epochs", "recent_steps"})
        if unknown:
            raise ValueError(
                f"unknown PrefSAC override(s) {unknown}; allowed: epochs, recent_steps, sessions"
            )
        self.pbrl = env.unwrapped
        self.rng = np.random.default_rng(seed)
        self.generator = torch.Generator().manual_seed(seed)
        net_arch, batch, width = SIZES.get(config.preset, ((1024, 1024), 1024, 256))
        self.sessions = int(config.overrides.get("sessions", 10))
        self.epochs = int(config.overrides.get("epochs", 20))
        self.recent_steps = int(config.overrides.get("recent_steps", 20_000))
        for name in ("sessions", "epochs", "recent_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"PrefSAC's {name} must be a positive int, got {getattr(self, name)}")
        self.per_session = max(1, self.pbrl.feedback_left // self.sessions)
        self.session_every = max(1, config.total_steps // (self.sessions + 1))
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        self.reward = RewardNet(obs_dim, act_dim, width, self.generator)
        self.optimizer = torch.optim.Adam(self.reward.parameters(), lr=3e-4)
        self.env = LearnedReward(env, self.reward)
        seed_steps = min(self.pbrl.protocol.seed_steps, config.total_steps // 10)
        self.model = SAC(
            "MlpPolicy", self.env, learning_rate=3e-4, buffer_size=config.total_steps, batch_size=batch,
            learning_starts=seed_steps, policy_kwargs={"net_arch": list(net_arch)}, seed=seed,
            device=config.device,
        )  # fmt: skip
        # Each labelled pair's segments are copied when asked: the env's history is bounded, so a segment
        # asked early is gone from it later in a long run (step ids below ``oldest_step_id``).
        self.pairs: list[np.ndarray] = []
        """int64 ``(count, 2)`` step ids of each session's pairs."""
        self.segments0: list[tuple[np.ndarray, np.ndarray]] = []
        self.segments1: list[tuple[np.ndarray, np.ndarray]] = []
        self.labels: list[np.ndarray] = []

    def learn(self, total_steps: int) -> PrefSAC:
        """Train SAC for ``total_steps`` env steps with a feedback session every ``session_every``."""
        self.model.learn(total_steps, callback=_Sessions(self))
        return self

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The policy's action."""
        return self.model.predict(obs, deterministic=deterministic)[0]

    def feedback_session(self) -> None:
        """Query a batch of uniform pairs, refit the reward network, relabel the replay buffer.

        Pairs are drawn with replacement, for simplicity: with the default 20,000 recent steps a segment
        is paired with itself (an uninformative label, charged like any other) about once in 20,000
        pairs. Kept, so that the committed sweep cells (``benchmarks/results/sweep_walker_cpu``) are
        reproduced by this code.
        """
        count = min(self.per_session, self.pbrl.feedback_left)
        starts = self._segment_starts()
        if count == 0 or len(starts) < 2:
            return
        pairs = self.rng.choice(starts, size=(count, 2))
        feedback = self.pbrl.query(pairs[:, 0], pairs[:, 1])
        self.pairs.append(pairs)
        self.segments0.append(self._segments(pairs[:, 0]))
        self.segments1.append(self._segments(pairs[:, 1]))
        self.labels.append(feedback.labels)
        self._fit()
        self._relabel()

    def _segment_starts(self) -> np.ndarray:
        """Step ids that start a segment lying inside one episode and inside the env's history."""
        h = self.pbrl.segment_length
        ids, episodes = np.array(self.env.step_ids), np.array(self.env.episodes)
        if len(ids) < h:
            return np.empty(0, np.int64)
        same = episodes[h - 1 :] == episodes[: len(episodes) - h + 1]
        starts = ids[: len(ids) - h + 1][same]
        oldest = max(self.pbrl.oldest_step_id, int(ids[-1]) - self.recent_steps)
        return starts[starts >= oldest]

    def _segments(self, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """float32 ``(N, H, obs_dim)`` observations and ``(N, H, act_dim)`` actions of the segments."""
        segments = [self.pbrl.segment(int(s)) for s in starts]
        return np.stack([s.observations for s in segments]), np.stack([s.actions for s in segments])

    def _fit(self) -> None:
        labels = np.concatenate(self.labels)
        keep = ~np.isnan(labels)
        target = torch.as_tensor(labels[keep])
        if len(target) == 0:
            return
        obs0, act0 = _stacked(self.segments0, keep)
        obs1, act1 = _stacked(self.segments1, keep)
        for _ in range(self.epochs):
            order = torch.randperm(len(target), generator=self.generator)
            for batch in order.split(128):
                returns0 = self.reward(obs0[batch], act0[batch]).sum(dim=(1, 2))
                returns1 = self.reward(obs1[batch], act1[batch]).sum(dim=(1, 2))
                loss = nn.functional.binary_cross_entropy_with_logits(returns1 - returns0, target[batch])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()

    def _relabel(self) -> None:
        buffer = self.model.replay_buffer
        n = buffer.buffer_size if buffer.full else buffer.pos
        obs = buffer.observations[:n, 0]
        actions = self.model.policy.unscale_action(buffer.actions[:n, 0])
        for start in range(0, n, 8192):
            stop = min(start + 8192, n)
            buffer.rewards[start:stop, 0] = self.reward.rewards(obs[start:stop], actions[start:stop])


def _stacked(sessions: list[tuple[np.ndarray, np.ndarray]], keep: np.ndarray) -> tuple[torch.Tensor, ...]:
    """Every session's (observations, actions), concatenated, rows ``keep`` only, as tensors."""
    return tuple(torch.as_tensor(np.concatenate(part)[keep]) for part in zip(*sessions, strict=True))


class _Sessions(BaseCallback):
    """Runs :meth:`PrefSAC.feedback_session` on schedule."""

    def __init__(self, agent: PrefSAC) -> None:
        super().__init__()
        self.agent = agent

    def _on_step(self) -> bool:
        if self.num_timesteps % self.agent.session_every == 0:
            self.agent.feedback_session()
        return True
