"""The human teacher behind ``query()``: labels from the store, budget, timeouts, resumes, runs."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from human_helpers import SEGMENT, Labeller, human_env

from pbrl_envs.human import HumanFeedbackTimeout, LabelStore
from pbrl_envs.human.encode import media_type
from pbrl_envs.human.store import LABEL_VALUES

ANSWERS = ("left", "right", "equal", "skip")


def by_start(start0: int, start1: int) -> str:
    return ANSWERS[(start0 // SEGMENT) % 4]


def test_query_returns_exactly_the_labels_people_gave(tmp_path):
    env = human_env(tmp_path)
    starts0, starts1 = np.arange(0, 80, 10), np.arange(150, 230, 10)
    person = Labeller(LabelStore(tmp_path), "bob", by_start, count=8)
    person.start()
    feedback = env.query(starts0, starts1)
    person.join()
    answers = [LABEL_VALUES[by_start(a, b)] for a, b in zip(starts0, starts1, strict=True)]
    expected = np.array([np.nan if a is None else a for a in answers], dtype=np.float32)
    assert np.isnan(expected).sum() == 2 and (expected == 0.5).sum() == 2
    np.testing.assert_array_equal(feedback.labels, expected)
    assert env.feedback_used == 8
    log = env.feedback_log()
    # The log's rational labels are the oracle's on the true (backflip) returns.
    rewards = env._history.rewards
    returns0 = np.array([rewards[a : a + SEGMENT].sum() for a in starts0])
    returns1 = np.array([rewards[b : b + SEGMENT].sum() for b in starts1])
    np.testing.assert_array_equal(log.rational, (returns1 > returns0).astype(np.float32))
    np.testing.assert_array_equal(log.skipped, np.isnan(expected))
    np.testing.assert_array_equal(log.equal, expected == 0.5)
    np.testing.assert_array_equal(log.corrupted, ~np.isnan(expected) & (expected != log.rational))
    assert not log.flipped.any()
    assert len(list((tmp_path / "clips").glob("*.webm"))) == 16  # the default format
    assert not list((tmp_path / "clips").glob("*.webp"))
    env.close()


def test_a_timeout_charges_nothing_and_the_retry_takes_the_labels_given_meanwhile(tmp_path):
    env = human_env(tmp_path, timeout_s=0.3)
    starts0, starts1 = [0, 20, 40], [100, 120, 140]
    with pytest.raises(HumanFeedbackTimeout, match=r"3 of 3 pairs .* still unlabelled after 0.3 s"):
        env.query(starts0, starts1)
    assert env.feedback_used == 0 and len(env.feedback_log()) == 0
    store = LabelStore(tmp_path)
    for _ in range(3):
        pending = store.next_pair("bob")
        store.record_label(pending.pair_id, "right", "bob")
    clips = sorted((tmp_path / "clips").iterdir())
    feedback = env.query(starts0, starts1)
    np.testing.assert_array_equal(feedback.labels, [1.0, 1.0, 1.0])
    assert env.feedback_used == 3
    assert sorted((tmp_path / "clips").iterdir()) == clips  # nothing rendered or queued twice
    assert store.runs()[0]["pairs"] == 3
    env.close()


@pytest.mark.parametrize(("clip_format", "magic"), [("webm", b"\x1aE\xdf\xa3"), ("webp", b"RIFF")])
def test_clips_are_written_in_the_configured_format_before_the_run_waits(tmp_path, clip_format, magic):
    clips = {"width": 32, "height": 24, "format": clip_format}
    env = human_env(tmp_path, timeout_s=0.2, clips=clips)
    with pytest.raises(HumanFeedbackTimeout):
        env.query([0, 20], [100, 120])
    env.close()
    store = LabelStore(tmp_path)
    pending = store.next_pair("bob")
    paths = [store.clip_for(pending.pair_id, side, "bob") for side in (0, 1)]
    assert [path.name for path in paths] == [f"{pending.pair_id}-{side}.{clip_format}" for side in (0, 1)]
    assert all(path.read_bytes()[:4] == magic for path in paths)
    assert media_type(paths[0]) == {"webm": "video/webm", "webp": "image/webp"}[clip_format]
    assert sorted(path.suffix for path in (tmp_path / "clips").iterdir()) == ["." + clip_format] * 4


def test_pairs_are_asked_once_and_each_query_is_a_session(tmp_path):
    env = human_env(tmp_path)
    store = LabelStore(tmp_path)
    person = Labeller(store, "bob", lambda a, b: "left", count=2)
    person.start()
    first = env.query([0, 0, 30], [100, 100, 130])  # one pair twice in one query
    person.join()
    np.testing.assert_array_equal(first.labels, [0.0, 0.0, 0.0])
    assert env.feedback_used == 3  # each asked pair costs budget, as with a scripted teacher
    assert len(person.given) == 2
    person = Labeller(store, "bob", lambda a, b: "right", count=1)
    person.start()
    second = env.query([130, 50], [30, 150])  # the swapped old pair is answered from the log
    person.join()
    np.testing.assert_array_equal(second.labels, [1.0, 1.0])
    assert [(r["pairs"], r["sessions"]) for r in store.runs()] == [(3, 2)]
    env.close()


def test_sides_are_a_coin_per_pair_and_answers_come_back_in_the_run_order(tmp_path):
    env = human_env(tmp_path / "a", steps=600, randomise_sides=True)
    starts0, starts1 = np.arange(0, 300, 10), np.arange(300, 600, 10)
    store = LabelStore(tmp_path / "a")
    person = Labeller(store, "bob", lambda a, b: "left", count=30)  # always the clip on the left
    person.start()
    labels = env.query(starts0, starts1).labels
    person.join()
    rows = store.find_pairs(env.human.run_name, starts0, starts1)
    swapped = np.array([row.swapped for row in rows])
    assert 5 < swapped.sum() < 25  # about half of 30 fair coins
    np.testing.assert_array_equal(labels, swapped.astype(np.float32))  # "left" on a swapped pair = second
    fixed = human_env(tmp_path / "b", steps=600)
    person = Labeller(LabelStore(tmp_path / "b"), "bob", lambda a, b: "left", count=5)
    person.start()
    np.testing.assert_array_equal(fixed.query(starts0[:5], starts1[:5]).labels, np.zeros(5))
    person.join()
    env.close(), fixed.close()


def test_the_run_name_survives_a_checkpoint_and_runs_keep_their_labellers(tmp_path):
    env = human_env(tmp_path, labeller="alice", run_name="rime-alice", algorithm="rime", timeout_s=0.2)
    other = human_env(tmp_path)
    store = LabelStore(tmp_path)
    alice_token = store.add_labeller("alice")
    assert store.labeller_for_token(alice_token) == "alice"
    with pytest.raises(HumanFeedbackTimeout):
        env.query([0], [100])
    assert store.next_pair("bob") is None  # alice's run is hers alone
    assert store.next_pair("alice") is not None
    assert store.runs()[0]["info"] == {"algorithm": "rime"}

    state = env.state_dict()
    restored = gym.make(
        "PbRL/Hopper-backflip-human-v0", segment_length=SEGMENT, human={"label_dir": str(tmp_path)}
    ).unwrapped
    restored.load_state_dict(state)
    assert restored.human.run_name == "rime-alice"
    assert other.human.run_name != "rime-alice" and other.human.run_name.startswith("run-")
    env.close(), other.close(), restored.close()


def test_bad_human_settings_are_refused_with_the_allowed_values(tmp_path):
    with pytest.raises(ValueError, match="human= settings need teacher='human'"):
        gym.make("PbRL/Hopper-backflip-oracle-v0", human={"label_dir": str(tmp_path)})
    with pytest.raises(ValueError, match=r"unknown human teacher fields \['timeout'\]; allowed: .*timeout_s"):
        gym.make("PbRL/Hopper-backflip-human-v0", human={"timeout": 3})
    with pytest.raises(ValueError, match="run_name 'a b' is not allowed"):
        gym.make("PbRL/Hopper-backflip-human-v0", human={"run_name": "a b"})
    with pytest.raises(ValueError, match="timeout_s must be a positive number"):
        gym.make("PbRL/Hopper-backflip-human-v0", human={"timeout_s": 0})
    env = gym.make("PbRL/Cartpole-swingup-human-v0", human={"label_dir": str(tmp_path)}).unwrapped
    assert env.teacher_name == "human" and env.human is not None  # any task takes the human teacher
    env.close()


def test_rime_train_learns_from_people_answering_in_the_labelling_directory(tmp_path):
    from rime_agent.cli import main

    label_dir = tmp_path / "labels"
    answers = iter(["skip", "skip", *(ANSWERS * 5)])  # two skips for certain, then all four answers in turn
    person = Labeller(LabelStore(label_dir), "bob", lambda a, b: next(answers), count=20, patience_s=600)
    person.start()
    human = {"label_dir": str(label_dir), "announce": False, "clips": {"width": 32, "height": 24}}
    argv = ["--env", "PbRL/Hopper-backflip-human-v0", "--preset", "smoke", "--run-dir", str(tmp_path / "run")]
    argv += ["--env-kwargs", json.dumps({"human": human, "episode_length": 200})]
    argv += ["--feedback.total", "20", "--feedback.per_session", "10", "--run.total_steps", "1000"]
    argv += ["--run.eval_episodes", "1"]
    assert main(argv) == 0
    person.join()
    (run,) = LabelStore(label_dir).runs()
    assert (run["pairs"], run["labelled"], run["sessions"]) == (20, 20, 2)
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["env_kwargs"]["human"]
    assert saved["run_name"] == run["run"]  # a resume before the first checkpoint finds the same run
    assert run["info"] == {"algorithm": "rime"}  # rime-train notes the algorithm, the page never shows it
    header, *rows = [line.split(",") for line in (tmp_path / "run" / "sessions.csv").read_text().splitlines()]
    column = {name: i for i, name in enumerate(header)}
    assert [int(row[column["asked"]]) for row in rows] == [10, 10]
    skipped = sum(int(row[column["skipped"]]) for row in rows)
    assert skipped == list(person.given.values()).count("skip") >= 2
    assert int(rows[-1][column["labels"]]) == 20 - skipped  # the agent learns from every answered pair
