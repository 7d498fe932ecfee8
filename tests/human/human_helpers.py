"""A human-teacher env that is cheap to query, and a scripted "person" answering in the store."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from pbrl_envs.human.store import LabelStore

SEGMENT = 10
"""Short segments keep clip rendering in tests to a few milliseconds a pair."""


def human_env(label_dir, steps: int = 300, **human):
    """A stepped Hopper-backflip env with the human teacher writing into ``label_dir``.

    Sides are not randomised unless asked, so that "left" is the first segment in tests of other things.
    """
    settings = {"label_dir": str(label_dir), "timeout_s": 30.0, "poll_s": 0.02, "announce": False}
    settings["randomise_sides"] = False
    settings["clips"] = {"width": 32, "height": 24}
    env = gym.make(
        "PbRL/Hopper-backflip-human-v0", segment_length=SEGMENT, human={**settings, **human}
    ).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        env.step(rng.uniform(-1, 1, 3).astype(np.float32))
    return env


class Clock:
    """A clock the test moves by hand, so that leases run out exactly when the test says."""

    def __init__(self) -> None:
        self.now = 1_000_000.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


class Labeller(threading.Thread):
    """Answers every pair it is shown with ``answer(start0, start1)`` until ``count`` answers are given."""

    def __init__(
        self,
        store: LabelStore,
        name: str,
        answer: Callable[[int, int], str],
        count: int,
        patience_s: float = 60.0,
    ) -> None:
        super().__init__(daemon=True)
        self.store, self.labeller, self.answer, self.count = store, name, answer, count
        self.patience_s = patience_s
        self.given: dict[tuple[int, int], str] = {}

    def run(self) -> None:
        deadline = time.monotonic() + self.patience_s
        while len(self.given) < self.count and time.monotonic() < deadline:
            pending = self.store.next_pair(self.labeller)
            if pending is None:
                time.sleep(0.01)
                continue
            row = self.store.labels([pending.pair_id])[0]
            choice = self.answer(row.start0, row.start1)
            assert self.store.record_label(pending.pair_id, choice, self.labeller)
            self.given[(row.start0, row.start1)] = choice
