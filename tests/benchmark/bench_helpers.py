"""Algorithms for the runner tests, loaded by file path (``tests/benchmark/bench_helpers.py:NAME``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
FAST_ENV = "PbRL/Reacher-mistake0.3-v0"
"""50-step episodes, ~10k steps/s."""


def target(name: str) -> str:
    """The ``--algos`` value of an algorithm in this file."""
    return f"{HERE}:{name}"


class ZeroPolicy:
    """Steps the env with zero actions; asks for ``overrides['labels']`` labels at the end."""

    def __init__(self, env, seed, config):
        self.env, self.seed, self.labels = env, seed, int(config.overrides.get("labels", 0))

    def learn(self, total_steps):
        self.env.reset(seed=self.seed)
        zero = np.zeros(self.env.action_space.shape, np.float32)
        for _ in range(total_steps):
            *_, terminated, truncated, _ = self.env.step(zero)
            if terminated or truncated:
                self.env.reset()
        if self.labels:
            pbrl = self.env.unwrapped
            start = pbrl.oldest_step_id
            pbrl.query([start] * self.labels, [start + 1] * self.labels)

    def predict(self, obs, deterministic=True):
        return np.zeros(self.env.action_space.shape, np.float32)


class FlakyPolicy(ZeroPolicy):
    """A :class:`ZeroPolicy` that crashes in ``learn`` while the file ``overrides['fail_if']`` exists."""

    def __init__(self, env, seed, config):
        super().__init__(env, seed, config)
        self.fail_if = Path(config.overrides["fail_if"])

    def learn(self, total_steps):
        if self.fail_if.exists():
            raise RuntimeError(f"flaky: {self.fail_if} exists")
        super().learn(total_steps)
