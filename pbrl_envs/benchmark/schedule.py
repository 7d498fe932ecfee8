"""Evaluating an algorithm on schedule without its knowing: a wrapper that watches the training env's steps.

Example:
    >>> import gymnasium as gym, numpy as np, pbrl_envs
    >>> from pbrl_envs import Evaluator
    >>> from pbrl_envs.benchmark.schedule import EvaluationSchedule
    >>> evaluator = Evaluator(gym.make("PbRL/Reacher-oracle-v0", feedback_budget=0), "return", seed=1)
    >>> env = EvaluationSchedule(gym.make("PbRL/Reacher-oracle-v0"), evaluator, every=50, episodes=1)
    >>> env.attach(lambda obs: np.zeros(2, np.float32))
    >>> _ = env.reset(seed=0)
    >>> for _ in range(100):  # two Reacher episodes of 50 steps
    ...     *_, terminated, truncated, _ = env.step(env.action_space.sample())
    ...     if terminated or truncated:
    ...         _ = env.reset()
    >>> env.steps, [step for step, _ in env.curve]
    (100, [50, 100])
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_envs.evaluation import Evaluator

Policy = Callable[[np.ndarray], np.ndarray]


class EvaluationSchedule(gym.Wrapper):
    """Counts the training env's steps and evaluates the attached policy every ``every`` of them.

    The evaluation runs right after the step that completes a multiple of ``every``, on the evaluator's
    own env; the algorithm sees an ordinary env (``unwrapped`` is still the ``PbRLEnv``).

    Args:
        env: The training env.
        evaluator: Runs the deterministic episodes on a separate env instance.
        every: Training steps between evaluations (0: never on schedule).
        episodes: Episodes per evaluation.
    """

    def __init__(self, env: gym.Env, evaluator: Evaluator, every: int, episodes: int) -> None:
        super().__init__(env)
        self.evaluator, self.every, self.episodes = evaluator, every, episodes
        self.policy: Policy | None = None
        self.steps = 0
        self.curve: list[tuple[int, float]] = []
        self.eval_seconds = 0.0

    def attach(self, policy: Policy) -> None:
        """The policy to evaluate (the agent's ``predict``); steps before this are not counted."""
        self.policy = policy

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """The env's step; then an evaluation if one is due."""
        result = self.env.step(action)
        if self.policy is not None:
            self.steps += 1
            if self.every and self.steps % self.every == 0:
                self.evaluate_now()
        return result

    def evaluate_now(self) -> float:
        """Evaluate the attached policy at the current step count and append it to :attr:`curve`."""
        if self.policy is None:
            raise RuntimeError("no policy attached; call attach(agent.predict) first")
        start = time.perf_counter()
        value = self.evaluator.evaluate(self.policy, self.episodes)
        self.eval_seconds += time.perf_counter() - start
        self.curve.append((self.steps, value))
        return value
