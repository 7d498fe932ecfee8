"""Tests for pbrl_envs.teachers: config grammar, pair-keyed noise, and the scripted teachers."""

from __future__ import annotations

import doctest
import math
import re

import numpy as np
import pytest
from scipy import stats

import pbrl_envs.teachers as teachers_pkg
from pbrl_envs.teachers import PAPER_TEACHER_GRID, Labels, ScriptedTeacher, TeacherConfig, make_teacher
from pbrl_envs.teachers import config as config_mod
from pbrl_envs.teachers import noise as noise_mod
from pbrl_envs.teachers import scripted as scripted_mod
from pbrl_envs.teachers.noise import PairNoise, Stream, pair_uniform, resolve_seed, splitmix64

# Any numpy warning (e.g. an overflow in the uint64 mixer) fails the test that triggers it.
pytestmark = pytest.mark.filterwarnings("error")

Z_999 = 3.2905  # two-sided 99.9% normal quantile


def _keys(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Distinct segment ids for n pairs, with roughly half the pairs in swapped (keys0 > keys1) order."""
    rng = np.random.default_rng(seed)
    ids = rng.permutation(10 * n + 10)[: 2 * n].astype(np.int64)
    return ids[:n], ids[n:]


def _distinct_pairs(n: int, h: int = 5, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Reward arrays (n, h) whose two returns differ in every row (by at least 0.5)."""
    rng = np.random.default_rng(seed)
    r0 = rng.normal(size=(n, h))
    r1 = rng.normal(size=(n, h))
    gap = r1.sum(axis=1) - r0.sum(axis=1)
    r1[np.abs(gap) < 0.5, -1] += 1.0
    assert np.all(r1.sum(axis=1) != r0.sum(axis=1))
    return r0, r1


def _in_binomial_band(k: int, n: int, p: float) -> bool:
    """Whether k successes out of n is consistent with rate p at the 99.9% level (exact binomial test)."""
    return stats.binomtest(k, n, p).pvalue > 1e-3


# ----------------------------------------------------------------------------------------------------------
# Oracle
# ----------------------------------------------------------------------------------------------------------


def test_oracle_known_labels_both_orders_and_tie() -> None:
    teacher = ScriptedTeacher("oracle", seed=0)
    r0 = np.array([[1.0, 2.0, 0.0], [3.0, 1.0, 1.0], [1.0, 1.0, 1.0]])  # returns 3, 5, 3
    r1 = np.array([[2.0, 2.0, 1.0], [0.0, 1.0, 1.0], [0.0, 3.0, 0.0]])  # returns 5, 2, 3
    k0, k1 = np.array([0, 2, 4]), np.array([1, 3, 5])
    out = teacher.label(r0, r1, k0, k1, mean_step_reward=1.0)
    np.testing.assert_array_equal(out.labels, [1.0, 0.0, 0.5])
    np.testing.assert_array_equal(out.rational, [1.0, 0.0, 0.5])
    assert out.labels.dtype == np.float32 and out.rational.dtype == np.float32
    assert not out.corrupted.any() and not out.flipped.any() and not out.skipped.any() and not out.equal.any()

    # Same segments in the other order (keys travel with their segments): mirrored labels.
    swapped = teacher.label(r1, r0, k1, k0, mean_step_reward=1.0)
    np.testing.assert_array_equal(swapped.labels, [0.0, 1.0, 0.5])
    # Key order alone does not matter for the oracle: keys0 > keys1 with the same rewards.
    rev_keys = teacher.label(r0, r1, k1, k0, mean_step_reward=1.0)
    np.testing.assert_array_equal(rev_keys.labels, [1.0, 0.0, 0.5])


# ----------------------------------------------------------------------------------------------------------
# Equal
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mean_step_reward", [2.0, -2.0])
def test_equal_threshold_by_hand(mean_step_reward: float) -> None:
    # delta = |eps * H * mean| = 0.1 * 10 * 2 = 2.0 (the absolute value also covers negative-reward tasks).
    h = 10
    teacher = ScriptedTeacher("equal0.1", seed=0)
    r0 = np.zeros((4, h))
    r1 = np.zeros((4, h))
    r1[0, 3] = 1.9  # |diff| 1.9 < 2 -> equal
    r1[1, 3] = 2.1  # |diff| 2.1 > 2 -> rational (second preferred)
    r0[2, 0] = 2.0  # |diff| 2.0, not < 2 -> rational (first preferred)
    r0[3, 5] = -1.5  # |diff| 1.5 -> equal, even though segment 1 is better
    out = teacher.label(r0, r1, np.arange(4), np.arange(4) + 10, mean_step_reward)
    np.testing.assert_array_equal(out.labels, [0.5, 1.0, 0.0, 0.5])
    np.testing.assert_array_equal(out.equal, [True, False, False, True])
    np.testing.assert_array_equal(out.rational, [1.0, 1.0, 0.0, 1.0])
    np.testing.assert_array_equal(out.corrupted, [True, False, False, True])


def test_equal_threshold_follows_mean_step_reward_each_call() -> None:
    teacher = ScriptedTeacher("equal0.1", seed=0)
    r0, r1 = np.zeros((1, 10)), np.full((1, 10), 0.19)  # diff 1.9
    assert teacher.label(r0, r1, [0], [1], 2.0).labels[0] == 0.5  # delta 2.0
    assert teacher.label(r0, r1, [0], [1], 1.0).labels[0] == 1.0  # delta 1.0 (no eps**2 state)
    assert teacher.label(r0, r1, [0], [1], 2.0).labels[0] == 0.5


# ----------------------------------------------------------------------------------------------------------
# Skip
# ----------------------------------------------------------------------------------------------------------


def test_skip_threshold_by_hand() -> None:
    # delta = eps * H * mean = 0.1 * 10 * 3 = 3.0
    h = 10
    teacher = ScriptedTeacher("skip0.1", seed=0)
    r0 = np.zeros((3, h))
    r1 = np.zeros((3, h))
    r0[0, 0], r1[0, 0] = 2.9, 1.0  # both below 3 -> skipped
    r0[1, 0], r1[1, 0] = 3.1, 1.0  # one above -> labelled, first preferred
    r0[2, 0], r1[2, 0] = 1.0, 4.0  # one above -> labelled, second preferred
    out = teacher.label(r0, r1, np.array([0, 1, 2]), np.array([5, 6, 7]), mean_step_reward=3.0)
    assert np.isnan(out.labels[0]) and out.labels[1] == 0.0 and out.labels[2] == 1.0
    np.testing.assert_array_equal(out.skipped, [True, False, False])
    np.testing.assert_array_equal(out.rational, [0.0, 0.0, 1.0])  # rational is kept for skipped rows
    assert not out.corrupted.any() and not out.equal.any()
    # A larger mean raises the threshold: now every row is skipped.
    assert teacher.label(r0, r1, np.array([0, 1, 2]), np.array([5, 6, 7]), 10.0).skipped.all()


# ----------------------------------------------------------------------------------------------------------
# Myopic
# ----------------------------------------------------------------------------------------------------------


def test_myopic_prefers_late_reward() -> None:
    teacher = ScriptedTeacher("myopic0.9", seed=0)
    h = 5
    r0 = np.array([[3.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0]])
    r1 = np.array([[0.0, 0.0, 0.0, 0.0, 2.5], [0.0, 0.0, 0.0, 0.0, 2.0]])
    # Row 0: undiscounted 3 > 2.5 (first), discounted 3 * 0.9**4 = 1.968 < 2.5 (second).
    # Row 1: both prefer the second segment.
    assert 3.0 * 0.9 ** (h - 1) < 2.5 < 3.0
    out = teacher.label(r0, r1, np.array([0, 1]), np.array([2, 3]), mean_step_reward=1.0)
    np.testing.assert_array_equal(out.labels, [1.0, 1.0])
    np.testing.assert_array_equal(out.rational, [0.0, 1.0])
    np.testing.assert_array_equal(out.corrupted, [True, False])
    assert not out.flipped.any()


def test_myopic_weights_match_hand_formula() -> None:
    rng = np.random.default_rng(3)
    n, h, gamma = 2000, 50, 0.9
    r0, r1 = rng.normal(size=(n, h)), rng.normal(size=(n, h))
    weights = np.array([gamma ** (h - 1 - t) for t in range(h)])
    assert weights[-1] == 1.0
    disc0, disc1 = r0 @ weights, r1 @ weights
    clear = np.abs(disc1 - disc0) > 1e-9
    k0, k1 = _keys(n)
    out = ScriptedTeacher(TeacherConfig(gamma=gamma), seed=0).label(r0, r1, k0, k1, 1.0)
    np.testing.assert_array_equal(out.labels[clear], (disc1 > disc0)[clear].astype(np.float32))
    # The myopic teacher disagrees with the undiscounted oracle on a noticeable fraction of random pairs.
    assert 0.02 < out.corrupted.mean() < 0.5


# ----------------------------------------------------------------------------------------------------------
# Stochastic (Bradley-Terry)
# ----------------------------------------------------------------------------------------------------------


def test_stochastic_huge_beta_is_deterministic() -> None:
    n = 1000
    r0, r1 = _distinct_pairs(n)
    k0, k1 = _keys(n)
    out = ScriptedTeacher("stochastic1000000", seed=5).label(r0, r1, k0, k1, 1.0)
    np.testing.assert_array_equal(out.labels, out.rational)
    assert not out.corrupted.any()


def test_stochastic_tie_is_a_fair_coin_over_distinct_pairs() -> None:
    n = 4000
    r = np.random.default_rng(1).normal(size=(n, 4))
    k0, k1 = _keys(n)
    out = ScriptedTeacher("stochastic1", seed=11).label(r, r.copy(), k0, k1, 1.0)
    assert set(np.unique(out.labels).tolist()) == {0.0, 1.0}
    assert _in_binomial_band(int(out.labels.sum()), n, 0.5)


@pytest.mark.parametrize(("beta", "diff"), [(1.0, 1.0), (1.0, -1.0), (2.0, 0.4), (0.5, 3.0)])
def test_stochastic_matches_sigmoid(beta: float, diff: float) -> None:
    n, h = 4000, 4
    r0 = np.zeros((n, h))
    r1 = np.zeros((n, h))
    r1[:, -1] = diff  # second return minus first return = diff
    k0, k1 = _keys(n, seed=2)
    out = ScriptedTeacher(TeacherConfig(beta=beta), seed=123).label(r0, r1, k0, k1, 1.0)
    p = 1.0 / (1.0 + math.exp(-beta * diff))
    k = int(out.labels.sum())
    assert _in_binomial_band(k, n, p), (k / n, p)
    # The band is tight enough to tell p from 0.5 and from 1 - p.
    assert not _in_binomial_band(k, n, 0.5) and not _in_binomial_band(k, n, 1.0 - p)


def test_stochastic_extreme_differences_do_not_overflow() -> None:
    r0 = np.array([[0.0], [0.0]])
    r1 = np.array([[1e300], [-1e300]])
    out = ScriptedTeacher("stochastic1000", seed=0).label(r0, r1, [0, 2], [1, 3], 1.0)
    np.testing.assert_array_equal(out.labels, [1.0, 0.0])


# ----------------------------------------------------------------------------------------------------------
# Mistake
# ----------------------------------------------------------------------------------------------------------


def test_mistake_eps_one_flips_every_non_tie() -> None:
    n = 500
    r0, r1 = _distinct_pairs(n)
    r1[:50] = r0[:50]  # 50 exact ties
    k0, k1 = _keys(n)
    out = ScriptedTeacher("mistake1", seed=0).label(r0, r1, k0, k1, 1.0)
    np.testing.assert_array_equal(out.labels[:50], 0.5)
    assert not out.flipped[:50].any() and not out.corrupted[:50].any()
    np.testing.assert_array_equal(out.labels[50:], 1.0 - out.rational[50:])
    assert out.flipped[50:].all() and out.corrupted[50:].all()


def test_mistake_eps_zero_is_the_oracle() -> None:
    n = 500
    r0, r1 = _distinct_pairs(n)
    k0, k1 = _keys(n)
    out = ScriptedTeacher(TeacherConfig(eps_mistake=0.0), seed=0).label(r0, r1, k0, k1, 1.0)
    np.testing.assert_array_equal(out.labels, out.rational)
    assert not out.flipped.any() and not out.corrupted.any()


@pytest.mark.parametrize("eps", [0.1, 0.3, 0.5])
@pytest.mark.parametrize("seed", [0, 1])
def test_mistake_corruption_rate_in_binomial_band(eps: float, seed: int) -> None:
    n = 4000
    r0, r1 = _distinct_pairs(n, seed=seed)
    k0, k1 = _keys(n, seed=seed)
    out = make_teacher(f"mistake{eps:g}", seed=seed).label(r0, r1, k0, k1, 1.0)
    np.testing.assert_array_equal(out.corrupted, out.flipped)
    assert _in_binomial_band(int(out.corrupted.sum()), n, eps), out.corrupted.mean()
    # Sanity check that the band discriminates: a rate off by 0.05 is rejected.
    assert not _in_binomial_band(int(out.corrupted.sum()), n, eps + 0.05)


# ----------------------------------------------------------------------------------------------------------
# Combinations
# ----------------------------------------------------------------------------------------------------------


def test_skip_plus_mistake() -> None:
    # delta_skip = 0.5 * 4 * 1 = 2.0; rows 0-1 skipped, rows 2-3 labelled and (eps=1) all flipped.
    r0 = np.array([[0.0, 0, 0, 1.0], [0, 0, 0, 0.5], [0, 0, 0, 3.0], [0, 0, 0, 0.0]])
    r1 = np.array([[0.0, 0, 0, 0.5], [0, 0, 0, 1.0], [0, 0, 0, 0.0], [0, 0, 0, 3.0]])
    out = ScriptedTeacher("skip0.5_mistake1", seed=0).label(r0, r1, np.arange(4), np.arange(4) + 4, 1.0)
    np.testing.assert_array_equal(out.skipped, [True, True, False, False])
    assert np.isnan(out.labels[:2]).all()
    np.testing.assert_array_equal(out.labels[2:], [1.0, 0.0])
    np.testing.assert_array_equal(out.flipped, [False, False, True, True])
    np.testing.assert_array_equal(out.corrupted, [False, False, True, True])


def test_equal_overrides_mistake() -> None:
    # delta_equal = 0.25 * 4 * 1 = 1.0: row 0 (diff 0.5) equal, row 1 (diff 3) flipped.
    r0 = np.array([[0.0, 0, 0, 1.0], [0, 0, 0, 0.0]])
    r1 = np.array([[0.0, 0, 0, 1.5], [0, 0, 0, 3.0]])
    out = ScriptedTeacher("equal0.25_mistake1", seed=0).label(r0, r1, [0, 1], [2, 3], 1.0)
    np.testing.assert_array_equal(out.labels, [0.5, 0.0])
    np.testing.assert_array_equal(out.equal, [True, False])
    np.testing.assert_array_equal(out.flipped, [False, True])
    np.testing.assert_array_equal(out.corrupted, [True, True])


def test_myopic_plus_mistake() -> None:
    # Row 0: myopic turns the rational 0 into 1, then the mistake flips it back to 0 (flipped, not corrupted).
    # Row 1: myopic agrees with the oracle (1), the mistake flips it to 0 (flipped and corrupted).
    r0 = np.array([[3.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0]])
    r1 = np.array([[0.0, 0.0, 0.0, 0.0, 2.5], [0.0, 0.0, 0.0, 0.0, 2.0]])
    out = ScriptedTeacher("myopic0.9_mistake1", seed=0).label(r0, r1, [0, 1], [2, 3], 1.0)
    np.testing.assert_array_equal(out.labels, [0.0, 0.0])
    np.testing.assert_array_equal(out.rational, [0.0, 1.0])
    np.testing.assert_array_equal(out.flipped, [True, True])
    np.testing.assert_array_equal(out.corrupted, [False, True])


def _reference_labels(
    cfg: TeacherConfig, seed: int, r0: np.ndarray, r1: np.ndarray, k0: np.ndarray, k1: np.ndarray, msr: float
) -> dict[str, list]:
    """Row-by-row transcription of the teacher specification, for comparison with the vectorised code."""
    noise = PairNoise.from_seed(seed)
    h = r0.shape[1]
    out: dict[str, list] = {k: [] for k in ("labels", "rational", "flipped", "skipped", "equal", "corrupted")}
    for i in range(r0.shape[0]):
        a, b, ka, kb = r0[i], r1[i], int(k0[i]), int(k1[i])
        swap = ka > kb
        if swap:
            a, b, ka, kb = b, a, kb, ka
        ra, rb = math.fsum(a), math.fsum(b)
        rational = 0.5 if ra == rb else float(rb > ra)
        skipped = cfg.eps_skip > 0 and max(ra, rb) < cfg.eps_skip * h * msr
        equal = not skipped and cfg.eps_equal > 0 and abs(rb - ra) < abs(cfg.eps_equal * h * msr)
        da = math.fsum(cfg.gamma ** (h - 1 - t) * a[t] for t in range(h))
        db = math.fsum(cfg.gamma ** (h - 1 - t) * b[t] for t in range(h))
        pair = (np.array([ka]), np.array([kb]))
        if cfg.beta is None:
            label = 0.5 if da == db else float(db > da)
        else:
            z = cfg.beta * (db - da)
            p = 1.0 / (1.0 + math.exp(-z)) if z >= 0 else math.exp(z) / (1.0 + math.exp(z))
            label = float(noise.uniform(Stream.STOCHASTIC, *pair)[0] < p)
        flipped = False
        if cfg.eps_mistake > 0 and label != 0.5 and noise.uniform(Stream.MISTAKE, *pair)[0] < cfg.eps_mistake:
            label = 1.0 - label
            flipped = not equal and not skipped
        if equal:
            label = 0.5
        if skipped:
            label = math.nan
        corrupted = not skipped and label != rational
        if swap:
            label, rational = 1.0 - label, 1.0 - rational
        for key, value in zip(out, (label, rational, flipped, skipped, equal, corrupted), strict=True):
            out[key].append(value)
    return out


@pytest.mark.parametrize(
    "spec",
    [
        "oracle",
        "mistake0.3",
        "skip0.3",
        "equal0.3",
        "myopic0.5",
        "stochastic2",
        "equal0.5_mistake1",
        "skip0.5_mistake0.5",
        "skip0.2_equal0.2_myopic0.5_stochastic1_mistake0.4",
    ],
)
@pytest.mark.parametrize("msr", [0.4, -0.3])
def test_matches_row_by_row_reference(spec: str, msr: float) -> None:
    # Rewards on a 0.25 grid with gamma 0.5 keep every (discounted) sum exact, so ties are detected exactly.
    rng = np.random.default_rng(7)
    n, h = 300, 6
    r0 = rng.integers(-4, 9, size=(n, h)) * 0.25
    r1 = rng.integers(-4, 9, size=(n, h)) * 0.25
    r1[:30] = r0[:30]  # exact ties
    r1[30:60] = r0[30:60, ::-1]  # undiscounted ties that myopia breaks
    k0, k1 = _keys(n, seed=3)
    cfg = TeacherConfig.parse(spec)
    got = ScriptedTeacher(cfg, seed=99).label(r0, r1, k0, k1, msr)
    want = _reference_labels(cfg, 99, r0, r1, k0, k1, msr)
    for name, values in want.items():
        np.testing.assert_array_equal(
            getattr(got, name), np.array(values, dtype=getattr(got, name).dtype), name
        )


# ----------------------------------------------------------------------------------------------------------
# Determinism and pair keying
# ----------------------------------------------------------------------------------------------------------

NOISY = "myopic0.9_stochastic0.5_mistake0.3"


def test_same_seed_same_labels_different_seed_different_flips() -> None:
    n = 2000
    r0, r1 = _distinct_pairs(n)
    k0, k1 = _keys(n)
    a = ScriptedTeacher(NOISY, seed=1).label(r0, r1, k0, k1, 1.0)
    b = ScriptedTeacher(NOISY, seed=1).label(r0, r1, k0, k1, 1.0)
    c = ScriptedTeacher(NOISY, seed=2).label(r0, r1, k0, k1, 1.0)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.flipped, b.flipped)
    assert (a.flipped != c.flipped).mean() > 0.2  # independent flip sets differ on ~2 * 0.3 * 0.7 of rows
    assert (a.labels != c.labels).mean() > 0.2


