"""The statistics against values computed by hand, against scipy, and against rliable 1.2.0 itself."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from scipy.stats import trim_mean

from pbrl_envs.benchmark import stats


def test_mean_and_std_use_the_sample_std():
    assert stats.mean_and_std(np.array([[1.0, 2.0], [3.0, 6.0]])) == pytest.approx(
        (3.0, np.std([1, 2, 3, 6], ddof=1))
    )
    assert stats.mean_and_std(np.array([5.0])) == (5.0, 0.0)


@pytest.mark.parametrize("n", [4, 5, 7, 8, 10, 13])
def test_iqm_is_scipys_trim_mean(n):
    scores = np.random.default_rng(n).normal(size=(n, 3))
    assert stats.iqm(scores) == pytest.approx(trim_mean(scores, 0.25, axis=None))


def test_iqm_by_hand():
    # 8 scores, sorted 0..7 with an outlier: the middle four are 2, 3, 4, 5.
    scores = np.array([[7.0, 0.0], [1000.0, 2.0], [3.0, 1.0], [5.0, 4.0]])
    assert stats.iqm(scores) == pytest.approx((2 + 3 + 4 + 5) / 4)


def test_probability_of_improvement_by_hand():
    x = np.array([[1.0, 10.0], [3.0, 10.0]])
    y = np.array([[2.0, 10.0], [2.0, 0.0]])
    # task 0: pairs (1>2 no, 1>2 no, 3>2 yes, 3>2 yes) = 0.5; task 1: (tie, yes, tie, yes) = 0.75
    assert stats.probability_of_improvement(x, y) == pytest.approx((0.5 + 0.75) / 2)
    assert stats.probability_of_improvement(y, x) == pytest.approx(1 - (0.5 + 0.75) / 2)


def test_stratified_bootstrap_resamples_within_each_task():
    rng = np.random.default_rng(0)
    # Task 0 is constant, so any within-task resample keeps its column mean at 1; task 1 varies.
    scores = np.array([[1.0, 0.0], [1.0, 10.0], [1.0, 20.0]])
    column0 = stats.stratified_bootstrap(lambda s: float(s[:, 0].mean()), scores, rng, repetitions=200)
    assert (column0.estimate, column0.low, column0.high) == (1.0, 1.0, 1.0)
    column1 = stats.stratified_bootstrap(lambda s: float(s[:, 1].mean()), scores, rng, repetitions=2000)
    assert column1.estimate == 10.0 and 0.0 <= column1.low < 10.0 < column1.high <= 20.0


def test_bootstrap_is_seeded():
    scores = np.random.default_rng(1).normal(size=(5, 2))
    a = stats.stratified_bootstrap(stats.iqm, scores, np.random.default_rng(3), repetitions=300)
    b = stats.stratified_bootstrap(stats.iqm, scores, np.random.default_rng(3), repetitions=300)
    c = stats.stratified_bootstrap(stats.iqm, scores, np.random.default_rng(4), repetitions=300)
    assert a == b and a != c


def test_probability_of_improvement_interval_brackets_the_estimate():
    rng = np.random.default_rng(0)
    x, y = rng.normal(1.0, 1.0, size=(10, 2)), rng.normal(0.0, 1.0, size=(10, 2))
    interval = stats.probability_of_improvement_interval(x, y, np.random.default_rng(1), repetitions=500)
    assert interval.low <= interval.estimate <= interval.high
    assert interval.estimate > 0.5


@pytest.mark.parametrize(
    ("bad", "match"),
    [(np.zeros((0, 2)), "non-empty"), (np.zeros((2, 2, 2)), "non-empty"), (np.array([[np.nan]]), "finite")],
)
def test_bad_scores_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        stats.iqm(bad)


def test_mismatched_tasks_are_refused():
    with pytest.raises(ValueError, match="x has 2 tasks and y has 3"):
        stats.probability_of_improvement(np.zeros((2, 2)), np.zeros((2, 3)))


def test_per_task_probability_of_improvement_keeps_each_tasks_run_count():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(6, 3)), rng.normal(size=(4, 3))
    matrix = stats.probability_of_improvement(x, y)
    assert stats.probability_of_improvement_per_task(list(x.T), list(y.T)) == matrix
    xs, ys = [x[:, 0], x[:3, 1]], [y[:, 0], y[:2, 1]]  # task 2 with fewer runs: its own pairs only
    expected = (np.mean(x[:, 0, None] > y[None, :, 0]) + np.mean(x[:3, 1, None] > y[None, :2, 1])) / 2
    assert stats.probability_of_improvement_per_task(xs, ys) == pytest.approx(expected)
    interval = stats.probability_of_improvement_per_task_interval(xs, ys, np.random.default_rng(0), 300)
    assert interval.low <= interval.estimate <= interval.high and interval.estimate == pytest.approx(expected)
    again = stats.probability_of_improvement_per_task_interval(xs, ys, np.random.default_rng(0), 300)
    assert again == interval  # the generator decides the bootstrap
    with pytest.raises(ValueError, match="x has 2 tasks and y has 1"):
        stats.probability_of_improvement_per_task(xs, ys[:1])
    with pytest.raises(ValueError, match="each with at least one run"):
        stats.probability_of_improvement_per_task([x[:, 0], np.array([])], ys)
    with pytest.raises(ValueError, match="finite"):
        stats.probability_of_improvement_per_task([np.array([np.inf]), x[:, 1]], ys)


def test_docstring_examples_run():
    result = doctest.testmod(stats)
    assert result.attempted > 0 and result.failed == 0


# ------------------------------------------------------------------------------ against rliable itself
# rliable 1.2.0 (the test extra) on the same score matrices: its point estimates exactly, its intervals
# within bootstrap error. rliable's bootstrap draws from NumPy's global RNG (``np.random.choice``), so it
# is seeded here and the global state restored afterwards; ours takes a Generator.
MATRICES = {
    "5x1": np.random.default_rng(10).normal(500.0, 150.0, size=(5, 1)),
    "10x3": np.random.default_rng(11).gamma(2.0, 100.0, size=(10, 3)),
    "ties 8x2": np.random.default_rng(12).integers(0, 5, size=(8, 2)).astype(float),
}


def _rliable_interval(func, *scores, reps, seed):
    from rliable import library

    state = np.random.get_state()  # noqa: NPY002  (rliable reads the global RNG: seed it, then restore)
    np.random.seed(seed)  # noqa: NPY002
    try:
        points, intervals = library.get_interval_estimates(
            {"x": scores[0] if len(scores) == 1 else list(scores)}, func, reps=reps
        )
    finally:
        np.random.set_state(state)  # noqa: NPY002
    return float(np.squeeze(points["x"])), np.asarray(intervals["x"]).ravel()


@pytest.mark.parametrize("name", list(MATRICES))
def test_point_estimates_are_rliables(name):
    from rliable import metrics

    x = MATRICES[name]
    y = x[::-1] * 0.9 + 1.0
    assert stats.iqm(x) == pytest.approx(metrics.aggregate_iqm(x), rel=1e-12)
    assert stats.probability_of_improvement(x, y) == pytest.approx(
        metrics.probability_of_improvement(x, y), rel=1e-12
    )
    assert stats.probability_of_improvement(x, x) == metrics.probability_of_improvement(x, x) == 0.5


def _within_bootstrap_error(ours, theirs):
    """Our bounds over several seeds against rliable's one run: within 4 Monte-Carlo standard errors."""
    ours = np.array([[i.low, i.high] for i in ours])
    error = ours.std(axis=0, ddof=1) * np.sqrt(1 + 1 / len(ours))  # two independent runs' difference
    gap = np.abs(ours.mean(axis=0) - theirs)
    assert np.all(gap <= 4 * error + 1e-9), (ours.mean(axis=0), theirs, error)
    return gap, error


