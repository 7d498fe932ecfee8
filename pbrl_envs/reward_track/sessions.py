"""The track's sampler and the teacher's labels: every learner of a cell meets the same pairs and noise.

**Training pairs.** ``labels`` distinct pairs of different training-pool segments (a pair and its swap
count as one; which comes first is drawn too), drawn uniformly by :func:`distinct_pairs` from a generator
keyed on the cell's seed alone (:func:`pair_rng`), in blocks of :data:`BLOCK` candidates: the first ``k``
pairs of a longer draw are the pairs of a shorter one, so a cell with 1000 labels asks the 500 of a cell
with 500 first. Session ``s`` (from 1) is pairs ``(s - 1) * per_session`` to ``s * per_session``.

**Labels.** The teacher is :func:`pbrl_envs.make_teacher` of the cell's teacher spec (any spec:
``mistake0.3``, ``skip0.1_mistake0.1``, ``stochastic1``...), the same code that labels an env's queries,
with the RL track's teacher seed of the cell seed (:func:`pbrl_envs.benchmark.cell.teacher_seed`) and
the pool's segment indices as the pair keys. The teacher's noise is keyed on (teacher seed, pair) and
does not depend on its spec, so across the teachers of a sweep every learner meets the same pairs, and a
pair that a ``mistake0.1`` teacher corrupts a ``mistake0.3`` teacher corrupts too. The skip and equal
thresholds' mean step reward is the training pool's. A skipped query (NaN) costs a label but is not
passed to the learner.

**Held-out pairs.** ``heldout_pairs`` distinct pairs of held-out segments (fewer where the held-out pool
has fewer), from their own generator of the seed, with the rational label of their true returns
(:func:`pbrl_envs.teachers.rational_label`) and the clear-gap mask of
:func:`pbrl_envs.benchmark.heldout.clear_gap` against the standard deviation of the held-out segments'
returns (the definitions of the RL track's held-out measurement and of ``reward_robustness.py``).

Example:
    >>> rng = np.random.default_rng(0)
    >>> first, second = distinct_pairs(np.arange(5), 10, rng)
    >>> len({(min(a, b), max(a, b)) for a, b in zip(first, second)}), bool((first != second).all())
    (10, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pbrl_envs.benchmark.heldout import CLEAR_GAP, clear_gap
from pbrl_envs.reward_track.crowd import TrackTeacher, parse_track_teacher
from pbrl_envs.reward_track.pools import Pool
from pbrl_envs.teachers import CrowdLabels, Labels, make_teacher, rational_label

BLOCK = 1024
"""Candidate pairs per draw of :func:`distinct_pairs`."""
_PAIRS, _HELDOUT = 0x7A125, 0x4E1D0
"""Mixed into the cell's seed: the training and the held-out draws' streams."""


def pair_rng(seed: int, heldout: bool = False) -> np.random.Generator:
    """The generator of a cell seed's training (or held-out) pairs: the same for every learner and teacher."""
    return np.random.default_rng([seed, _HELDOUT if heldout else _PAIRS])


