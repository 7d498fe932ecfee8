"""Aggregate statistics over runs, as rliable defines them (Agarwal et al., 2021), in plain NumPy.

Scores are arrays of shape ``(runs, tasks)``: one final score per run (seed) and task. Every interval is
a percentile interval of a *stratified* bootstrap: runs are resampled with replacement within each task,
so every task keeps its weight. All randomness comes from the ``np.random.Generator`` passed in (rliable
draws from NumPy's global RNG, which is why this is not rliable itself).

``tests/benchmark/test_stats.py`` runs rliable 1.2.0 on the same score matrices: the IQM and the
probability of improvement equal rliable's ``metrics.aggregate_iqm`` and
``metrics.probability_of_improvement`` to 1e-12, and the intervals equal ``library.get_interval_estimates``'
(percentile method) within four Monte-Carlo standard errors of the bootstrap.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

Aggregate = Callable[[np.ndarray], float]
"""A statistic of a ``(runs, tasks)`` score matrix."""


def mean_and_std(scores: np.ndarray) -> tuple[float, float]:
    """Mean and sample standard deviation (``ddof=1``) over all runs, as the paper reports them.

    Example:
        >>> mean_and_std(np.array([[1.0], [2.0], [6.0]]))
        (3.0, 2.6457513110645907)
    """
    flat = _scores(scores).ravel()
    return float(flat.mean()), float(flat.std(ddof=1)) if flat.size > 1 else 0.0


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean: the mean of all scores after cutting ``int(0.25 * n)`` from each end.

    This is rliable's ``aggregate_iqm`` (``scipy.stats.trim_mean(scores, 0.25, axis=None)``).

    Example:
        >>> iqm(np.array([[1.0], [2.0], [3.0], [100.0]]))
        2.5
    """
    flat = np.sort(_scores(scores).ravel())
    cut = int(0.25 * flat.size)
    return float(flat[cut : flat.size - cut].mean())


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y): per task, the chance a random run of ``x`` beats one of ``y`` (ties count half), averaged.

    Example:
        >>> probability_of_improvement(np.array([[2.0], [3.0]]), np.array([[1.0], [3.0]]))
        0.625
    """
    x, y = _scores(x), _scores(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x has {x.shape[1]} tasks and y has {y.shape[1]}: they must match")
    return probability_of_improvement_per_task(list(x.T), list(y.T))


def probability_of_improvement_per_task(xs: Sequence[np.ndarray], ys: Sequence[np.ndarray]) -> float:
    """:func:`probability_of_improvement` where each task has its own run counts: ``xs[t]``, ``ys[t]``.

    The same definition (per task, then the mean over tasks), so a task with 5 seeds keeps all 5 beside
    one with 3 instead of being cut to a ``(3, tasks)`` matrix.

    Example:
        >>> probability_of_improvement_per_task([np.array([2.0, 3.0]), np.array([5.0])],
        ...                                     [np.array([1.0, 3.0]), np.array([4.0, 6.0, 7.0])])
        0.47916666666666663
    """
    xs, ys = _tasks(xs), _tasks(ys)
    if len(xs) != len(ys):
        raise ValueError(f"x has {len(xs)} tasks and y has {len(ys)}: they must match")
    pairs = zip(xs, ys, strict=True)
    per_task = [np.mean((x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])) for x, y in pairs]
    return float(np.mean(per_task))


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap confidence interval."""

    estimate: float
    low: float
    high: float


def stratified_bootstrap(
    aggregate: Aggregate,
    scores: np.ndarray,
    rng: np.random.Generator,
    repetitions: int = 2000,
    confidence: float = 0.95,
) -> Interval:
    """``aggregate(scores)`` with a percentile interval of a stratified bootstrap over runs.

    Example:
        >>> scores = np.array([[1.0, 5.0], [2.0, 6.0], [3.0, 7.0]])
        >>> interval = stratified_bootstrap(iqm, scores, np.random.default_rng(0), repetitions=500)
        >>> interval.low <= interval.estimate <= interval.high
        True
    """
    scores = _scores(scores)
    samples = np.array([aggregate(_resample(scores, rng)) for _ in range(repetitions)])
    return _percentile_interval(aggregate(scores), samples, confidence)


def probability_of_improvement_interval(
    x: np.ndarray,
    y: np.ndarray,
    rng: np.random.Generator,
    repetitions: int = 2000,
    confidence: float = 0.95,
) -> Interval:
    """:func:`probability_of_improvement` with a stratified-bootstrap interval (both sets resampled)."""
    x, y = _scores(x), _scores(y)
    samples = np.array(
        [probability_of_improvement(_resample(x, rng), _resample(y, rng)) for _ in range(repetitions)]
    )
    return _percentile_interval(probability_of_improvement(x, y), samples, confidence)


def probability_of_improvement_per_task_interval(
    xs: Sequence[np.ndarray],
    ys: Sequence[np.ndarray],
    rng: np.random.Generator,
    repetitions: int = 2000,
    confidence: float = 0.95,
) -> Interval:
    """:func:`probability_of_improvement_per_task` with a stratified-bootstrap interval.

    Runs are resampled with replacement within each task and algorithm, each at its own count.
    """
    xs, ys = _tasks(xs), _tasks(ys)

    def resample(tasks: list[np.ndarray]) -> list[np.ndarray]:
        return [runs[rng.integers(0, len(runs), size=len(runs))] for runs in tasks]

    samples = np.array(
        [probability_of_improvement_per_task(resample(xs), resample(ys)) for _ in range(repetitions)]
    )
    return _percentile_interval(probability_of_improvement_per_task(xs, ys), samples, confidence)


def _tasks(tasks: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Each task's runs as a flat float array, checked like :func:`_scores` checks a matrix."""
    arrays = [np.asarray(runs, dtype=np.float64).ravel() for runs in tasks]
    if not arrays or any(a.size == 0 for a in arrays):
        raise ValueError("scores must be a non-empty list of tasks, each with at least one run")
    if not all(np.isfinite(a).all() for a in arrays):
        raise ValueError("scores must be finite")
    return arrays


def _percentile_interval(estimate: float, samples: np.ndarray, confidence: float) -> Interval:
    """``estimate`` with the central ``confidence`` percentile interval of its bootstrap ``samples``."""
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(samples, [tail, 100 - tail])
    return Interval(estimate, float(low), float(high))


def _resample(scores: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Resample runs with replacement, independently within each task (column)."""
    runs, tasks = scores.shape
    rows = rng.integers(0, runs, size=(runs, tasks))
    return scores[rows, np.arange(tasks)]


def _scores(scores: np.ndarray) -> np.ndarray:
    array = np.asarray(scores, dtype=np.float64)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] == 0:
        raise ValueError(f"scores must be a non-empty (runs, tasks) array, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError("scores must be finite")
    return array
