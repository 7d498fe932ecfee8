"""The k-NN state entropy (chunked), a correct running mean/std, and the warm-start normalisation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rime_agent.intrinsic import RunningMeanStd, StateEntropyReward, knn_distance, normalise


def brute_force_knn(queries: np.ndarray, states: np.ndarray, k: int) -> np.ndarray:
    d = np.linalg.norm(queries[:, None, :] - states[None, :, :], axis=-1)
    return np.sort(d, axis=1)[:, k]


@pytest.mark.parametrize("chunk", [1, 7, 64, 10_000])
def test_knn_distance_matches_brute_force_for_any_chunk(chunk):
    rng = np.random.default_rng(0)
    states = rng.normal(size=(300, 6)).astype(np.float32)
    queries = states[rng.integers(0, 300, size=40)]
    got = knn_distance(torch.from_numpy(queries), torch.from_numpy(states), k=5, chunk=chunk)
    np.testing.assert_allclose(got.numpy(), brute_force_knn(queries, states, 5), rtol=1e-4, atol=1e-5)


def test_knn_needs_more_than_k_states():
    with pytest.raises(ValueError, match="more than k=5"):
        knn_distance(torch.zeros(1, 2), torch.zeros(5, 2), k=5)


def test_running_mean_std_equals_the_statistics_of_everything_seen():
    rng = np.random.default_rng(1)
    batches = [rng.normal(3.0, 2.0, size=n) for n in (1, 17, 256, 5, 1000)]
    stats = RunningMeanStd()
    for batch in batches:
        stats.update(torch.from_numpy(batch))
    everything = np.concatenate(batches)
    assert stats.count == everything.size
    assert stats.mean == pytest.approx(everything.mean(), rel=1e-9)
    assert stats.var == pytest.approx(everything.var(), rel=1e-9)


def test_the_official_running_mean_bug_is_not_reproduced():
    """BPref/RIME update ``mean + delta + n/N``; the mean of [0]*10 then [10]*10 must be 5, not ~10.5."""
    stats = RunningMeanStd()
    stats.update(torch.zeros(10))
    stats.update(torch.full((10,), 10.0))
    assert stats.mean == pytest.approx(5.0)
    assert stats.var == pytest.approx(25.0)


def test_normalise_is_the_papers_clipped_three_sigma_scaling():
    stats = RunningMeanStd()
    stats.update(torch.tensor([0.0, 2.0]))  # mean 1, std 1
    values = torch.tensor([1.0, 2.5, 4.0, 10.0, -10.0])
    out = normalise(values, stats, delta=1e-3)
    np.testing.assert_allclose(out.numpy(), [0.0, 0.5, 1 - 1e-3, 1 - 1e-3, -1 + 1e-3], rtol=1e-6)
    assert (out.abs() < 1).all()


def test_state_entropy_reward_uses_log_distance_and_updates_stats():
    rng = np.random.default_rng(2)
    states = torch.from_numpy(rng.normal(size=(100, 3)).astype(np.float32))
    reward = StateEntropyReward(k=5, log_distance=True)
    out = reward(states[:20], states)
    raw = torch.log(knn_distance(states[:20], states, 5))
    assert reward.stats.count == 20
    assert reward.stats.mean == pytest.approx(float(raw.double().mean()), rel=1e-6)
    assert out.shape == (20,) and (out.abs() < 1).all()
    raw_reward = StateEntropyReward(k=5, log_distance=False)
    raw_reward(states[:20], states)
    assert raw_reward.stats.mean == pytest.approx(
        float(knn_distance(states[:20], states, 5).mean()), rel=1e-6
    )