def test_same_pair_same_label_in_any_batch_order_or_position() -> None:
    n = 3000
    r0, r1 = _distinct_pairs(n, seed=4)
    k0, k1 = _keys(n, seed=4)
    teacher = ScriptedTeacher(NOISY, seed=8)
    full = teacher.label(r0, r1, k0, k1, 1.0)
    # A permuted subset, padded with unrelated pairs in front.
    idx = np.random.default_rng(0).permutation(n)[:700]
    e0, e1 = _distinct_pairs(50, seed=9)
    ek0, ek1 = np.arange(50) + 10**9, np.arange(50) + 2 * 10**9
    part = teacher.label(
        np.concatenate([e0, r0[idx]]),
        np.concatenate([e1, r1[idx]]),
        np.concatenate([ek0, k0[idx]]),
        np.concatenate([ek1, k1[idx]]),
        1.0,
    )
    np.testing.assert_array_equal(part.labels[50:], full.labels[idx])
    np.testing.assert_array_equal(part.flipped[50:], full.flipped[idx])
    # One at a time, and a fresh teacher with the same seed.
    again = ScriptedTeacher(NOISY, seed=8)
    for i in idx[:20]:
        single = again.label(r0[i : i + 1], r1[i : i + 1], k0[i : i + 1], k1[i : i + 1], 1.0)
        assert single.labels[0] == full.labels[i]