@pytest.mark.parametrize("name", list(MATRICES))
def test_iqm_intervals_match_rliables_within_bootstrap_error(name):
    from rliable import metrics

    x, reps = MATRICES[name], 3000
    point, theirs = _rliable_interval(lambda s: np.array([metrics.aggregate_iqm(s)]), x, reps=reps, seed=0)
    ours = [stats.stratified_bootstrap(stats.iqm, x, np.random.default_rng(s), reps) for s in range(6)]
    assert all(i.estimate == pytest.approx(point, rel=1e-12) for i in ours)
    gap, error = _within_bootstrap_error(ours, theirs)
    assert np.all(error < 0.05 * (x.max() - x.min()))  # the check is tight: errors small next to the data


@pytest.mark.parametrize("name", ["5x1", "10x3"])
def test_probability_of_improvement_intervals_match_rliables_within_bootstrap_error(name):
    from rliable import metrics

    x = MATRICES[name]
    y = np.random.default_rng(13).permutation(x.ravel()).reshape(x.shape) * 0.95
    point, theirs = _rliable_interval(metrics.probability_of_improvement, x, y, reps=1500, seed=1)
    ours = [
        stats.probability_of_improvement_interval(x, y, np.random.default_rng(s), 1500) for s in range(6)
    ]
    assert all(i.estimate == pytest.approx(point, rel=1e-12) for i in ours)
    gap, error = _within_bootstrap_error(ours, theirs)
    assert np.all(error < 0.05)
