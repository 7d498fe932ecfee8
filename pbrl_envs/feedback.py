"""What a query returns, the evaluation-only log of every answered query, and the budget error."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np


class FeedbackBudgetExceeded(RuntimeError):
    """A query asked for more labels than the budget has left (a crowd: k a pair). Nothing was charged."""

    def __init__(self, requested: int, left: int, per_pair: int = 1) -> None:
        asked = (
            f"{requested // per_pair} pairs ({requested} labels, {per_pair} a pair)"
            if per_pair > 1
            else (f"{requested} pairs")
        )
        super().__init__(
            f"query of {asked} exceeds the feedback budget: {left} left "
            f"(set feedback_budget= in gym.make to change the budget)"
        )
        self.requested = requested
        self.left = left


@dataclass(frozen=True)
class Feedback:
    """The teacher's answer to one :meth:`pbrl_envs.PbRLEnv.query` call, in the order asked.

    Example:
        >>> import numpy as np, gymnasium as gym, pbrl_envs
        >>> env = gym.make("PbRL/Cartpole-swingup-mistake0.3-v0")
        >>> _ = env.reset(seed=0)
        >>> for _ in range(200):
        ...     _ = env.step(env.action_space.sample())
        >>> feedback = env.unwrapped.query([0, 10], [100, 120])
        >>> feedback.labels.dtype, feedback.labels.shape
        (dtype('float32'), (2,))
    """

    labels: np.ndarray
    """float32 ``(N,)``: 0.0 first segment preferred, 1.0 second, 0.5 equal, NaN skipped."""
    starts0: np.ndarray
    """int64 ``(N,)``: step ids of the first segments."""
    starts1: np.ndarray
    """int64 ``(N,)``: step ids of the second segments."""
    query_ids: np.ndarray
    """int64 ``(N,)``: each answer's row in :meth:`pbrl_envs.PbRLEnv.feedback_log`."""
    labellers: np.ndarray = field(default=None)  # type: ignore[assignment]
    """str ``(N,)``: who gave each label: a crowd member's id (``"0:mistake0.05"``), a human teacher's
    labeller, else ``""``."""
    pair: np.ndarray = field(default=None)  # type: ignore[assignment]
    """int64 ``(N,)``: which of the pairs asked each label answers. ``arange(N)``, one label a pair,
    except for a crowd asked with redundancy ``k``: then ``N`` is ``k`` times the pairs asked, each pair's
    ``k`` labels (``starts0``, ``starts1`` repeated) side by side."""

    def __post_init__(self) -> None:
        n = len(self.labels)
        if self.labellers is None:
            object.__setattr__(self, "labellers", np.full(n, "", dtype=str))
        if self.pair is None:
            object.__setattr__(self, "pair", np.arange(n, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.labels)


@dataclass(frozen=True)
class FeedbackLog:
    """Every query answered since the run started; for evaluation only (it holds the noise-free truth).

    Its arrays are read-only. Row ``i`` is query id ``i``. A denoiser's precision and recall come from
    comparing the samples it trusts with ``~corrupted``.
    """

    starts0: np.ndarray
    """int64 ``(Q,)``: first segments' start ids."""
    starts1: np.ndarray
    """int64 ``(Q,)``: second segments' start ids."""
    labels: np.ndarray
    """float32 ``(Q,)``: the labels given (0, 1, 0.5, NaN)."""
    rational: np.ndarray
    """float32 ``(Q,)``: the oracle label on undiscounted true returns, before any noise (0, 1, 0.5 tie)."""
    corrupted: np.ndarray
    """bool ``(Q,)``: answered, and the label differs from the rational one."""
    skipped: np.ndarray
    """bool ``(Q,)``: no label given (NaN); the query still cost budget."""
    flipped: np.ndarray
    """bool ``(Q,)``: the mistake teacher flipped the label."""
    equal: np.ndarray
    """bool ``(Q,)``: the equal teacher answered 0.5."""
    env_step: np.ndarray
    """int64 ``(Q,)``: transitions recorded when the query was answered."""
    labeller: np.ndarray = field(default=None)  # type: ignore[assignment]
    """str ``(Q,)``: who answered: a crowd member's id (``"0:mistake0.05"``), a human teacher's
    labeller, else ``""`` (absent from older state files: ``""``)."""

    def __post_init__(self) -> None:
        if self.labeller is None:
            object.__setattr__(self, "labeller", np.full(len(self.labels), "", dtype=str))
        # Read-only views: an algorithm that edits its labels in place must not rewrite the truth behind
        # them (nor the earlier answers that repeated pairs are given).
        for f in fields(self):
            view = np.asarray(getattr(self, f.name), dtype=_LOG_DTYPES[f.name]).view()
            view.flags.writeable = False
            object.__setattr__(self, f.name, view)

    def __len__(self) -> int:
        return len(self.labels)

    def per_labeller(self) -> dict[str, dict[str, float]]:
        """Evaluation only: each labeller's labels and true accuracy, and the whole log's (key ``"all"``).

        ``labels`` counts the labeller's rows, ``answered`` those not skipped, ``accuracy`` the share of
        answered labels equal to the rational one (NaN with none answered). A single teacher's log has one
        labeller, ``""``.

        Example:
            >>> import numpy as np, gymnasium as gym, pbrl_envs
            >>> env = gym.make("PbRL/Reacher-crowdadversary_k3-v0")
            >>> _ = env.reset(seed=0)
            >>> for _ in range(50):
            ...     _ = env.step(env.action_space.sample())
            >>> _ = env.unwrapped.query(np.arange(0, 10), np.arange(15, 25))
            >>> truth = env.unwrapped.feedback_log().per_labeller()
            >>> truth["all"]["labels"], truth["4:mistake1"]["accuracy"] < 0.1
            (30.0, True)
        """
        out = {}
        for name in ["all", *sorted(set(self.labeller.tolist()))]:
            rows = np.ones(len(self), bool) if name == "all" else self.labeller == name
            answered = rows & ~self.skipped
            accuracy = float((~self.corrupted[answered]).mean()) if answered.any() else float("nan")
            out[name] = {"labels": float(rows.sum()), "answered": float(answered.sum()), "accuracy": accuracy}
        return out

    @classmethod
    def empty(cls) -> FeedbackLog:
        """A log with no rows."""
        return cls(**{f.name: np.zeros(0, dtype=_LOG_DTYPES[f.name]) for f in fields(cls)})

    @classmethod
    def concatenate(cls, logs: list[FeedbackLog]) -> FeedbackLog:
        """One log holding the rows of ``logs`` in order."""
        if not logs:
            return cls.empty()
        return cls(**{f.name: np.concatenate([getattr(log, f.name) for log in logs]) for f in fields(cls)})

    def state_dict(self) -> dict[str, np.ndarray]:
        """The log's arrays by field name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_state_dict(cls, state: dict[str, np.ndarray]) -> FeedbackLog:
        """Rebuild a log from :meth:`state_dict`."""
        found = [f.name for f in fields(cls) if f.name in state]  # "labeller" is absent from older files
        return cls(**{name: np.array(state[name], _LOG_DTYPES[name]) for name in found})


_LOG_DTYPES = {
    "starts0": np.int64,
    "starts1": np.int64,
    "labels": np.float32,
    "rational": np.float32,
    "corrupted": bool,
    "skipped": bool,
    "flipped": bool,
    "equal": bool,
    "env_step": np.int64,
    "labeller": str,
}