def test_swapped_pair_gets_mirrored_label() -> None:
    n = 3000
    r0, r1 = _distinct_pairs(n, seed=5)
    r1[:100] = r0[:100]  # ties: stochastic coin flips must mirror too
    k0, k1 = _keys(n, seed=5)
    teacher = ScriptedTeacher("skip0.1_equal0.1_" + NOISY, seed=3)
    fwd = teacher.label(r0, r1, k0, k1, 0.2)
    rev = teacher.label(r1, r0, k1, k0, 0.2)
    np.testing.assert_array_equal(rev.labels, 1.0 - fwd.labels)  # NaN == NaN in assert_array_equal
    np.testing.assert_array_equal(rev.rational, 1.0 - fwd.rational)
    for name in ("flipped", "skipped", "equal", "corrupted"):
        np.testing.assert_array_equal(getattr(rev, name), getattr(fwd, name), name)
    assert fwd.flipped.any() and fwd.equal.any() and fwd.skipped.any() and (fwd.labels == 0.5).any()


def test_seed_handling() -> None:
    assert ScriptedTeacher("oracle", seed=7).seed == 7
    assert ScriptedTeacher("oracle", seed=np.int64(7)).seed == 7
    assert ScriptedTeacher("oracle", seed=np.random.SeedSequence(7)).seed == 7
    fresh = ScriptedTeacher("mistake0.5")
    assert isinstance(fresh.seed, int) and fresh.seed >= 0
    assert fresh.seed != ScriptedTeacher("mistake0.5").seed
    # A spawned SeedSequence is condensed to an int that reproduces the same noise.
    child = np.random.SeedSequence(7).spawn(2)[1]
    t_child = ScriptedTeacher("mistake0.5", seed=child)
    assert t_child.seed != 7 and resolve_seed(t_child.seed) == t_child.seed
    n = 1000
    r0, r1 = _distinct_pairs(n)
    k0, k1 = _keys(n)
    for teacher in (fresh, t_child):
        twin = ScriptedTeacher(teacher.config, seed=teacher.seed)
        np.testing.assert_array_equal(
            teacher.label(r0, r1, k0, k1, 1.0).labels, twin.label(r0, r1, k0, k1, 1.0).labels
        )
    assert repr(t_child) == f"ScriptedTeacher('mistake0.5', seed={t_child.seed})"


