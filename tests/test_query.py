"""The query contract: hidden reward, step ids, budget, stable answers, and every bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import FAST_TASK, rollout

import pbrl_envs
from pbrl_envs import FeedbackBudgetExceeded, ScriptedTeacher


def test_reward_hidden_ids_count_up_and_episode_info():
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0")
    env.reset(seed=0)
    ids, rewards = [], []
    for _ in range(120):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        ids.append(info["step_id"])
        rewards.append(reward)
        if terminated or truncated:
            assert info["true_episode"]["l"] == 50 and truncated
            env.reset()
        else:
            assert "true_episode" not in info
    assert ids == list(range(120))
    assert set(rewards) == {0.0}


def test_reveal_reward_passes_the_true_return_through():
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0", reveal_reward=True)
    env.reset(seed=1)
    total, done, info = 0.0, False, {}
    while not done:
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
        done = terminated or truncated
    assert total != 0.0
    assert total == pytest.approx(info["true_episode"]["r"])
    assert env.unwrapped.reveal_reward and not env.unwrapped.is_pbrl
    assert gym.make(f"PbRL/{FAST_TASK}-oracle-v0").unwrapped.is_pbrl


def test_labels_match_the_teacher_on_the_true_rewards_with_the_recent_episode_mean():
    """The env cuts the right rewards, passes its last-10-episode mean step reward and keys on starts."""
    teacher = "skip0.9_equal0.3_mistake0.2"
    h = 10
    env = gym.make(
        "PbRL/Hopper-oracle-v0", teacher=teacher, segment_length=h, reveal_reward=True, teacher_seed=7
    )
    env.reset(seed=3)
    rewards, returns, lengths, starts = [], [], [], []
    while len(returns) < 15:
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        rewards.append(reward)
        if terminated or truncated:
            returns.append(info["true_episode"]["r"])
            lengths.append(info["true_episode"]["l"])
            first = info["step_id"] - info["true_episode"]["l"] + 1
            starts.extend(range(first, info["step_id"] - h + 2))
            env.reset()
    pbrl = env.unwrapped
    rng = np.random.default_rng(0)
    starts0, starts1 = rng.choice(starts, size=(2, 300))
    feedback = pbrl.query(starts0, starts1)

    rewards = np.asarray(rewards)
    cut = lambda s: rewards[s[:, None] + np.arange(h)]  # noqa: E731
    mean_step = sum(returns[-10:]) / sum(lengths[-10:])
    expected = ScriptedTeacher(teacher, seed=7).label(cut(starts0), cut(starts1), starts0, starts1, mean_step)
    np.testing.assert_array_equal(feedback.labels, expected.labels)
    labels = feedback.labels
    assert np.isnan(labels).any() and (labels == 0.5).any() and (labels == 0).any()  # every branch ran
    log = pbrl.feedback_log()
    np.testing.assert_array_equal(log.rational, expected.rational)
    np.testing.assert_array_equal(log.corrupted, expected.corrupted)


def test_budget_is_charged_per_pair_skipped_ones_included(reacher):
    pbrl = reacher.unwrapped
    left = pbrl.feedback_left
    feedback = pbrl.query([0, 50, 100], [150, 200, 250])
    assert pbrl.feedback_left == left - 3 == pbrl.protocol.total_feedback - pbrl.feedback_used
    assert feedback.labels.dtype == np.float32 and feedback.labels.shape == (3,)
    np.testing.assert_array_equal(feedback.query_ids, [0, 1, 2])

    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0", teacher="skip1", feedback_budget=5, reveal_reward=True)
    env.reset(seed=0)
    env.action_space.seed(0)  # unseeded, about 1 draw in 50 made the two worst segments 0 and 25 (below)
    rewards = [env.step(env.action_space.sample())[1] for _ in range(50)]
    segment_returns = np.convolve(rewards, np.ones(25), mode="valid")  # return of the segment at each start
    worst = np.argsort(segment_returns)[:2]
    # skip1 skips a pair when both returns are below 1 x H x the held steps' mean reward. Segments 0 and 25
    # together are all 50 held steps, so they can never both be below it.
    assert (segment_returns[worst] < 25 * np.mean(rewards)).all()
    skipped = env.unwrapped.query(worst[:1], worst[1:])
    assert np.isnan(skipped.labels).all() and env.unwrapped.feedback_log().skipped.all()
    assert env.unwrapped.feedback_left == 4


def test_same_pair_same_answer_and_mirrored_when_swapped(reacher):
    pbrl = reacher.unwrapped
    rng = np.random.default_rng(1)
    starts0 = rng.integers(0, 26, 200) + 50 * rng.integers(0, 8, 200)
    starts1 = rng.integers(0, 26, 200) + 50 * rng.integers(0, 8, 200)
    first = pbrl.query(starts0, starts1).labels
    again = pbrl.query(starts0[::-1], starts1[::-1]).labels[::-1]
    swapped = pbrl.query(starts1, starts0).labels
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(swapped, np.where(first == 0.5, 0.5, 1 - first))
    assert 0 < np.mean(first) < 1


def test_answers_do_not_depend_on_what_else_was_asked():
    def labels(order_seed: int) -> dict[tuple[int, int], float]:
        env = gym.make(f"PbRL/{FAST_TASK}-mistake0.4-v0")
        rollout(env, 400, seed=5)
        rng = np.random.default_rng(order_seed)
        pairs = [(a, b) for a in range(0, 26, 5) for b in range(200, 226, 5)]
        rng.shuffle(pairs)
        out = {}
        for chunk in np.array_split(np.array(pairs), rng.integers(1, 6)):
            for (a, b), label in zip(
                chunk.tolist(), env.unwrapped.query(chunk[:, 0], chunk[:, 1]).labels, strict=True
            ):
                out[(a, b)] = float(label)
        return out

    assert labels(0) == labels(1)


def test_same_seed_same_labels_other_seed_other_noise():
    def labels(seed: int) -> np.ndarray:
        env = gym.make(f"PbRL/{FAST_TASK}-mistake0.3-v0")
        rollout(env, 400, seed=seed, action_seed=0)
        pbrl = env.unwrapped
        return pbrl.query(np.arange(0, 26), np.arange(100, 126)), pbrl.feedback_log().flipped

    (a, flips_a), (b, flips_b), (_, flips_c) = labels(0), labels(0), labels(1)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(flips_a, flips_b)
    assert not np.array_equal(flips_a, flips_c)


def test_fixed_teacher_seed_overrides_the_reset_seed():
    flips = []
    for seed in (0, 1):
        env = gym.make(f"PbRL/{FAST_TASK}-mistake0.5-v0", teacher_seed=123)
        rollout(env, 100, seed=seed)
        env.unwrapped.query(np.arange(26), np.arange(50, 76))
        flips.append(env.unwrapped.feedback_log().flipped)
        assert env.unwrapped.teacher_seed == 123
    np.testing.assert_array_equal(*flips)


def test_segment_returns_what_was_taken():
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0")
    obs, _ = env.reset(seed=0)
    observations, actions = [obs], []
    for _ in range(40):
        action = env.action_space.sample()
        obs, *_ = env.step(action)
        observations.append(obs)
        actions.append(action)
    segment = env.unwrapped.segment(10)
    np.testing.assert_array_equal(segment.observations, np.array(observations[10:35]))
    np.testing.assert_array_equal(segment.actions, np.array(actions[10:35]))
    np.testing.assert_array_equal(segment.step_ids, np.arange(10, 35))


def test_feedback_log_records_truth_for_every_answer(reacher):
    pbrl = reacher.unwrapped
    rng = np.random.default_rng(2)
    starts0 = rng.integers(0, 26, 400) + 50 * rng.integers(0, 8, 400)
    starts1 = rng.integers(0, 26, 400) + 50 * rng.integers(0, 8, 400)
    feedback = pbrl.query(starts0, starts1)
    log = pbrl.feedback_log()
    assert len(log) == 400
    np.testing.assert_array_equal(log.labels, feedback.labels)
    np.testing.assert_array_equal(log.corrupted, log.labels != log.rational)
    np.testing.assert_array_equal(log.flipped, log.corrupted)  # a mistake-only teacher corrupts by flipping
    assert 0.2 < log.corrupted.mean() < 0.4
    assert (log.env_step == 400).all()


# ------------------------------------------------------------------------------------------- bad input
def _assert_nothing_charged(pbrl: pbrl_envs.PbRLEnv, call, error, match: str) -> None:
    left, logged, steps = pbrl.feedback_left, len(pbrl.feedback_log()), pbrl.num_steps
    with pytest.raises(error, match=match):
        call()
    assert (pbrl.feedback_left, len(pbrl.feedback_log()), pbrl.num_steps) == (left, logged, steps)


@pytest.mark.parametrize(
    ("starts0", "starts1", "match"),
    [
        ([0, 1], [100], r"starts0 has 2 entries but starts1 has 1"),
        ([0.5], [100], r"integer step ids, got 0\.5"),
        (["a"], [100], r"integer step ids, got 'a'"),
        ([True], [100], r"integer step ids, got True"),
        ([[0]], [[100]], r"1-D sequence"),
        ([-3], [100], r"starts0 contains -3: step ids are non-negative"),
        ([0], [390], r"starts1 contains 390: the segment 390\.\.414 has not been taken yet"),
        ([0], [5000], r"starts1 contains 5000"),
        ([40], [100], r"starts0 contains 40: the segment 40\.\.64 crosses an episode boundary"),
        ([2**63 - 6], [0], r"starts0 contains 9223372036854775802: the segment .* has not been taken yet"),
        (np.array([2**64 - 1], dtype=np.uint64), [0], r"contains 18446744073709551615, which is beyond any"),
    ],
)
def test_bad_starts_are_refused_and_charge_nothing(reacher, starts0, starts1, match):
    pbrl = reacher.unwrapped
    pbrl.query([0], [100])
    _assert_nothing_charged(pbrl, lambda: pbrl.query(starts0, starts1), ValueError, match)


def test_evicted_ids_are_refused_and_memory_stays_bounded():
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0", history_capacity=120)
    rollout(env, 400)
    pbrl = env.unwrapped
    assert pbrl.oldest_step_id == 280
    assert pbrl._history.observations.shape[0] == 120
    _assert_nothing_charged(
        pbrl, lambda: pbrl.query([250], [300]), ValueError, r"250, which is older than the history holds"
    )
    assert len(pbrl.query([300], [350])) == 1


def test_a_history_shorter_than_a_segment_is_refused():
    with pytest.raises(ValueError, match=r"history_capacity=10 cannot hold one segment of 25 steps"):
        gym.make(f"PbRL/{FAST_TASK}-oracle-v0", history_capacity=10)


def test_editing_the_returned_labels_changes_neither_the_log_nor_later_answers(reacher):
    pbrl = reacher.unwrapped
    first = pbrl.query([0, 100], [50, 150])
    expected = first.labels.copy()
    first.labels[:] = -1  # e.g. an algorithm recoding labels in place
    first.starts0[:] = 7
    log = pbrl.feedback_log()
    np.testing.assert_array_equal(log.labels, expected)
    np.testing.assert_array_equal(log.starts0, [0, 100])
    np.testing.assert_array_equal(pbrl.query([0, 100], [50, 150]).labels, expected)
    with pytest.raises(ValueError, match="read-only"):
        pbrl.feedback_log().labels[0] = 0.5


def test_gymnasiums_episode_statistics_wrapper_works_alongside_the_true_return():
    env = gym.wrappers.RecordEpisodeStatistics(gym.make(f"PbRL/{FAST_TASK}-oracle-v0"))
    infos = rollout(env, 50)
    assert infos[-1]["episode"]["l"] == 50 and infos[-1]["episode"]["r"] == 0.0  # the hidden reward
    assert infos[-1]["true_episode"]["l"] == 50 and infos[-1]["true_episode"]["r"] != 0.0


def test_budget_exceeded_charges_nothing(reacher):
    pbrl = reacher.unwrapped
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0", feedback_budget=3)
    rollout(env, 200)
    pbrl = env.unwrapped
    pbrl.query([0, 1], [50, 51])
    _assert_nothing_charged(
        pbrl, lambda: pbrl.query([2, 3], [52, 53]), FeedbackBudgetExceeded, r"2 pairs .* 1 left"
    )
    pbrl.query([2], [52])
    assert pbrl.feedback_left == 0
    with pytest.raises(FeedbackBudgetExceeded) as raised:
        pbrl.query([3], [53])
    assert (raised.value.requested, raised.value.left) == (1, 0)


def test_query_before_any_step():
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0")
    env.reset(seed=0)
    _assert_nothing_charged(env.unwrapped, lambda: env.unwrapped.query([0], [0]), ValueError, "no step")
    with pytest.raises(ValueError, match="no step"):
        env.unwrapped.segment(0)


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [np.inf, 0.0], [0.0, -np.inf]])
def test_non_finite_actions_are_refused_and_record_nothing(bad):
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0")
    rollout(env, 10)
    pbrl = env.unwrapped
    _assert_nothing_charged(pbrl, lambda: env.step(np.array(bad, dtype=np.float32)), ValueError, "finite")
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(3, dtype=np.float32))
    env.step(np.zeros(2, dtype=np.float32))
    assert pbrl.num_steps == 11


def test_step_after_episode_end_needs_reset():
    env = gym.make(f"PbRL/{FAST_TASK}-oracle-v0").unwrapped
    env.reset(seed=0)
    for _ in range(50):
        env.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2, dtype=np.float32))


def test_seeded_reset_starts_a_new_run_and_warns_if_it_drops_answers(reacher):
    pbrl = reacher.unwrapped
    pbrl.query([0], [100])
    with pytest.warns(UserWarning, match="1 answered queries"):
        reacher.reset(seed=9)
    assert (pbrl.num_steps, pbrl.feedback_used, len(pbrl.feedback_log())) == (0, 0, 0)
    _, _, _, _, info = reacher.step(reacher.action_space.sample())
    assert info["step_id"] == 0


@pytest.mark.parametrize("eps", [0.1, 0.3])
def test_observed_corruption_rate_lies_in_a_binomial_band_of_eps(eps):
    from scipy.stats import binomtest

    env = gym.make(f"PbRL/{FAST_TASK}-mistake{eps:g}-v0", feedback_budget=10_000)
    rollout(env, 1000, seed=2)
    starts = (50 * np.arange(20)[:, None] + np.arange(26)).ravel()
    pairs = np.array([(a, b) for a in starts for b in starts if a < b])
    chosen = pairs[np.random.default_rng(3).choice(len(pairs), 4000, replace=False)]
    env.unwrapped.query(chosen[:, 0], chosen[:, 1])
    corrupted = env.unwrapped.feedback_log().corrupted
    low, high = binomtest(int(corrupted.sum()), len(corrupted), eps).proportion_ci(0.999)
    assert low <= eps <= high
    assert not (low <= eps + 0.05 <= high), "the band must be tight enough to tell eps from eps + 0.05"
