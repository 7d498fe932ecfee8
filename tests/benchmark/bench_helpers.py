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
    """Steps the env with zero actions; asks for ``overrides['labels']`` labels at the end.

    ``overrides['extra_steps']`` steps more than asked (as PPO's whole rollouts do).
    """

    def __init__(self, env, seed, config):
        self.env, self.seed, self.labels = env, seed, int(config.overrides.get("labels", 0))
        self.extra_steps = int(config.overrides.get("extra_steps", 0))

    def learn(self, total_steps):
        self.env.reset(seed=self.seed)
        zero = np.zeros(self.env.action_space.shape, np.float32)
        for _ in range(total_steps + self.extra_steps):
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


class GreedyPolicy(ZeroPolicy):
    """Asks ``overrides['labels']`` labels at once; refused beyond the budget, it asks what is left."""

    def learn(self, total_steps):
        from pbrl_envs import FeedbackBudgetExceeded

        wanted, self.labels = self.labels, 0
        super().learn(total_steps)
        pbrl = self.env.unwrapped
        start = pbrl.oldest_step_id
        try:
            pbrl.query([start] * wanted, [start + 1] * wanted)
        except FeedbackBudgetExceeded as error:
            pbrl.query([start] * error.left, [start + 1] * error.left)


class SeededReset:
    """Seeded random actions; at the end, 40 fixed pairs queried; ``diagnostics()`` returns their labels.

    Its first reset is ``reset(seed=seed)``: without the runner's ``teacher_seed``, that alone decides the
    teacher's noise.
    """

    reset_seed = True

    def __init__(self, env, seed, config):
        self.env, self.seed, self.answers = env, seed, None

    def learn(self, total_steps):
        self.env.reset(seed=self.seed) if self.reset_seed else self.env.reset()
        rng = np.random.default_rng(self.seed)
        space = self.env.action_space
        for _ in range(total_steps):
            action = rng.uniform(space.low, space.high).astype(np.float32)
            *_, terminated, truncated, _ = self.env.step(action)
            if terminated or truncated:
                self.env.reset()
        pairs = np.random.default_rng(123).integers(0, total_steps - 50, size=(2, 40))
        self.answers = self.env.unwrapped.query(pairs[0], pairs[1])

    def predict(self, obs, deterministic=True):
        return np.zeros(self.env.action_space.shape, np.float32)

    def diagnostics(self):
        log = self.env.unwrapped.feedback_log()
        return {"labels": self.answers.labels.tolist(), "flipped": int(log.flipped.sum())}


class UnseededReset(SeededReset):
    """:class:`SeededReset` whose first reset has no seed."""

    reset_seed = False