@pytest.mark.parametrize("bad", [-1, True, 1.5, "3", np.random.default_rng(0)])
def test_bad_seed_raises(bad: object) -> None:
    with pytest.raises(ValueError, match="seed"):
        ScriptedTeacher("oracle", seed=bad)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------------------------
# Noise
# ----------------------------------------------------------------------------------------------------------


def test_splitmix64_reference_vector() -> None:
    # First outputs of the reference splitmix64 generator seeded with 0 (state advances by the golden gamma).
    states = np.array([0x9E3779B97F4A7C15 * k % 2**64 for k in (1, 2, 3)], dtype=np.uint64)
    assert [int(v) for v in splitmix64(states)] == [
        0xE220A8397B1DCDAF,
        0x6E789E6AA1B965F4,
        0x06C45D188009454F,
    ]


def test_noise_is_uniform_on_structured_pairs() -> None:
    # Worst case for a weak mixer: consecutive ids, as when the env keys segments by start step.
    n = 100_000
    lo = np.arange(n, dtype=np.int64)
    noise = PairNoise.from_seed(2024)
    for stream in Stream:
        for hi in (lo + 1, lo + 50, np.full(n, 10**6)):
            u = noise.uniform(stream, lo, hi)
            assert u.dtype == np.float64 and u.min() >= 0.0 and u.max() < 1.0
            assert stats.kstest(u, "uniform").pvalue > 1e-4
            counts = np.bincount((u * 100).astype(int), minlength=100)
            assert stats.chisquare(counts).pvalue > 1e-4
    # A biased sample would fail the same test (the tests can fail).
    assert stats.kstest(noise.uniform(Stream.MISTAKE, lo, lo + 1) ** 1.02, "uniform").pvalue < 1e-4


