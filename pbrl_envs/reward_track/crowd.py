"""Crowd teachers in the reward track: ``k`` labels a pair at equal total labels, aggregated or not.

A cell's teacher may be any crowd spec (:mod:`pbrl_envs.teachers.crowd`): ``crowdmixed`` asks each pair of
one member, ``crowdmixed_k3`` of three, and the cell's ``labels`` count member labels, so a ``_k3`` cell
asks a third as many pairs (the first third of the ``k = 1`` cell's pairs: the draw is prefix-stable).
A pair's ``k`` labels are in one session (sessions of ``per_session // k`` pairs).

``+{aggregator}`` after a crowd spec (``crowdmixed_k3+majority``, ``crowdmixed_k3+dawid-skene``) makes the
track aggregate each session's labels with crowd-kit (:func:`pbrl_envs.aggregate_labels`, the ``[crowd]``
extra) before the learner sees them: one label a pair, which counts as corrupted where it differs from
the rational label. Without it a crowd's member labels reach the learner as pairs of their own.

Example:
    >>> teacher = parse_track_teacher("crowdmixed_k3+majority")
    >>> teacher.name, teacher.redundancy, teacher.aggregate, round(teacher.eps_mistake, 3)
    ('crowdmixed_k3+majority', 3, 'majority', 0.21)
    >>> parse_track_teacher("mistake0.30").name
    'mistake0.3'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pbrl_envs.teachers import CrowdConfig, TeacherConfig, parse_spec
from pbrl_envs.teachers.aggregate import AGGREGATORS

if TYPE_CHECKING:
    from pbrl_envs.reward_track.sessions import LabelledPairs


@dataclass(frozen=True)
class TrackTeacher:
    """A reward-track teacher: a scripted teacher or crowd, and the aggregator the track applies.

    Attributes:
        config: The teacher's or crowd's config.
        aggregate: A key of :data:`pbrl_envs.teachers.aggregate.AGGREGATORS`, or ``None``.
    """

    config: TeacherConfig | CrowdConfig
    aggregate: str | None = None

    @property
    def name(self) -> str:
        """The canonical spec, ``+aggregator`` included."""
        return self.config.name + (f"+{self.aggregate}" if self.aggregate else "")

    @property
    def eps_mistake(self) -> float:
        """The teacher's mistake rate (a crowd's: its members' mean)."""
        return float(self.config.eps_mistake)

    @property
    def redundancy(self) -> int:
        """Labels a pair (``k``)."""
        return self.config.redundancy if isinstance(self.config, CrowdConfig) else 1


def parse_track_teacher(spec: str) -> TrackTeacher:
    """The teacher of a reward-track spec: any teacher spec, a crowd's optionally with ``+aggregator``.

    Raises:
        ValueError: One line naming the bad part (see :func:`pbrl_envs.teachers.parse_spec`), an unknown
            aggregator, or an aggregator after a single teacher's spec.
    """
    base, plus, aggregate = spec.partition("+")
    config = parse_spec(base)
    if not plus:
        return TrackTeacher(config)
    if aggregate not in AGGREGATORS:
        raise ValueError(
            f"unknown aggregator {aggregate!r} in teacher {spec!r}; allowed: {', '.join(AGGREGATORS)}"
        )
    if not isinstance(config, CrowdConfig):
        raise ValueError(
            f"teacher {spec!r}: only a crowd's labels are aggregated (e.g. crowdmixed_k3+{aggregate})"
        )
    return TrackTeacher(config, aggregate)


def session_batch(
    pairs: LabelledPairs, session: int, teacher: TrackTeacher
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The rows a session gives the learner, their labels and whether each is corrupted.

    Returns:
        int64 ``(G,)`` rows of ``pairs`` (with an aggregator: each pair's first answered row), float32
        ``(G,)`` labels, bool ``(G,)`` corrupted (the label is not the rational one).
    """
    rows = pairs.rows(session)
    answer = pairs.answer
    if teacher.aggregate is None or not len(rows):
        return rows, answer.labels[rows], answer.corrupted[rows]
    from pbrl_envs import aggregate_labels, first_rows

    config: Any = teacher.config
    names = np.asarray(config.labellers)[answer.labeller[rows]]
    found = aggregate_labels(answer.pair[rows], names, answer.labels[rows], teacher.aggregate)
    chosen = rows[first_rows(answer.pair[rows], found.pair)]
    return chosen, found.labels, found.labels != answer.rational[chosen]


def crowd_record(pairs: LabelledPairs, teacher: TrackTeacher) -> dict[str, Any] | None:
    """A crowd cell's record entry: ``k``, the aggregator, pairs asked, each member's true accuracy."""
    if not isinstance(teacher.config, CrowdConfig):
        return None
    answer = pairs.answer
    names = np.asarray(teacher.config.labellers)[answer.labeller]
    answered = ~answer.skipped
    accuracy = {
        name: float((~answer.corrupted[answered & (names == name)]).mean())
        for name in teacher.config.labellers
        if (answered & (names == name)).any()
    }  # fmt: skip
    return {
        "redundancy": teacher.redundancy, "aggregate": teacher.aggregate,
        "pairs": int(len(np.unique(answer.pair))), "member_accuracy": accuracy,
        "label_accuracy": float((~answer.corrupted[answered]).mean()) if answered.any() else None,
    }  # fmt: skip
