"""The interface between the benchmark runner and any PbRL algorithm.

An algorithm is a factory ``make(env, seed, config) -> agent`` whose agent has ``learn(total_steps)`` and
``predict(obs, deterministic=True)``. That is all: the runner evaluates the agent's current policy on a
separate env instance every ``eval_every`` training steps (by watching the training env's steps), counts
the feedback used from the env, and writes the results, so the algorithm knows nothing about evaluation
or bookkeeping. Two optional methods add to the result record:

- ``config_dict()``: the agent's fully resolved configuration, JSON-ready (recorded next to ``config``);
- ``diagnostics()``: anything it measured about itself, JSON-ready (RIME: its per-session denoising
  diagnostics).

Example (a complete, if useless, algorithm; a real one asks ``env.unwrapped.query`` for labels):
    >>> import gymnasium as gym, pbrl_envs
    >>> from pbrl_envs import AlgorithmConfig
    >>> class RandomPolicy:
    ...     def __init__(self, env, seed, config):
    ...         self.env, self.seed = env, seed
    ...     def learn(self, total_steps):
    ...         self.env.reset(seed=self.seed)
    ...         for _ in range(total_steps):
    ...             *_, terminated, truncated, _ = self.env.step(self.env.action_space.sample())
    ...             if terminated or truncated:
    ...                 self.env.reset()
    ...     def predict(self, obs, deterministic=True):
    ...         return self.env.action_space.sample()
    >>> agent = RandomPolicy(gym.make("PbRL/Reacher-oracle-v0"), 0, AlgorithmConfig(total_steps=100))
    >>> isinstance(agent, pbrl_envs.PbRLAlgorithm)
    True
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class AlgorithmConfig:
    """What the runner tells an algorithm about the run it is built for.

    Attributes:
        total_steps: Env steps of the run; ``learn`` is called with the same number, given here too so
            that schedules (feedback sessions, pre-training) can be planned at construction.
        preset: A size name (``smoke``, ``demo``, ``cpu``, ``paper``) that the algorithm maps to its own
            networks and schedules; an algorithm that has no such notion may ignore it.
        overrides: Algorithm-specific settings (for the rime_agent algorithms, dotted ``section.field``
            keys of ``RIMEConfig``), from the command line or the sweep file.
        work_dir: A folder the algorithm may write its own logs and checkpoints to, or ``None``.
        threads: Torch threads the algorithm should use (``None``: leave torch's default).
        device: The torch device: ``cpu``, ``cuda`` or ``auto``.
    """

    total_steps: int
    preset: str = "cpu"
    overrides: Mapping[str, Any] = field(default_factory=dict)
    work_dir: str | None = None
    threads: int | None = 1
    device: str = "cpu"


@runtime_checkable
class PbRLAlgorithm(Protocol):
    """An agent the runner can train and evaluate."""

    def learn(self, total_steps: int) -> Any:
        """Train for ``total_steps`` env steps on the env the agent was built with."""
        ...

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The action of the current policy for one observation ``(obs_dim,)``."""
        ...


AlgorithmFactory = Callable[..., PbRLAlgorithm]
"""``factory(env, seed, config)``: builds an agent on ``env`` (a ``PbRL/...`` env, possibly wrapped) from
an ``int`` seed and an :class:`AlgorithmConfig`. A factory with ``reveals_reward = True`` is given
``gym.make(id, reveal_reward=True)`` (the true reward; not PbRL, reported as such)."""


def reveals_reward(factory: AlgorithmFactory) -> bool:
    """Whether ``factory`` trains on the true reward (an upper bound, never a PbRL result)."""
    return bool(getattr(factory, "reveals_reward", False))


def optional_report(agent: Any, method: str) -> Mapping[str, Any] | None:
    """``agent.method()`` if the agent defines it (``config_dict`` or ``diagnostics``), else ``None``."""
    fn = getattr(agent, method, None)
    return fn() if callable(fn) else None
