r"""A third-party reward learner in one file, written only against the public ``pbrl_envs`` API.

``LinearBT`` is the smallest honest preference learner: a linear reward ``r(s, a) = w . [s, a]`` fitted by
the Bradley-Terry likelihood, ``P[b preferred to a] = sigmoid(R_b - R_a)``, in NumPy alone (no torch).
A segment's return is ``w`` times the sum of its features, so the learner keeps, per labelled pair, only
the difference of the two segments' feature sums; each session it runs full-batch gradient descent on
every label so far (0.5 labels as soft targets), on features scaled by ``H`` times the standard
deviation of every transition seen. It selects no labels, so it has no ``trusted``/``flipped`` hooks;
``diagnostics`` reports its training loss.

Run it beside the reference learners in the reward-learning track:

    pbrl-bench reward run --learners pebble,rime,examples/third_party_reward_learner.py:LinearBT \\
        --tasks Walker-walk --teachers mistake0.1,mistake0.3 --seeds 0-2 --out results/mine
    pbrl-bench reward report results/mine

or register it from your own package's ``pyproject.toml``::

    [project.entry-points."pbrl_envs.reward_learners"]
    linear-bt = "my_package.linear_bt:LinearBT"

Settings (``--set LinearBT:KEY=VALUE``): ``steps`` (gradient steps per session, default 200), ``lr``
(default 0.5) and ``l2`` (default 1e-3).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pbrl_envs import RewardLearnerConfig

DEFAULTS = {"steps": 200, "lr": 0.5, "l2": 1e-3}


class LinearBT:
    """A linear Bradley-Terry reward on ``[obs, act]``, fitted on every label so far each session."""

    description = "example: a linear Bradley-Terry reward in NumPy (examples/third_party_reward_learner.py)"

    def __init__(self, config: RewardLearnerConfig) -> None:
        unknown = sorted(set(config.overrides) - set(DEFAULTS))
        if unknown:
            raise ValueError(f"LinearBT: unknown setting(s) {unknown}; allowed: {', '.join(DEFAULTS)}")
        self.settings = {**DEFAULTS, **config.overrides}
        dim = config.obs_dim + config.act_dim
        self.weights = np.zeros(dim)
        self.differences = np.zeros((0, dim))  # per pair: feature sum of b minus that of a
        self.targets = np.zeros(0)  # 1: b preferred, 0: a, 0.5: equal
        self.count, self.total, self.squares = 0, np.zeros(dim), np.zeros(dim)
        self.loss = float("nan")
        self.length = config.segment_length

    def _features(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(obs, np.float64), np.asarray(act, np.float64)], axis=-1)

    def _scale(self) -> np.ndarray:
        """Each feature's standard deviation over the transitions seen, times H: per-step differences."""
        mean = self.total / max(self.count, 1)
        return (np.sqrt(np.maximum(self.squares / max(self.count, 1) - mean**2, 0.0)) + 1e-6) * self.length

    def fit_session(
        self, obs_a: np.ndarray, act_a: np.ndarray, obs_b: np.ndarray, act_b: np.ndarray, labels: np.ndarray
    ) -> None:
        """Keep the session's pairs, then fit the weights on every pair so far."""
        fa, fb = self._features(obs_a, act_a), self._features(obs_b, act_b)
        for f in (fa, fb):
            flat = f.reshape(-1, f.shape[-1])
            self.count, self.total, self.squares = (self.count + len(flat), self.total + flat.sum(axis=0),
                                                    self.squares + (flat**2).sum(axis=0))  # fmt: skip
        self.differences = np.concatenate([self.differences, fb.sum(axis=1) - fa.sum(axis=1)])
        self.targets = np.concatenate([self.targets, np.asarray(labels, np.float64)])
        x = self.differences / self._scale()  # the features' mean cancels in a difference of sums
        w = self.weights * self._scale()  # continue from the last session's reward, in the new scale
        for _ in range(int(self.settings["steps"])):
            p = 1.0 / (1.0 + np.exp(-np.clip(x @ w, -30, 30)))
            w -= self.settings["lr"] * (x.T @ (p - self.targets) / len(x) + self.settings["l2"] * w)
        p = np.clip(1.0 / (1.0 + np.exp(-np.clip(x @ w, -30, 30))), 1e-12, 1 - 1e-12)
        self.loss = float(-np.mean(self.targets * np.log(p) + (1 - self.targets) * np.log(1 - p)))
        self.weights = w / self._scale()

    def reward(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """``w . [s, a]`` per transition, shape ``(M,)``."""
        return self._features(obs, act) @ self.weights

    def diagnostics(self) -> dict[str, Any]:
        """The last session's Bradley-Terry loss and the pairs it was fitted on."""
        return {"loss": self.loss, "pairs": int(len(self.targets))}