def distinct_pairs(
    segments: np.ndarray, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` distinct unordered pairs of different entries of ``segments``, uniformly, prefix-stable.

    Raises:
        ValueError: ``segments`` hold fewer than ``count`` distinct pairs.
    """
    possible = len(segments) * (len(segments) - 1) // 2
    if count > possible:
        raise ValueError(
            f"{count} pairs asked, but the pool's {len(segments)} segments hold {possible} distinct pairs: "
            "ask fewer labels or make a bigger pool (more episodes)"
        )
    chosen: dict[tuple[int, int], tuple[int, int]] = {}
    while len(chosen) < count:
        for a, b in segments[rng.integers(len(segments), size=(BLOCK, 2))].tolist():
            if a != b and len(chosen) < count:
                chosen.setdefault((min(a, b), max(a, b)), (a, b))
    pairs = np.array(list(chosen.values()), dtype=np.int64).reshape(-1, 2)
    return pairs[:, 0], pairs[:, 1]


def parse_teacher(spec: str) -> TrackTeacher:
    """The teacher of a spec string; one line naming it and the allowed forms if it does not parse.

    Any scripted teacher or crowd spec, a crowd's with ``+majority`` or another aggregator
    (:mod:`pbrl_envs.reward_track.crowd`). ``human`` is refused: people label through ``pbrl-label``, not a
    sweep.
    """
    if spec == "human":
        raise ValueError("teacher 'human': the reward track labels with scripted teachers only")
    try:
        return parse_track_teacher(spec)
    except ValueError as error:
        raise ValueError(f"teacher {spec!r} does not parse: {error}") from None


@dataclass(frozen=True)
class LabelledPairs:
    """A cell's training pairs and the teacher's answers, ``N`` of them, in the order asked.

    A crowd's ``N`` are its member labels: ``k`` rows a pair, side by side (``answer.pair``,
    ``answer.labeller``, :class:`pbrl_envs.teachers.CrowdLabels`).

    Attributes:
        first: int64 ``(N,)``: the first segment's index in the pool.
        second: int64 ``(N,)``: the second's.
        session: int64 ``(N,)``: the session that asks it, from 1.
        answer: The teacher's labels and their truth (:class:`pbrl_envs.Labels`).
    """

    first: np.ndarray
    second: np.ndarray
    session: np.ndarray
    answer: Labels

    @property
    def sessions(self) -> int:
        """Sessions of the cell."""
        return int(self.session.max()) if len(self.session) else 0

    def rows(self, session: int) -> np.ndarray:
        """The session's answered (not skipped) pairs, as row indices."""
        return np.flatnonzero((self.session == session) & ~self.answer.skipped)


def training_pairs(
    pool: Pool, teacher: str, seed: int, labels: int, per_session: int
) -> LabelledPairs:  # fmt: skip
    """``labels`` training pairs of the cell seed ``seed``, in sessions of ``per_session``, labelled."""
    from pbrl_envs.benchmark.cell import teacher_seed

    config = parse_teacher(teacher)
    k = config.redundancy  # a crowd's k labels a pair: labels // k pairs, a pair's labels in one session
    first, second = distinct_pairs(pool.train, labels // k, pair_rng(seed))
    answer = make_teacher(config.config, seed=teacher_seed(seed)).label(
        pool.rewards[first], pool.rewards[second], first, second, float(pool.rewards[pool.train].mean())
    )
    session = np.arange(len(first), dtype=np.int64) // max(1, per_session // k) + 1
    if isinstance(answer, CrowdLabels):
        first, second, session = first[answer.pair], second[answer.pair], session[answer.pair]
    return LabelledPairs(first, second, session, answer)


@dataclass(frozen=True)
class HeldOut:
    """A cell's held-out pairs with their truth, ``N`` of them.

    Attributes:
        first: int64 ``(N,)``: pool indices of the first segments.
        second: int64 ``(N,)``: of the second segments.
        rational: float64 ``(N,)``: the rational label (0 first preferred, 1 second, 0.5 tie).
        clear: bool ``(N,)``: the pair's true returns are a clear gap apart.
    """

    first: np.ndarray
    second: np.ndarray
    rational: np.ndarray
    clear: np.ndarray


def heldout_pairs(pool: Pool, seed: int, count: int, gap: float = CLEAR_GAP) -> HeldOut:
    """Up to ``count`` distinct held-out pairs of the cell seed ``seed``, labelled rationally."""
    segments = pool.heldout
    count = min(count, len(segments) * (len(segments) - 1) // 2)
    first, second = distinct_pairs(segments, count, pair_rng(seed, heldout=True))
    returns = pool.returns
    spread = float(returns[segments].std()) if len(segments) else float("nan")
    return HeldOut(first, second, rational_label(returns[first], returns[second]),
                   clear_gap(returns[first], returns[second], spread, gap))  # fmt: skip
