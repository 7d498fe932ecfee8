"""The reward-learner interface of the reward-learning track (``pbrl-bench reward``).

A reward learner learns ``r_hat(s, a)`` from labelled segment pairs, one feedback session at a time, and
nothing else: no env, no policy. The track hands every learner of a cell the same pairs with the same
teacher's labels (:mod:`pbrl_envs.reward_track.sessions`) and scores what it learned on held-out pairs
(:mod:`pbrl_envs.reward_track.metrics`). What a learner must have (:class:`RewardLearner`):

- ``fit_session(obs_a, act_a, obs_b, act_b, labels)``: the session's new pairs, ``N`` pairs of ``H``-step
  segments, float32 ``(N, H, obs_dim)`` observations (each the one its action was taken in) and float32
  ``(N, H, act_dim)`` actions, as :meth:`pbrl_envs.PbRLEnv.segments` returns them; ``labels`` float32
  ``(N,)``: 0 segment a preferred, 1 segment b, 0.5 equally preferred. Skipped queries (a ``skip``
  teacher's NaN) are left out before the learner sees them, as the reference agent drops them. The
  learner keeps what it needs of earlier sessions itself (the reference learners retrain on every label
  so far, as the agent does).
- ``reward(obs, act) -> np.ndarray``: the learned reward of ``M`` transitions, ``(M, obs_dim)`` and
  ``(M, act_dim)`` in, one finite number per transition out, shape ``(M,)`` (a torch tensor is taken too).

Optional hooks, found on the learner's class (:func:`pbrl_envs.benchmark.algorithm.optional_method`):

- ``trusted() -> bool (L,)``: over the ``L`` labels seen so far, in the order given, which the learner
  trained on with the label as given in its last session. The others count as flagged as corrupted, so
  the track measures the precision and recall of its corruption detection (RIME's discriminator, ADT).
- ``flipped() -> bool (L,)``: which it trained on with the label flipped (a subset of the untrusted).
  Without ``trusted``, flagged is ``flipped``.
- ``diagnostics() -> dict``: JSON-ready numbers the cell's record keeps as they are.

A learner is built by a factory ``factory(config: RewardLearnerConfig) -> RewardLearner`` (a class is
one), found the way the RL track finds algorithms (:func:`load_learner`): a name registered in the
entry-point group ``pbrl_envs.reward_learners``, any importable ``module:attr``, or a file
``path/to/learner.py:Class``.

Example:
    >>> import numpy as np
    >>> class ActionCost:
    ...     def __init__(self, config):
    ...         self.config = config
    ...     def fit_session(self, obs_a, act_a, obs_b, act_b, labels):
    ...         pass
    ...     def reward(self, obs, act):
    ...         return -np.abs(act).sum(axis=1)
    >>> learner = ActionCost(RewardLearnerConfig("Reacher", obs_dim=10, act_dim=2, segment_length=25))
    >>> isinstance(learner, RewardLearner), checked_rewards(learner, np.zeros((3, 10)), np.ones((3, 2)))
    (True, array([-2., -2., -2.]))
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

ENTRY_POINT_GROUP = "pbrl_envs.reward_learners"
"""The entry-point group reward learners are registered in (``pyproject.toml``)."""


@runtime_checkable
class RewardLearner(Protocol):
    """What the track asks of a reward learner (see the module docstring for shapes and hooks)."""

    def fit_session(
        self, obs_a: np.ndarray, act_a: np.ndarray, obs_b: np.ndarray, act_b: np.ndarray, labels: np.ndarray
    ) -> Any:
        """Learn from one session's new pairs; the return value is ignored."""
        ...

    def reward(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """The learned reward ``(M,)`` of ``(M, obs_dim)`` observations and ``(M, act_dim)`` actions."""
        ...


@dataclass(frozen=True)
class RewardLearnerConfig:
    """What a learner factory is given: the task, the shapes, the seed and the cell's label schedule.

    Attributes:
        task: The task's name (:func:`pbrl_envs.tasks`), e.g. to pick per-domain settings.
        obs_dim: Observation entries.
        act_dim: Action entries.
        segment_length: ``H``, steps per segment.
        seed: The cell's seed; draw every random number from it (the same seed across learners and
            teachers of a sweep).
        labels: Labels the cell asks in all (skipped ones included).
        per_session: Labels per session (the last may be shorter).
        preset: The sweep's size preset (``cpu`` by default; the reference learners take the agent's
            preset of that name).
        overrides: The sweep's settings for this learner (``--set LEARNER:KEY=VALUE``); a learner refuses
            keys it does not know.
        threads: Torch threads of the cell (the track sets them where torch is imported before the
            learner is built, and again after; a learner that imports torch later sets them itself).
    """

    task: str
    obs_dim: int
    act_dim: int
    segment_length: int
    seed: int = 0
    labels: int = 2000
    per_session: int = 100
    preset: str = "cpu"
    overrides: Mapping[str, Any] = field(default_factory=dict)
    threads: int = 1

    @property
    def sessions(self) -> int:
        """Feedback sessions of the cell: ``ceil(labels / per_session)``."""
        return math.ceil(self.labels / self.per_session)


LearnerFactory = Callable[[RewardLearnerConfig], RewardLearner]


def available_learners() -> dict[str, str]:
    """Every registered learner name and the ``module:attr`` it points at, sorted by name."""
    from pbrl_envs.benchmark.registry import registered

    return registered(ENTRY_POINT_GROUP)


def load_learner(name: str, root: str | Path | None = None) -> LearnerFactory:
    """The factory named ``name``: a registered name, an importable ``module:attr`` or ``file.py:Class``.

    Raises:
        ValueError: One line naming ``name`` and the registered learners, or why it cannot be imported.
    """
    from pbrl_envs.benchmark.registry import load_entry

    return load_entry(name, ENTRY_POINT_GROUP, "reward learner", root)


def describe(factory: Any) -> str:
    """A learner's one-line description: its ``description``, else its docstring's first line."""
    from pbrl_envs.benchmark.registry import describe as describe_algorithm

    return describe_algorithm(factory)


def build(factory: LearnerFactory, name: str, config: RewardLearnerConfig) -> RewardLearner:
    """``factory(config)``, checked to be a :class:`RewardLearner` (a one-line ``ValueError`` if not)."""
    learner = factory(config)
    if not isinstance(learner, RewardLearner):
        missing = [m for m in ("fit_session", "reward") if not callable(getattr(learner, m, None))]
        raise ValueError(
            f"reward learner {name!r} built a {type(learner).__name__} without {' and '.join(missing)}; a "
            "learner needs fit_session(obs_a, act_a, obs_b, act_b, labels) and reward(obs, act)"
        )
    return learner


def checked_rewards(learner: Any, obs: np.ndarray, act: np.ndarray, name: str = "the learner") -> np.ndarray:
    """``learner.reward(obs, act)`` as float64 ``(M,)``; a one-line ``ValueError`` for a wrong shape or NaN.

    Raises:
        ValueError: Not one number per transition, or a NaN or infinite one.
    """
    out = learner.reward(obs, act)
    detach = getattr(out, "detach", None)  # a torch tensor
    values = np.asarray(detach().cpu().numpy() if callable(detach) else out, dtype=np.float64)
    call = f"reward learner {name}: reward(obs {obs.shape}, act {act.shape})"
    if values.shape != (len(obs),):
        raise ValueError(
            f"{call} returned shape {values.shape}; the track needs one reward per transition, shape "
            f"({len(obs)},)"
        )
    bad = ~np.isfinite(values)
    if bad.any():
        raise ValueError(
            f"{call} returned {values[bad][0]} at {int(bad.sum())} of {len(obs)} transitions; the track "
            "needs a finite reward per transition"
        )
    return values


def mask(learner: Any, hook: str, seen: int, name: str = "the learner") -> np.ndarray | None:
    """The learner's optional ``trusted()`` or ``flipped()`` mask over the ``seen`` labels, checked.

    ``None`` where the learner's class has no such method.

    Raises:
        ValueError: The mask is not ``seen`` booleans (one line).
    """
    from pbrl_envs.benchmark.algorithm import optional_method

    method = optional_method(learner, hook)
    if method is None:
        return None
    values = np.asarray(method())
    if values.shape != (seen,) or values.dtype != np.bool_:
        raise ValueError(
            f"reward learner {name}: {hook}() returned {values.dtype} of shape {values.shape}; the track "
            f"needs a bool mask over the {seen} labels seen so far, shape ({seen},)"
        )
    return values
