"""The reference agent with a crowd teacher (issue 44): crowd.aggregate none, majority or dawid-skene."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from rime_helpers import tiny_config

from pbrl_envs import aggregate_labels
from rime_agent import RIME, RIMEConfig
from rime_agent.crowd_labels import session_rows

CROWD = "PbRL/Reacher-crowdadversary_k3-v0"


def _asked(env_id: str, pairs: int = 12):
    env = gym.make(env_id)
    env.reset(seed=0)
    for _ in range(300):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    starts = env.unwrapped.segment_starts()
    s0, s1 = starts[:pairs], starts[-pairs:]
    segments = tuple(
        np.full((pairs, 2, 1), i, np.float32) + np.arange(pairs)[:, None, None] for i in range(4)
    )
    return env, env.unwrapped.query(s0, s1), segments


def test_none_trains_on_every_member_label_and_majority_on_one_a_pair():
    _, feedback, segments = _asked(CROWD)
    rows = session_rows(feedback, segments, "none")
    assert len(rows[4]) == 36 and (rows[5] == feedback.query_ids).all()
    assert (rows[0][:, 0, 0] == np.repeat(np.arange(12), 3)).all()  # each label with its own pair's segments
    voted = session_rows(feedback, segments, "majority")
    expected = aggregate_labels(feedback.pair, feedback.labellers, feedback.labels, "majority")
    assert (voted[4] == expected.labels).all() and len(voted[4]) == 12
    assert (voted[0][:, 0, 0] == np.arange(12)).all() and (voted[5] == feedback.query_ids[::3]).all()
    assert (voted[6] == feedback.starts0[::3]).all() and (voted[7] == feedback.starts1[::3]).all()
    # by hand: 2 or 3 of a pair's 3 labels agree (no 0.5 here: Reacher's returns never tie)
    by_hand = [float(np.mean(feedback.labels[feedback.pair == i]) > 0.5) for i in range(12)]
    assert voted[4].tolist() == by_hand


@pytest.mark.parametrize("aggregate", ["none", "majority", "dawid-skene"])
def test_a_single_teacher_passes_through_whatever_the_setting(aggregate):
    _, feedback, segments = _asked("PbRL/Reacher-mistake0.3-v0")
    rows = session_rows(feedback, segments, aggregate)
    assert (rows[4] == feedback.labels).all() and (rows[5] == feedback.query_ids).all()
    assert all((rows[i] == segments[i]).all() for i in range(4))


@pytest.mark.parametrize("aggregate", ["none", "majority", "dawid-skene"])
def test_a_run_with_a_crowd_asks_pairs_by_k_and_trains_on_what_the_setting_says(aggregate, tmp_path):
    env = gym.make(CROWD)
    config = tiny_config(crowd__aggregate=aggregate, feedback__per_session=9, feedback__total=27)
    agent = RIME(env, config, run_dir=tmp_path)
    agent.learn()
    pbrl = env.unwrapped
    assert agent.feedback_asked == pbrl.feedback_used == 27  # 3 sessions of 3 pairs x 3 labels
    log = pbrl.feedback_log()
    if aggregate == "none":
        assert len(agent.data) == 27 - int(log.skipped.sum())
        assert (agent.data.labels == log.labels[agent.data.query_ids]).all()
    else:
        assert len(agent.data) == 9 and (agent.data.query_ids % 3 == 0).all()  # one row a pair
        for session in range(3):  # the aggregate, session by session, is crowd-kit's
            rows = np.arange(9 * session, 9 * session + 9)
            found = aggregate_labels(rows // 3, log.labeller[rows], log.labels[rows], aggregate)
            assert (agent.data.labels[3 * session : 3 * session + 3] == found.labels).all()
    assert RIMEConfig.from_dict(agent.config.to_dict()).crowd.aggregate == aggregate


def test_the_setting_is_checked_and_old_configs_read_as_none():
    with pytest.raises(ValueError, match="crowd.aggregate='glad' is not allowed; allowed: none, majority"):
        RIMEConfig.preset("smoke").override({"crowd.aggregate": "glad"})
    old = RIMEConfig.preset("smoke").to_dict()
    del old["crowd"]
    assert RIMEConfig.from_dict(old).crowd.aggregate == "none"


def test_an_aggregator_without_crowd_kit_is_one_line_from_rime_train(tmp_path, python_without):
    code = (
        "from pbrl_envs.scripts import rime_train\n"
        "sys.argv = ['rime-train', '--env', 'PbRL/Reacher-crowdmixed_k3-v0', '--crowd.aggregate', 'majority',"
        f" '--run-dir', {str(tmp_path / 'run')!r}]\n"
        "sys.exit(rime_train())\n"
    )
    result = python_without(["crowdkit"], code, timeout=300)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert lines[0].startswith("rime-train: error: ") and lines[0].endswith(
        "crowd.aggregate='majority' needs the [crowd] extra: "
        "pip install 'pbrl-envs[crowd]' (missing module 'crowdkit')"
    )
    assert not (tmp_path / "run").exists()  # refused before the run started
