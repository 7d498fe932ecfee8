"""The cached k-NN distances of the warm start equal a brute-force computation, and so do its steps."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from gymnasium import spaces

from rime_agent import RIMEConfig
from rime_agent.buffer import PbRLReplayBuffer
from rime_agent.config import WarmStartConfig
from rime_agent.intrinsic import StateEntropyReward, knn_distance
from rime_agent.intrinsic_cache import BufferKNN
from rime_agent.reward_training import build_reward_learner
from rime_agent.warm_start import WarmStart


def brute_force(states: np.ndarray, k: int) -> np.ndarray:
    """Each row's distance to its k-th nearest other row, in float64 (the reference)."""
    diff = states[:, None, :].astype(np.float64) - states[None, :, :].astype(np.float64)
    return np.sort(np.sqrt((diff**2).sum(-1)), axis=1)[:, k]


@pytest.mark.parametrize("chunk", [7, 64, 16384])
def test_the_lists_follow_the_rows_appended_one_or_many_at_a_time(chunk):
    rng = np.random.default_rng(0)
    states = rng.normal(size=(400, 5)).astype(np.float32)
    cache = BufferKNN(k=5, chunk=chunk)
    n = 0
    for added in (6, 1, 1, 30, 1, 150, 2, 1, 208):  # 400 in all
        n += added
        cache.sync(torch.from_numpy(states[:n]))
        got = cache.distances(torch.arange(n)).numpy()
        np.testing.assert_allclose(got, brute_force(states[:n], 5), rtol=1e-5, atol=1e-6)
        direct = knn_distance(torch.from_numpy(states[:n]), torch.from_numpy(states[:n]), 5, chunk).numpy()
        np.testing.assert_allclose(got, direct, rtol=1e-5, atol=1e-6)
    assert cache.count == 400


def test_a_changed_or_shorter_buffer_starts_the_lists_over():
    rng = np.random.default_rng(1)
    states = torch.from_numpy(rng.normal(size=(60, 3)).astype(np.float32))
    cache = BufferKNN(k=2)
    cache.sync(states[:40])
    replaced = states.clone()
    replaced[39] += 5.0  # the last synced row changed (a restored or wrapped buffer)
    cache.sync(replaced)
    np.testing.assert_allclose(cache.distances(torch.arange(60)).numpy(), brute_force(replaced.numpy(), 2),
                               rtol=1e-5, atol=1e-6)  # fmt: skip
    cache.sync(states[:30])  # shorter
    assert cache.count == 30
    np.testing.assert_allclose(cache.distances(torch.arange(30)).numpy(), brute_force(states[:30].numpy(), 2),
                               rtol=1e-5, atol=1e-6)  # fmt: skip
    with pytest.raises(ValueError, match="more than k=2"):
        cache.sync(states[:2])


def test_an_appended_row_that_is_no_nearer_changes_no_list():
    states = torch.tensor([[0.0], [1.0], [2.0], [100.0]])
    cache = BufferKNN(k=1)
    cache.sync(states[:3])
    before = cache.best.clone()
    cache.sync(states)
    assert torch.equal(cache.best[:3], before)
    assert cache.distances(torch.tensor([3])).tolist() == [98.0]


def filled_buffer(
    rows: int, rng: np.random.Generator, buffer: PbRLReplayBuffer | None = None
) -> PbRLReplayBuffer:
    box = spaces.Box(-1, 1, (4,), np.float32)
    buf = PbRLReplayBuffer(500, box, box, seed=0) if buffer is None else buffer
    for i in range(rows):
        buf.add_step(rng.normal(size=4).astype(np.float32), np.zeros(4, np.float32),
                     rng.uniform(-1, 1, 4).astype(np.float32), False, False, len(buf) + i, 0)  # fmt: skip
    return buf


def test_the_cached_warm_start_takes_the_same_steps_as_each_batch_s_own_knn():
    config = RIMEConfig(warm_start=WarmStartConfig(updates=5, batch_size=32))
    _, trainer = build_reward_learner(config, 4, 4, torch.Generator().manual_seed(0))
    runs = {}
    for cached in (True, False):
        rng, buf = np.random.default_rng(0), None
        own_trainer, intrinsic = copy.deepcopy(trainer), StateEntropyReward(log_distance=False)
        buf = filled_buffer(100, rng)
        warm = WarmStart(config.warm_start, own_trainer, intrinsic, buf, np.random.default_rng(3), cached)
        losses = []
        for step in range(12):
            stored = torch.as_tensor(buf.observations[: len(buf), 0])
            obs, act = stored[:32], torch.as_tensor(buf.actions[:32, 0])
            losses.append(warm.step(obs, act, intrinsic(obs, stored)))
            filled_buffer(1 if step % 4 else 9, rng, buf)  # the buffer grows between steps
        if cached:
            assert warm.knn is not None and warm.knn.count == len(buf) - 1  # synced at the last step
        runs[cached] = losses, [p.detach().clone() for p in own_trainer.model.parameters()]
    assert runs[True][0] == pytest.approx(runs[False][0], rel=1e-4)
    for new, old in zip(runs[True][1], runs[False][1], strict=True):
        torch.testing.assert_close(new, old, rtol=1e-4, atol=1e-5)
    assert not torch.equal(runs[True][1][0], next(trainer.model.parameters()))  # the steps did train


def test_the_lists_are_the_same_floats_however_the_rows_arrived():
    # what a resumed run relies on: it rebuilds the lists from the whole buffer at once
    rng = np.random.default_rng(2)
    states = torch.from_numpy((10 * rng.normal(size=(300, 24))).astype(np.float32))
    one_by_one, at_once = BufferKNN(k=5, chunk=50), BufferKNN(k=5)
    for n in range(6, 301):
        one_by_one.sync(states[:n])
    at_once.sync(states)
    assert torch.equal(one_by_one.best, at_once.best)
