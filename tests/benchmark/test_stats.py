"""The statistics against values computed by hand (and against scipy where it defines the same thing)."""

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


def test_docstring_examples_run():
    result = doctest.testmod(stats)
    assert result.attempted > 0 and result.failed == 0