def test_noise_streams_and_neighbours_are_uncorrelated() -> None:
    n = 100_000
    lo = np.arange(n, dtype=np.int64) * 3
    hi = lo + 7
    noise = PairNoise.from_seed(5)
    u_mistake = noise.uniform(Stream.MISTAKE, lo, hi)
    u_stoch = noise.uniform(Stream.STOCHASTIC, lo, hi)
    bound = 4.5 / math.sqrt(n)
    assert abs(np.corrcoef(u_mistake, u_stoch)[0, 1]) < bound
    assert abs(np.corrcoef(u_mistake, noise.uniform(Stream.MISTAKE, lo, hi + 1))[0, 1]) < bound
    assert abs(np.corrcoef(u_mistake, noise.uniform(Stream.MISTAKE, lo + 1, hi))[0, 1]) < bound
    assert abs(np.corrcoef(u_mistake[:-1], u_mistake[1:])[0, 1]) < bound
    # Joint independence of the two streams: a 10x10 contingency table.
    table = np.histogram2d(u_mistake, u_stoch, bins=10, range=[[0, 1], [0, 1]])[0]
    assert stats.chi2_contingency(table).pvalue > 1e-4


def test_noise_is_a_pure_function_of_the_pair() -> None:
    lo = np.array([1, 5, 9, -3, 2**40], dtype=np.int64)
    hi = np.array([2, 6, 10, 4, 2**41], dtype=np.int64)
    noise = PairNoise.from_seed(11)
    u = noise.uniform(Stream.MISTAKE, lo, hi)
    np.testing.assert_array_equal(noise.uniform(Stream.MISTAKE, lo[::-1], hi[::-1]), u[::-1])
    np.testing.assert_array_equal(PairNoise.from_seed(11).uniform(Stream.MISTAKE, lo[2:3], hi[2:3]), u[2:3])
    assert np.all(
        noise.uniform(Stream.MISTAKE, hi, lo) != u
    )  # (a, b) and (b, a) differ before canonicalisation
    assert np.all(PairNoise.from_seed(12).uniform(Stream.MISTAKE, lo, hi) != u)
    assert np.all(pair_uniform(int(noise.keys[Stream.MISTAKE]), lo, hi) == u)
    assert (
        noise.keys.dtype == np.uint64
        and noise.keys.shape == (len(Stream),)
        and noise.keys[0] != noise.keys[1]
    )


