"""Query selection: segment starts from recent episodes, candidate pairs, uniform/disagreement/entropy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rime_agent.queries import choose, draw_pairs, segment_starts


def test_segments_stay_inside_one_episode_and_inside_the_env_history():
    step_ids = np.arange(100, 130)
    episodes = np.repeat([0, 1, 2], 10)
    starts = segment_starts(step_ids, episodes, segment_length=5, oldest_step_id=103, recent_episodes=10)
    ids = step_ids[starts]
    assert ids.min() == 103  # older ids are refused by the env
    for i in starts:
        assert episodes[i] == episodes[i + 4]
    assert set(ids.tolist()) == set(range(103, 106)) | set(range(110, 116)) | set(range(120, 126))


def test_only_recent_episodes_are_used():
    step_ids, episodes = np.arange(30), np.repeat([0, 1, 2], 10)
    starts = segment_starts(step_ids, episodes, 5, 0, recent_episodes=2)
    assert set(episodes[starts].tolist()) == {1, 2}


def test_a_gap_in_step_ids_is_not_bridged():
    step_ids = np.array([0, 1, 2, 10, 11, 12])  # e.g. rows of two runs; same episode number
    starts = segment_starts(step_ids, np.zeros(6, int), 3, 0, 5)
    assert step_ids[starts].tolist() == [0, 10]


def test_draw_pairs_gives_distinct_unordered_pairs_of_different_starts():
    rng = np.random.default_rng(0)
    starts = np.arange(0, 500, 5)
    a, b = draw_pairs(starts, 300, rng)
    assert (a != b).all()
    keys = {(min(x, y), max(x, y)) for x, y in zip(a.tolist(), b.tolist(), strict=True)}
    assert len(keys) == len(a) > 250
    assert draw_pairs(np.array([3]), 10, rng)[0].size == 0


def test_draw_pairs_is_seeded():
    starts = np.arange(50)
    first = draw_pairs(starts, 20, np.random.default_rng(7))
    second = draw_pairs(starts, 20, np.random.default_rng(7))
    assert all((x == y).all() for x, y in zip(first, second, strict=True))


def test_disagreement_picks_the_largest_ensemble_std():
    logits = torch.tensor([[0.0, 4.0, 1.0, -2.0], [0.0, -4.0, 1.2, 2.0], [0.0, 0.0, 0.8, 0.0]])
    assert sorted(choose("disagreement", logits, 2).tolist()) == [1, 3]


def test_entropy_picks_the_most_uncertain_mean_preference():
    logits = torch.tensor([[5.0, 0.1, -3.0, 0.0], [5.0, -0.1, -3.0, 1.0]])
    assert sorted(choose("entropy", logits, 2).tolist()) == [1, 3]


def test_uniform_takes_the_random_candidates_in_order():
    assert choose("uniform", None, 3).tolist() == [0, 1, 2]
    assert choose("uniform", torch.zeros(3, 2), 5).tolist() == [0, 1]


def test_unknown_sampling_is_refused():
    with pytest.raises(ValueError, match="allowed: uniform, disagreement, entropy"):
        choose("k-center", torch.zeros(3, 4), 2)
