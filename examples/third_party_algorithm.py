r"""A third-party PbRL algorithm in one file, written only against the public ``pbrl_envs`` API.

``PrefSAC`` is the simplest honest PbRL agent, in the spirit of Christiano et al. (2017) on an
off-policy learner: SAC (stable-baselines3) on a learned reward. At each session of the run's protocol
(``config.protocol.session_steps``) it draws segment pairs uniformly from the recent valid segment starts
(``PbRLEnv.segment_starts``), asks the env's teacher, fits one Bradley-Terry reward network on every
label so far (0.5 labels as soft targets, skipped ones dropped) and relabels SAC's replay buffer; SAC
sees the network's reward through ``pbrl_envs.wrappers.LearnedReward``. No pre-training, no ensemble, no
query selection, no denoising: it is a baseline, and an example of how little the benchmark asks of an
algorithm (a factory ``(env, seed, config)``, ``learn`` and ``predict``; the optional ``reward`` lets the
runner score its learned reward on held-out pairs).

Run it next to RIME through the benchmark runner:

    pbrl-bench run --algos rime,examples/third_party_algorithm.py:PrefSAC \\
        --envs PbRL/Walker-walk-mistake0.3-v0 --seeds 0-2 --preset cpu --out results/mine

or register it from your own package's ``pyproject.toml``::

    [project.entry-points."pbrl_envs.algorithms"]
    prefsac = "my_package.prefsac:PrefSAC"
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from torch import nn

from pbrl_envs import AlgorithmConfig
from pbrl_envs.wrappers import LearnedReward

SIZES = {"smoke": ((64, 64), 64, 64), "demo": ((128, 128), 128, 256), "cpu": ((256, 256), 256, 256)}
"""Per preset: SAC hidden sizes, SAC batch, reward-network width (``paper``: the DMControl SAC table)."""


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
        config: The runner's :class:`pbrl_envs.AlgorithmConfig`; its protocol sets the budget, the
            session steps and SAC's random seed steps. ``overrides`` may set ``epochs`` (passes over the
            labels per session, default 20) and ``recent_steps`` (how far back segments are drawn from,
            default 20,000).
    """

    def __init__(self, env: gym.Env, seed: int, config: AlgorithmConfig) -> None:
        if config.threads:
            torch.set_num_threads(config.threads)
        unknown = sorted(set(config.overrides) - {"epochs", "recent_steps"})
        if unknown:
            raise ValueError(f"unknown PrefSAC override(s) {unknown}; allowed: epochs, recent_steps")
        self.pbrl = env.unwrapped
        self.protocol = config.run_protocol(env)
        self.rng = np.random.default_rng(seed)
        self.generator = torch.Generator().manual_seed(seed)
        net_arch, batch, width = SIZES.get(config.preset, ((1024, 1024), 1024, 256))
        self.epochs = int(config.overrides.get("epochs", 20))
        self.recent_steps = int(config.overrides.get("recent_steps", 20_000))
        for name in ("epochs", "recent_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"PrefSAC's {name} must be a positive int, got {getattr(self, name)}")
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        self.net = RewardNet(obs_dim, act_dim, width, self.generator)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=3e-4)
        self.model = SAC(
            "MlpPolicy", LearnedReward(env, self.net.rewards), learning_rate=3e-4,
            buffer_size=config.total_steps, batch_size=batch, learning_starts=self.protocol.seed_steps,
            policy_kwargs={"net_arch": list(net_arch)}, seed=seed, device=config.device,
        )  # fmt: skip
        # Each labelled pair's segments are copied when asked: the env's history is bounded, so a segment
        # asked early is gone from it later in a long run (step ids below ``oldest_step_id``).
        self.pairs: list[np.ndarray] = []
        """int64 ``(count, 2)`` step ids of each session's pairs."""
        self.segments0: list[tuple[np.ndarray, np.ndarray]] = []
        self.segments1: list[tuple[np.ndarray, np.ndarray]] = []
        self.labels: list[np.ndarray] = []

    def learn(self, total_steps: int) -> PrefSAC:
        """Train SAC for ``total_steps`` env steps with a feedback session at each of the protocol's."""
        self.model.learn(total_steps, callback=_Sessions(self, set(self.protocol.session_steps)))
        return self

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The policy's action."""
        return self.model.predict(obs, deterministic=deterministic)[0]

    def reward(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """The learned reward ``(N,)`` of ``(N, obs_dim)`` observations and env actions ``(N, act_dim)``.

        Optional: the benchmark runner scores it against the rational teacher on held-out pairs.
        """
        return self.net.rewards(obs, act)

    def feedback_session(self) -> None:
        """Query a batch of uniform pairs of recent segments, refit the reward network, relabel the buffer.

        Pairs are drawn with replacement, for simplicity: with the default 20,000 recent steps a segment
        is paired with itself (an uninformative label, charged like any other) about once in 20,000 pairs.
        """
        count = min(self.protocol.feedback_per_session, self.pbrl.feedback_left)
        starts = self.pbrl.segment_starts()
        starts = starts[starts >= self.pbrl.num_steps - self.recent_steps]
        if count == 0 or len(starts) < 2:
            return
        pairs = self.rng.choice(starts, size=(count, 2))
        feedback = self.pbrl.query(pairs[:, 0], pairs[:, 1])
        self.pairs.append(pairs)
        self.segments0.append(self.pbrl.segments(pairs[:, 0]))
        self.segments1.append(self.pbrl.segments(pairs[:, 1]))
        self.labels.append(feedback.labels)
        self._fit()
        self._relabel()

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
                returns0 = self.net(obs0[batch], act0[batch]).sum(dim=(1, 2))
                returns1 = self.net(obs1[batch], act1[batch]).sum(dim=(1, 2))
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
            buffer.rewards[start:stop, 0] = self.net.rewards(obs[start:stop], actions[start:stop])


def _stacked(sessions: list[tuple[np.ndarray, np.ndarray]], keep: np.ndarray) -> tuple[torch.Tensor, ...]:
    """Every session's (observations, actions), concatenated, rows ``keep`` only, as tensors."""
    return tuple(torch.as_tensor(np.concatenate(part)[keep]) for part in zip(*sessions, strict=True))


class _Sessions(BaseCallback):
    """Runs :meth:`PrefSAC.feedback_session` at the protocol's session steps."""

    def __init__(self, agent: PrefSAC, steps: set[int]) -> None:
        super().__init__()
        self.agent, self.steps = agent, steps

    def _on_step(self) -> bool:
        if self.num_timesteps in self.steps:
            self.agent.feedback_session()
        return True