# ----------------------------------------------------------------------------------------------------------
# Config grammar and validation
# ----------------------------------------------------------------------------------------------------------


def test_paper_grid() -> None:
    assert PAPER_TEACHER_GRID[0] == "oracle"
    mistakes = [s for s in PAPER_TEACHER_GRID if s.startswith("mistake")]
    assert mistakes[:3] == ["mistake0.05", "mistake0.1", "mistake0.15"] and mistakes[-1] == "mistake0.5"
    assert len(mistakes) == 10
    assert set(PAPER_TEACHER_GRID[-4:]) == {"equal0.1", "skip0.1", "myopic0.9", "stochastic1"}
    assert len(set(PAPER_TEACHER_GRID)) == len(PAPER_TEACHER_GRID)
    for spec in PAPER_TEACHER_GRID:
        assert TeacherConfig.parse(spec).name == spec
    assert TeacherConfig.parse("mistake0.1").eps_mistake == 0.1
    assert TeacherConfig.parse("myopic0.9").gamma == 0.9


@pytest.mark.parametrize(
    ("spec", "canonical"),
    [
        ("mistake0.1_skip0.1", "skip0.1_mistake0.1"),
        ("skip0.1_mistake0.1", "skip0.1_mistake0.1"),
        ("stochastic1_myopic0.9", "myopic0.9_stochastic1"),
        (
            "mistake0.3_equal0.05_stochastic2.5_myopic0.95_skip1",
            "skip1_equal0.05_myopic0.95_stochastic2.5_mistake0.3",
        ),
        ("mistake1e-3", "mistake0.001"),
        ("stochastic1e3", "stochastic1000"),
        ("mistake.5", "mistake0.5"),
        ("mistake0", "oracle"),
        ("myopic1_skip0", "oracle"),
    ],
)
def test_parse_name_round_trip(spec: str, canonical: str) -> None:
    cfg = TeacherConfig.parse(spec)
    assert cfg.name == canonical
    assert TeacherConfig.parse(cfg.name) == cfg


