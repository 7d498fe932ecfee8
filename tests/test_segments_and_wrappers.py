"""Many segments at once, the valid starts, episode ids, the learned-reward wrappers, and refused labels."""

from __future__ import annotations

import doctest

import gymnasium as gym
import numpy as np
import pytest
from conftest import FAST_TASK, rollout
from test_registration import _python

from pbrl_envs import FeedbackBudgetExceeded
from pbrl_envs.wrappers import LearnedReward, reward, vec_reward

ENV_ID = f"PbRL/{FAST_TASK}-mistake0.3-v0"
WEIGHTS = np.random.default_rng(0).normal(size=12).astype(np.float32)


def linear_reward(observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """A reward that depends on every observation and action entry (Reacher: 10 + 2)."""
    return np.concatenate([observations, actions], axis=1) @ WEIGHTS


def test_segments_are_the_single_segments_stacked(reacher):
    pbrl = reacher.unwrapped
    starts = np.array([0, 7, 25, 310, 350])
    observations, actions = pbrl.segments(starts)
    h = pbrl.segment_length
    assert observations.shape == (5, h, 10) and actions.shape == (5, h, 2)
    assert observations.dtype == actions.dtype == np.float32
    for i, start in enumerate(starts):
        one = pbrl.segment(int(start))
        np.testing.assert_array_equal(observations[i], one.observations)
        np.testing.assert_array_equal(actions[i], one.actions)
    observations[:] = 0.0  # a copy: the env's history is untouched
    assert pbrl.segment(0).observations.any()
    empty_obs, empty_act = pbrl.segments([])
    assert empty_obs.shape == (0, h, 10) and empty_act.shape == (0, h, 2)


@pytest.mark.parametrize(
    ("starts", "match"),
    [
        ([0, 30], r"starts contains 30: the segment 30\.\.54 crosses an episode boundary"),
        ([0, 399], r"starts contains 399: the segment 399\.\.423 has not been taken yet"),
        ([[0, 1]], r"starts must be a 1-D sequence of step ids, got shape \(1, 2\)"),
        ([0.5], r"starts must hold integer step ids, got 0.5"),
    ],
)
def test_bad_segment_starts_name_the_bad_one(reacher, starts, match):
    with pytest.raises(ValueError, match=match):
        reacher.unwrapped.segments(starts)


def test_segment_starts_are_exactly_the_starts_a_query_accepts():
    env = gym.make(ENV_ID, history_capacity=180)  # holds 3.6 episodes: the oldest ids are evicted
    rollout(env, 330)
    pbrl = env.unwrapped
    starts = pbrl.segment_starts()
    assert starts.dtype == np.int64 and np.all(np.diff(starts) > 0)
    accepted = []
    for start in range(0, pbrl.num_steps):
        try:
            pbrl.check_query([start], [start])
        except ValueError:
            continue
        accepted.append(start)
    assert starts.tolist() == accepted and accepted[0] == pbrl.oldest_step_id == 150
    assert starts[-1] == 305  # the running episode: 300..329, a 25-step segment may start at 300..305


def test_episode_ids_in_info_say_which_steps_share_an_episode(reacher):
    infos = rollout(reacher, 130, seed=5)
    ids = np.array([info["episode_id"] for info in infos])
    assert ids.tolist() == [0] * 50 + [1] * 50 + [2] * 30
    h = reacher.unwrapped.segment_length
    same = [int(s) for s in range(len(ids) - h + 1) if ids[s] == ids[s + h - 1]]
    assert reacher.unwrapped.segment_starts().tolist() == same


def test_learned_reward_round_trip_through_the_segments():
    env = LearnedReward(gym.make(ENV_ID), linear_reward)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    rewards, seen = {}, {}
    for _ in range(120):
        action = rng.uniform(-1, 1, size=2).astype(np.float32)
        before = obs
        obs, r, terminated, truncated, info = env.step(action)
        rewards[info["step_id"]], seen[info["step_id"]] = r, (before, action)
        if terminated or truncated:
            obs, _ = env.reset()
    pbrl = env.unwrapped
    starts = pbrl.segment_starts()
    observations, actions = pbrl.segments(starts)
    h = pbrl.segment_length
    flat = linear_reward(observations.reshape(-1, 10), actions.reshape(-1, 2)).reshape(-1, h)
    for i, start in enumerate(starts):
        ids = range(start, start + h)
        np.testing.assert_allclose(flat[i], [rewards[s] for s in ids], rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(observations[i], [seen[s][0] for s in ids])  # what the agent saw
        np.testing.assert_array_equal(actions[i], [seen[s][1] for s in ids])  # and did
    assert len(rewards) == 120 and set(np.sign(list(rewards.values()))) == {-1.0, 1.0}


def test_learned_reward_vec_env_round_trip_across_auto_resets():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from pbrl_envs.wrappers import LearnedRewardVecEnv

    venv = LearnedRewardVecEnv(DummyVecEnv([lambda: gym.make(ENV_ID)] * 2), linear_reward)
    venv.seed(3)
    venv.reset()
    rng = np.random.default_rng(2)
    rewards: list[dict[int, float]] = [{}, {}]
    for _ in range(130):  # past two auto-resets of each sub-env
        _, step_rewards, _, infos = venv.step(rng.uniform(-1, 1, size=(2, 2)).astype(np.float32))
        assert step_rewards.dtype == np.float32 and step_rewards.shape == (2,)
        for i, info in enumerate(infos):
            rewards[i][info["step_id"]] = float(step_rewards[i])
    for i, sub in enumerate(venv.venv.envs):
        pbrl = sub.unwrapped
        starts = pbrl.segment_starts()
        assert pbrl.num_steps == 130 and starts[-1] == 105
        observations, actions = pbrl.segments(starts)
        flat = linear_reward(observations.reshape(-1, 10), actions.reshape(-1, 2))
        expected = flat.reshape(len(starts), -1)
        got = np.array([[rewards[i][s + k] for k in range(pbrl.segment_length)] for s in starts])
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    assert rewards[0] != rewards[1]  # two sub-envs, two trajectories


def test_a_reward_function_that_returns_the_wrong_count_is_a_clear_error():
    env = LearnedReward(gym.make(ENV_ID), lambda obs, act: np.zeros(3))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"reward_fn returned 3 rewards for 1 \(observation, action\) rows"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        LearnedReward(gym.make(ENV_ID), linear_reward).step(np.zeros(2, np.float32))


def test_the_gymnasium_wrapper_imports_neither_sb3_nor_torch():
    out = _python(
        "import sys, pbrl_envs.wrappers\n"
        "print([m for m in sys.modules if m.split('.')[0] in ('torch', 'stable_baselines3', 'mujoco')])"
    )
    assert out.strip() == "[]"


def test_refused_labels_are_counted_and_survive_a_restore(tmp_path):
    env = gym.make(ENV_ID, feedback_budget=3)
    rollout(env, 100)
    pbrl = env.unwrapped
    pbrl.query([0, 1], [50, 51])
    with pytest.raises(FeedbackBudgetExceeded):
        pbrl.query([2, 3, 4], [52, 53, 54])
    pbrl.check_query([2], [52])  # a dry run counts nothing
    assert (pbrl.feedback_used, pbrl.feedback_refused, pbrl.feedback_left) == (2, 3, 1)
    pbrl.save_state(str(tmp_path / "teacher.npz"))
    restored = gym.make(ENV_ID, feedback_budget=3).unwrapped
    restored.load_state(str(tmp_path / "teacher.npz"))
    assert restored.feedback_refused == 3
    with pytest.warns(UserWarning, match="starts a new run"):
        pbrl.reset(seed=1)  # a new run starts from zero
    assert pbrl.feedback_refused == 0


@pytest.mark.parametrize("module", [reward, vec_reward])
def test_docstring_examples_run(module):
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0
