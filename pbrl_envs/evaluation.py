"""Evaluation: deterministic episodes on a separate env instance (never the training env)."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

METRICS: tuple[str, ...] = ("return", "success_rate", "final_success_rate")
"""What an evaluation can report. ``success_rate``: the percentage of episodes with ``info["is_success"]``
true at any step (Meta-World's rule, as BPref and RIME count it); ``final_success_rate``: true at the
episode's last step (gymnasium-robotics' rule, as HER and SB3's ``Monitor`` count it: the goal must be held
when the episode ends, not touched once)."""


def is_success_metric(metric: str) -> bool:
    """Whether ``metric`` is a success percentage in [0, 100] (rather than a return)."""
    return metric in ("success_rate", "final_success_rate")


class Evaluator:
    """Runs deterministic episodes on its own env and reports the protocol's metric.

    The env is seeded once, at its first reset; later resets continue its run, so a restored
    ``state_dict`` of the env (after a resume) continues where it stopped.

    Args:
        env: A separate instance of the training env's id (made with ``feedback_budget=0``).
        metric: ``"return"`` (the true episode return from ``info["true_episode"]``), ``"success_rate"``
            or ``"final_success_rate"`` (see :data:`METRICS`).
        seed: The seed of the first reset.

    Example:
        >>> import gymnasium as gym, numpy as np, pbrl_envs
        >>> from pbrl_envs import Evaluator
        >>> env = gym.make("PbRL/Reacher-oracle-v0", feedback_budget=0)
        >>> ev = Evaluator(env, "return", seed=0)
        >>> value = ev.evaluate(lambda obs: np.zeros(2, np.float32), episodes=2)
        >>> value < 0  # Reacher's return is a negative distance cost
        True
    """

    def __init__(self, env: gym.Env, metric: str, seed: int) -> None:
        if metric not in METRICS:
            raise ValueError(f"unknown metric {metric!r}; allowed: {', '.join(METRICS)}")
        self.env, self.metric, self.seed = env, metric, seed
        self.started = False

    def evaluate(self, policy: Callable[[np.ndarray], np.ndarray], episodes: int) -> float:
        """The metric averaged over ``episodes`` episodes of ``policy``."""
        values = []
        for _ in range(episodes):
            obs, _ = self.env.reset(seed=None if self.started else self.seed)
            self.started = True
            ever = False
            while True:
                obs, _, terminated, truncated, info = self.env.step(policy(obs))
                ever = ever or bool(info.get("is_success", False))
                if terminated or truncated:
                    break
            if self.metric == "return":
                values.append(float(info["true_episode"]["r"]))
            else:
                final = bool(info.get("is_success", False))
                values.append(100.0 * (ever if self.metric == "success_rate" else final))
        return float(np.mean(values))