@pytest.mark.parametrize(
    "cfg",
    [
        TeacherConfig(),
        TeacherConfig(eps_mistake=0.123456789, gamma=1 / 3),
        TeacherConfig(eps_equal=0.1 + 0.2, beta=1e-12),
        TeacherConfig(eps_skip=1e-7, beta=12345678.9),
        TeacherConfig(eps_mistake=1, eps_equal=1, eps_skip=1, gamma=1, beta=1),
    ],
)
def test_name_round_trip_for_arbitrary_values(cfg: TeacherConfig) -> None:
    assert TeacherConfig.parse(cfg.name) == cfg
    assert TeacherConfig(**cfg.to_dict()) == cfg


def test_config_fields_and_ints_become_floats() -> None:
    cfg = TeacherConfig(eps_mistake=1, gamma=1, beta=2)
    assert cfg == TeacherConfig(eps_mistake=1.0, beta=2.0)
    assert type(cfg.eps_mistake) is float and type(cfg.gamma) is float and type(cfg.beta) is float
    assert TeacherConfig.parse("oracle") == TeacherConfig()
    with pytest.raises(AttributeError):
        cfg.eps_mistake = 0.5  # type: ignore[misc]


@pytest.mark.parametrize(
    ("spec", "token"),
    [
        ("", "empty teacher spec"),
        ("foo0.1", "'foo0.1'"),
        ("Mistake0.1", "'Mistake0.1'"),
        ("0.3", "'0.3'"),
        ("mistakenan", "'mistakenan'"),
        ("mistake", "'mistake'"),
        ("skip_mistake0.1", "'skip'"),
        ("mistake0.1x", "'0.1x'"),
        ("mistake0.1.2", "'0.1.2'"),
        ("mistake 0.1", "' 0.1'"),
        ("mistake0.1-v0", "'0.1-v0'"),
        ("mistake0.1_mistake0.2", "'mistake0.2'"),
        ("mistake0.1_skip0.1_mistake0.1", "repeated"),
        ("oracle_mistake0.1", "'oracle'"),
        ("mistake0.1_oracle", "'oracle'"),
        ("oracle0.1", "'oracle0.1'"),
        ("mistake0.1_", "''"),
        ("mistake0.1__skip0.1", "''"),
        ("mistake1.5", "1.5"),
        ("mistake-0.1", "-0.1"),
        ("equal2", "2.0"),
        ("myopic0", "gamma"),
        ("myopic1.1", "1.1"),
        ("stochastic0", "beta"),
        ("stochastic-1", "-1.0"),
    ],
)
def test_bad_specs_raise_naming_the_token(spec: str, token: str) -> None:
    with pytest.raises(ValueError, match=re.escape(token)) as info:
        TeacherConfig.parse(spec)
    assert "allowed forms" in str(info.value)
    with pytest.raises(ValueError, match=re.escape(token)):
        ScriptedTeacher(spec)


def test_parse_rejects_non_strings() -> None:
    with pytest.raises(ValueError, match="must be a str"):
        TeacherConfig.parse(0.3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="TeacherConfig or a spec string"):
        ScriptedTeacher(0.3)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("eps_mistake", -0.1, "[0, 1]"),
        ("eps_mistake", 1.1, "[0, 1]"),
        ("eps_equal", math.nan, "[0, 1]"),
        ("eps_skip", math.inf, "[0, 1]"),
        ("eps_mistake", True, "[0, 1]"),
        ("eps_skip", "0.1", "[0, 1]"),
        ("gamma", 0.0, "(0, 1]"),
        ("gamma", 1.5, "(0, 1]"),
        ("gamma", math.nan, "(0, 1]"),
        ("gamma", None, "(0, 1]"),
        ("beta", 0.0, "> 0"),
        ("beta", -2.0, "> 0"),
        ("beta", math.inf, "> 0"),
        ("beta", math.nan, "> 0"),
        ("beta", False, "> 0"),
    ],
)
def test_bad_config_values_raise(field: str, value: object, allowed: str) -> None:
    with pytest.raises(ValueError, match=re.escape(field)) as info:
        TeacherConfig(**{field: value})  # type: ignore[arg-type]
    message = str(info.value)
    assert repr(value) in message and allowed in message


