"""``PbRLEnv``'s segment and query API: the budget, segments by step id, the teacher's answers, the log.

:class:`QueryMixin` holds the methods an algorithm asks for feedback with (:meth:`~QueryMixin.query`,
:meth:`~QueryMixin.segments`, :meth:`~QueryMixin.segment_starts`, :meth:`~QueryMixin.feedback_log`...);
:class:`pbrl_envs.env.PbRLEnv` mixes it in and owns the run state it reads (the history, the teacher, the
counters), which :meth:`pbrl_envs.env.PbRLEnv.reset` starts.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from pbrl_envs.feedback import Feedback, FeedbackBudgetExceeded, FeedbackLog
from pbrl_envs.history import History, Segment
from pbrl_envs.teachers import CrowdConfig, CrowdLabels, CrowdTeacher, Labels, ScriptedTeacher, TeacherConfig

if TYPE_CHECKING:
    from pbrl_envs.human.teacher import HumanTeacher
    from pbrl_envs.protocol import Protocol

RECENT_EPISODES = 10
"""Completed episodes whose mean per-step true reward sets the equal and skip thresholds."""


class QueryMixin:
    """The budgeted query API and the segment accessors of :class:`pbrl_envs.env.PbRLEnv`."""

    # Set by PbRLEnv (its __init__ and its run start) and read here.
    segment_length: int
    protocol: Protocol
    human: HumanTeacher | None
    teacher_config: TeacherConfig | CrowdConfig
    _history: History
    _teacher: ScriptedTeacher | CrowdTeacher
    _recent: deque[tuple[float, int]]
    _feedback_used: int
    _feedback_refused: int
    _log_chunks: list[FeedbackLog]
    _log_cache: FeedbackLog | None
    _answered: dict[tuple[int, int], int]

    @property
    def labels_per_pair(self) -> int:
        """Labels each asked pair gets, and costs: a crowd's redundancy ``k``, else 1."""
        return self.teacher_config.redundancy if isinstance(self.teacher_config, CrowdConfig) else 1

    @property
    def feedback_left(self) -> int:
        """Labels the run may still ask for."""
        return self.protocol.total_feedback - self._feedback_used

    @property
    def feedback_used(self) -> int:
        """Labels asked for so far in this run (skipped ones included)."""
        return self._feedback_used

    @property
    def feedback_refused(self) -> int:
        """Pairs :meth:`query` refused in this run because they exceeded the budget (never charged)."""
        return self._feedback_refused

    @property
    def num_steps(self) -> int:
        """Transitions taken in this run; the next step id."""
        return self._history.num_steps

    @property
    def oldest_step_id(self) -> int:
        """The oldest step id that can still be queried."""
        return self._history.oldest_id

    def query(self, starts0: Any, starts1: Any) -> Feedback:
        """Ask the teacher which segment of each pair it prefers.

        Each start is the step id of a segment's first transition; the segment's ``segment_length`` steps
        must all have been taken, still be held, and lie inside one episode. The same pair always gets the
        same answer (mirrored when swapped), because the noise is keyed on (teacher seed, pair). Every label
        costs one unit of budget, skipped ones too. A query that fails charges nothing.

        A crowd teacher with redundancy ``k`` (:attr:`labels_per_pair`) answers each pair with ``k`` labels
        by ``k`` of its members (the same members for the same pair, whatever the order of queries), each
        charged: the feedback then has ``k`` rows a pair, side by side, with ``Feedback.pair`` saying which
        pair and ``Feedback.labellers`` who. One label a pair otherwise, in the order asked.

        Raises:
            ValueError: Starts of different lengths, not integers, negative, not taken yet, evicted, or
                crossing an episode boundary; or a query before any step.
            FeedbackBudgetExceeded: More labels than :attr:`feedback_left`.
        """
        try:
            s0, s1 = self._checked_pairs(starts0, starts1)
        except FeedbackBudgetExceeded as error:
            self._feedback_refused += error.requested
            raise
        length = self.segment_length
        rewards = self._history.rewards
        answer = self._teacher.label(
            rewards[self._history.slots(s0, length)],
            rewards[self._history.slots(s1, length)],
            s0,
            s1,
            self._mean_step_reward(),
        )
        if self.human is not None:
            answer = self._ask_human(s0, s1, answer)
        pair, labellers = self._labellers(answer, len(s0))
        rows = {
            "starts0": s0[pair],
            "starts1": s1[pair],
            "labels": answer.labels.copy(),
            "rational": answer.rational.copy(),
            "corrupted": answer.corrupted.copy(),
            "skipped": answer.skipped.copy(),
            "flipped": answer.flipped.copy(),
            "equal": answer.equal.copy(),
            "env_step": np.full(len(pair), self._history.num_steps, dtype=np.int64),
            "labeller": labellers,
        }
        self._reuse_earlier_answers(rows)

        first_id = self._log_size()
        query_ids = np.arange(first_id, first_id + len(pair), dtype=np.int64)
        for i, key in enumerate(_pair_keys(s0, s1)):
            self._answered.setdefault(key, first_id + i * self.labels_per_pair)
        self._log_chunks.append(FeedbackLog(**rows))
        self._log_cache = None
        self._feedback_used += len(pair)
        # The caller's own copies: editing them in place leaves the log (and later answers) alone.
        return Feedback(
            labels=rows["labels"].copy(), starts0=rows["starts0"].copy(), starts1=rows["starts1"].copy(),
            query_ids=query_ids, labellers=labellers.copy(), pair=pair,
        )  # fmt: skip

    def _labellers(self, answer: Labels, pairs: int) -> tuple[np.ndarray, np.ndarray]:
        """Which pair each of ``answer``'s rows is of, int64, and who gave it, str (``""``: no id)."""
        if isinstance(answer, CrowdLabels):
            names = np.array(self.teacher_config.labellers, dtype=str)  # type: ignore[union-attr]
            return answer.pair.copy(), names[answer.labeller]
        labeller = "" if self.human is None else (self.human.config.labeller or "")
        return np.arange(pairs, dtype=np.int64), np.full(pairs, labeller, dtype=str)

    def check_query(self, starts0: Any, starts1: Any) -> None:
        """Raise exactly the error :meth:`query` would for these pairs, without asking or charging."""
        self._checked_pairs(starts0, starts1)

    def _checked_pairs(self, starts0: Any, starts1: Any) -> tuple[np.ndarray, np.ndarray]:
        s0 = _starts(starts0, "starts0")
        s1 = _starts(starts1, "starts1")
        if len(s0) != len(s1):
            raise ValueError(f"starts0 has {len(s0)} entries but starts1 has {len(s1)}: they must pair up")
        if self._history.num_steps == 0:
            raise ValueError("no step has been taken in this run yet: there are no segments to compare")
        if len(s0) * self.labels_per_pair > self.feedback_left:
            raise FeedbackBudgetExceeded(
                len(s0) * self.labels_per_pair, self.feedback_left, self.labels_per_pair
            )
        self._history.check_starts(s0, self.segment_length, "starts0")
        self._history.check_starts(s1, self.segment_length, "starts1")
        return s0, s1

    def _ask_human(self, s0: np.ndarray, s1: np.ndarray, oracle: Labels) -> Labels:
        """People's labels for the pairs not answered before (those are reused), against the oracle's."""
        assert self.human is not None
        fresh = np.array([key not in self._answered for key in _pair_keys(s0, s1)], dtype=bool)
        labels = np.full(len(s0), np.nan, dtype=np.float32)
        if fresh.any():
            labels[fresh] = self.human.label(self, s0[fresh], s1[fresh])
        skipped = np.isnan(labels)
        return Labels(
            labels=labels,
            rational=oracle.rational.copy(),
            flipped=np.zeros(len(s0), dtype=bool),
            skipped=skipped,
            equal=labels == 0.5,
            corrupted=~skipped & (labels != oracle.rational),
        )

    def _reuse_earlier_answers(self, rows: dict[str, np.ndarray]) -> None:
        """Give a pair asked before exactly its first answer, even if the equal/skip threshold moved."""
        if not self._answered:
            return
        keys = _pair_keys(rows["starts0"], rows["starts1"])
        k = self.labels_per_pair  # a crowd's k rows of a pair: its same k members, in the same order
        hits = [(i, self._answered.get(key)) for i, key in enumerate(keys)]
        hits = [(i, q + i % k) for i, q in hits if q is not None]
        if not hits:
            return
        log = self.feedback_log()
        rows_now, earlier = np.array([i for i, _ in hits]), np.array([q for _, q in hits])
        same_order = log.starts0[earlier] == rows["starts0"][rows_now]
        for name in ("labels", "rational"):
            values = getattr(log, name)[earlier]
            rows[name][rows_now] = np.where(
                same_order, values, np.where(np.isnan(values), values, 1 - values)
            )
        for name in ("corrupted", "skipped", "flipped", "equal"):
            rows[name][rows_now] = getattr(log, name)[earlier]

    def _log_size(self) -> int:
        return sum(len(chunk) for chunk in self._log_chunks)

    def _mean_step_reward(self) -> float:
        """Mean true per-step reward over the last completed episodes (the held steps before any ends)."""
        if self._recent:
            return sum(r for r, _ in self._recent) / sum(n for _, n in self._recent)
        held = np.arange(self._history.oldest_id, self._history.num_steps) % self._history.capacity
        return float(self._history.rewards[held].mean())

    def segment(self, start: int) -> Segment:
        """The observations, actions and step ids of the segment starting at ``start``."""
        return self._history.segment(self._held_start(start), self.segment_length)

    def segments(self, starts: Any) -> tuple[np.ndarray, np.ndarray]:
        """The observations and actions of many segments at once, as arrays.

        Args:
            starts: ``(N,)`` step ids, each the first of a held segment of one episode (as :meth:`query`
                checks them; all are checked before any is read).

        Returns:
            float32 observations ``(N, H, obs_dim)`` (each the one its action was taken in) and float32
            actions ``(N, H, act_dim)``, copies.

        Example:
            >>> import gymnasium as gym, pbrl_envs
            >>> env = gym.make("PbRL/Reacher-oracle-v0")
            >>> _ = env.reset(seed=0)
            >>> for _ in range(100):  # two 50-step episodes
            ...     *_, terminated, truncated, info = env.step(env.action_space.sample())
            ...     if terminated or truncated:
            ...         _ = env.reset()
            >>> starts = env.unwrapped.segment_starts()  # H = 25: steps 0..25 and 50..75 start a segment
            >>> len(starts), starts[[0, 25, 26, -1]].tolist(), info["episode_id"]
            (52, [0, 25, 50, 75], 1)
            >>> observations, actions = env.unwrapped.segments(starts[[0, -1]])
            >>> observations.shape, actions.shape
            ((2, 25, 10), (2, 25, 2))
        """
        array = self._held_starts(starts, "starts")
        slots = self._history.slots(array, self.segment_length)
        return self._history.observations[slots], self._history.actions[slots]

    def segment_starts(self) -> np.ndarray:
        """int64 ``(M,)``, ascending: every step id that :meth:`query` accepts as a start right now.

        Those whose ``segment_length`` steps have all been taken, are still held and lie inside one
        episode. It changes with every step (and the history's eviction); ask it when the pairs are drawn.
        """
        return self._history.segment_starts(self.segment_length)

    def _held_start(self, start: int) -> int:
        """``start`` as an int, if it begins a held segment of one episode; else ``ValueError``."""
        return int(self._held_starts([start], "start")[0])

    def _held_starts(self, starts: Any, name: str) -> np.ndarray:
        """``starts`` as int64 ``(N,)``, if each begins a held segment of one episode; else ``ValueError``."""
        array = _starts(starts, name)
        if array.size and self._history.num_steps == 0:
            raise ValueError("no step has been taken in this run yet: there are no segments")
        self._history.check_starts(array, self.segment_length, name)
        return array

    def segment_physics(self, start: int) -> np.ndarray:
        """float64 ``(H, state_dim)``: the physics state of each step of a segment, for rendering it.

        Raises:
            ValueError: The env does not record physics states (``record_physics=False``), or a bad start.
        """
        if self._history.physics is None:
            raise ValueError("this env does not record physics states: make it with record_physics=True")
        slots = self._history.slots(np.array([self._held_start(start)]), self.segment_length)[0]
        return self._history.physics[slots]

    def feedback_log(self) -> FeedbackLog:
        """Every answered query of this run, with the truth behind it. For evaluation only."""
        if self._log_cache is None:
            self._log_cache = FeedbackLog.concatenate(self._log_chunks)
            self._log_chunks = [self._log_cache]
        return self._log_cache


def _pair_keys(starts0: np.ndarray, starts1: np.ndarray) -> list[tuple[int, int]]:
    """Each pair as (smaller start, larger start): a pair and its swap share one key."""
    return [(min(a, b), max(a, b)) for a, b in zip(starts0.tolist(), starts1.tolist(), strict=True)]


def _starts(values: Any, name: str) -> np.ndarray:
    """Validate query starts: a 1-D sequence of non-negative integers, as int64."""
    array = np.asarray(values)
    if array.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of step ids, got shape {array.shape}")
    if array.size and (array.dtype == bool or not np.issubdtype(array.dtype, np.integer)):
        raise ValueError(
            f"{name} must hold integer step ids, got {array.tolist()[0]!r} (dtype {array.dtype})"
        )
    if array.size and array.dtype.kind == "u" and array.max() > np.iinfo(np.int64).max:
        raise ValueError(f"{name} contains {int(array.max())}, which is beyond any step id")
    array = array.astype(np.int64)
    negative = array < 0
    if negative.any():
        raise ValueError(f"{name} contains {int(array[negative][0])}: step ids are non-negative")
    return array