# ----------------------------------------------------------------------------------------------------------
# Input validation and outputs
# ----------------------------------------------------------------------------------------------------------

GOOD = {
    "rewards0": np.zeros((3, 4)),
    "rewards1": np.ones((3, 4)),
    "keys0": np.arange(3),
    "keys1": np.arange(3) + 3,
}


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ({"rewards0": np.zeros(4)}, "rewards0 must be a 2-D array"),
        ({"rewards1": np.zeros((3, 4, 1))}, "rewards1 must be a 2-D array"),
        ({"rewards1": np.zeros((3, 5))}, "same shape, got (3, 4) and (3, 5)"),
        ({"rewards0": np.zeros((3, 0)), "rewards1": np.zeros((3, 0))}, "H >= 1"),
        ({"rewards0": np.array([[0.0, 1.0, np.nan, 0.0]] * 3)}, "rewards0 must be finite, got nan at [0, 2]"),
        ({"rewards1": np.full((3, 4), np.inf)}, "rewards1 must be finite, got inf"),
        ({"rewards0": np.full((3, 4), "a")}, "rewards0 must be a real numeric array"),
        ({"rewards0": np.full((3, 4), 1e308), "rewards1": np.full((3, 4), 1e308)}, "overflow"),
        ({"keys0": np.arange(4)}, "keys0 must be a 1-D array of shape (3,)"),
        ({"keys1": np.arange(3).reshape(3, 1)}, "keys1 must be a 1-D array of shape (3,)"),
        ({"keys0": np.arange(3.0)}, "keys0 must have an integer dtype, got float64"),
        ({"keys1": np.array([2**64 - 1, 1, 2], dtype=np.uint64)}, "keys1 must fit in int64"),
    ],
)
def test_label_input_validation(override: dict, pattern: str) -> None:
    kwargs = {**GOOD, **override}
    with pytest.raises(ValueError, match=re.escape(pattern)):
        ScriptedTeacher("oracle", seed=0).label(mean_step_reward=1.0, **kwargs)


@pytest.mark.parametrize("msr", [math.nan, math.inf, np.array([1.0]), "1", True])
def test_label_rejects_bad_mean_step_reward(msr: object) -> None:
    with pytest.raises(ValueError, match="mean_step_reward must be a finite real number"):
        ScriptedTeacher("oracle", seed=0).label(mean_step_reward=msr, **GOOD)  # type: ignore[arg-type]


def test_label_accepts_lists_ints_and_uint_keys() -> None:
    teacher = ScriptedTeacher("mistake0.5", seed=0)
    out = teacher.label([[0, 1], [2, 0]], [[1, 1], [0, 0]], [0, 5], [1, 4], 1)
    ref = teacher.label(
        np.array([[0.0, 1.0], [2.0, 0.0]]),
        np.array([[1.0, 1.0], [0.0, 0.0]]),
        np.array([0, 5], dtype=np.uint32),
        np.array([1, 4], dtype=np.int32),
        1.0,
    )
    np.testing.assert_array_equal(out.labels, ref.labels)


def test_empty_batch_returns_empty_labels() -> None:
    out = ScriptedTeacher("skip0.1_mistake0.3", seed=0).label(
        np.zeros((0, 50)), np.zeros((0, 50)), [], [], 1.0
    )
    assert len(out) == 0
    assert out.labels.dtype == np.float32 and out.rational.dtype == np.float32
    for name in ("flipped", "skipped", "equal", "corrupted"):
        arr = getattr(out, name)
        assert arr.dtype == np.bool_ and arr.shape == (0,)


def test_labels_are_read_only_and_checked() -> None:
    out = ScriptedTeacher("oracle", seed=0).label(**GOOD, mean_step_reward=1.0)
    assert isinstance(out, Labels) and len(out) == 3
    with pytest.raises(ValueError, match="read-only"):
        out.labels[0] = 0.0
    with pytest.raises(ValueError, match=re.escape("Labels.rational must be a 1-D array of shape (3,)")):
        Labels(out.labels, np.zeros(2, np.float32), out.flipped, out.skipped, out.equal, out.corrupted)


def test_inputs_are_not_modified() -> None:
    r0, r1 = np.zeros((3, 4)), np.ones((3, 4))
    k0, k1 = np.array([5, 1, 2]), np.array([0, 3, 4])
    ScriptedTeacher("skip0.1_equal0.1_myopic0.9_stochastic1_mistake0.3", seed=0).label(r0, r1, k0, k1, 1.0)
    np.testing.assert_array_equal(r0, 0.0)
    np.testing.assert_array_equal(r1, 1.0)
    np.testing.assert_array_equal(k0, [5, 1, 2])


@pytest.mark.parametrize("module", [teachers_pkg, config_mod, noise_mod, scripted_mod])
def test_docstring_examples_run(module: object) -> None:
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)  # type: ignore[arg-type]
    assert result.attempted > 0 and result.failed == 0
