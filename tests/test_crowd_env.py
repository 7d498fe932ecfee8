"""Crowd teachers in the env (issue 44): ids, check_env, keyed assignment through queries, the budget,
labeller ids through state files, the preference schema, Minari export, the generator and the human app."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import FAST_TASK, rollout
from gymnasium.utils.env_checker import check_env

import pbrl_envs
from pbrl_envs import CrowdConfig, FeedbackBudgetExceeded
from pbrl_envs.datasets import OfflineSpec, aggregate_dataset, generate, labeller_rows, load_dataset

CROWD = f"PbRL/{FAST_TASK}-crowdmixed_k3-v0"


def _pairs(env: gym.Env, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    starts = env.unwrapped.segment_starts()
    rng = np.random.default_rng(seed)
    chosen: dict[tuple[int, int], tuple[int, int]] = {}
    while len(chosen) < n:
        a, b = rng.choice(starts, size=2, replace=False).tolist()
        chosen.setdefault((min(a, b), max(a, b)), (a, b))
    pairs = np.array(list(chosen.values()))
    return pairs[:, 0], pairs[:, 1]


def _run(spec: str = CROWD, steps: int = 400, **kwargs) -> gym.Env:
    env = gym.make(spec, **kwargs)
    rollout(env, steps)
    return env


@pytest.mark.parametrize("teacher", pbrl_envs.teachers.CROWD_TEACHERS)
def test_every_crowd_id_makes_steps_answers_and_passes_check_env(teacher):
    env = _run(f"PbRL/{FAST_TASK}-{teacher}-v0", steps=200)
    pbrl = env.unwrapped
    k = pbrl.labels_per_pair
    assert k == (3 if teacher.endswith("_k3") else 1) and pbrl.teacher_name == teacher
    s0, s1 = _pairs(env, 6)
    feedback = pbrl.query(s0, s1)
    assert len(feedback) == 6 * k and pbrl.feedback_used == 6 * k
    assert (feedback.pair == np.repeat(np.arange(6), k)).all()
    assert (feedback.starts0 == np.repeat(s0, k)).all() and (feedback.starts1 == np.repeat(s1, k)).all()
    members = set(pbrl.teacher_config.labellers)
    assert set(feedback.labellers.tolist()) <= members
    for i in range(6):  # k distinct members a pair
        assert len(set(feedback.labellers[feedback.pair == i].tolist())) == k
    check_env(gym.make(f"PbRL/{FAST_TASK}-{teacher}-v0").unwrapped, skip_render_check=True)


def test_a_single_teacher_keeps_its_shape_with_empty_labellers():
    env = _run(f"PbRL/{FAST_TASK}-mistake0.3-v0", steps=200)
    s0, s1 = _pairs(env, 5)
    feedback = env.unwrapped.query(s0, s1)
    assert len(feedback) == 5 and feedback.labels.shape == (5,) and (feedback.starts0 == s0).all()
    assert feedback.labellers.tolist() == [""] * 5 and feedback.pair.tolist() == [0, 1, 2, 3, 4]
    assert env.unwrapped.labels_per_pair == 1
    assert env.unwrapped.feedback_log().labeller.tolist() == [""] * 5


def test_the_same_pair_meets_the_same_members_whatever_the_order_of_queries():
    env_a, env_b = _run(teacher_seed=5), _run(teacher_seed=5)
    s0, s1 = _pairs(env_a, 40)
    whole = env_a.unwrapped.query(s0, s1)
    order = np.random.default_rng(1).permutation(40)
    swap = np.random.default_rng(2).random(40) < 0.5  # and some asked the other way round
    got: dict[int, tuple[list[str], list[float]]] = {}
    for chunk in np.array_split(order, 7):  # in 7 queries of another order
        a = np.where(swap[chunk], s1[chunk], s0[chunk])
        b = np.where(swap[chunk], s0[chunk], s1[chunk])
        answer = env_b.unwrapped.query(a, b)
        for j, i in enumerate(chunk.tolist()):
            rows = answer.pair == j
            labels = answer.labels[rows]
            got[i] = (answer.labellers[rows].tolist(), (1 - labels if swap[i] else labels).tolist())
    for i in range(40):
        rows = whole.pair == i
        assert got[i] == (whole.labellers[rows].tolist(), whole.labels[rows].tolist())
    # asked again later, a pair gets its first answers (not a new draw of members)
    again = env_a.unwrapped.query(s0[:5], s1[:5])
    assert (again.labels == whole.labels[:15]).all() and (again.labellers == whole.labellers[:15]).all()


def test_each_member_label_costs_one_unit_and_a_refused_query_charges_nothing():
    env = _run(feedback_budget=10)
    pbrl = env.unwrapped
    s0, s1 = _pairs(env, 4)
    with pytest.raises(
        FeedbackBudgetExceeded,
        match=r"query of 4 pairs \(12 labels, 3 a pair\) exceeds the feedback budget: 10 left",
    ):
        pbrl.query(s0, s1)
    assert pbrl.feedback_used == 0 and len(pbrl.feedback_log()) == 0 and pbrl.feedback_refused == 12
    pbrl.query(s0[:3], s1[:3])
    assert pbrl.feedback_left == 1
    with pytest.raises(FeedbackBudgetExceeded):
        pbrl.check_query(s0[3:], s1[3:])


def test_per_labeller_truth_is_in_the_feedback_log():
    env = _run(f"PbRL/{FAST_TASK}-crowdadversary_k3-v0", steps=600)
    pbrl = env.unwrapped
    s0, s1 = _pairs(env, 150)
    pbrl.query(s0, s1)
    truth = pbrl.feedback_log().per_labeller()
    assert (
        truth["all"]["labels"] == 450
        and sum(truth[m]["labels"] for m in pbrl.teacher_config.labellers) == 450
    )
    assert truth["4:mistake1"]["accuracy"] < 0.02  # the adversary (ties are never flipped)
    for member in ("0:mistake0.1", "1:mistake0.1", "2:mistake0.1", "3:mistake0.1"):
        assert 0.8 < truth[member]["accuracy"] <= 1.0
    log = pbrl.feedback_log()
    overall = float((~log.corrupted[~log.skipped]).mean())
    assert truth["all"]["accuracy"] == pytest.approx(overall)


def test_labeller_ids_round_trip_through_a_state_file(tmp_path):
    env = _run()
    pbrl = env.unwrapped
    s0, s1 = _pairs(env, 8)
    pbrl.query(s0, s1)
    pbrl.save_state(str(tmp_path / "teacher.npz"))
    resumed = gym.make(CROWD).unwrapped
    resumed.load_state(str(tmp_path / "teacher.npz"))
    log, back = pbrl.feedback_log(), resumed.feedback_log()
    assert (back.labeller == log.labeller).all() and (back.labels[~np.isnan(back.labels)] ==
                                                      log.labels[~np.isnan(log.labels)]).all()  # fmt: skip
    assert resumed.feedback_used == 24 and resumed.teacher_seed == pbrl.teacher_seed
    resumed.reset()
    again = resumed.query(s0[:2], s1[:2])  # the resumed run answers an earlier pair as it did
    assert (again.labellers == log.labeller[:6]).all()


def test_a_state_with_foreign_labellers_is_refused_and_changes_nothing(tmp_path):
    env = _run()
    pbrl = env.unwrapped
    s0, s1 = _pairs(env, 4)
    pbrl.query(s0, s1)
    state = pbrl.state_dict()
    state["log"] = {**state["log"], "labeller": np.array(["0:mistake0.05"] * 11 + ["9:oracle"])}
    other = _run()
    before = other.unwrapped.feedback_used, other.unwrapped.num_steps
    with pytest.raises(
        ValueError, match="'log/labeller' names '9:oracle', not a member of crowd crowdmixed_k3"
    ):
        other.unwrapped.load_state_dict(state)
    assert (other.unwrapped.feedback_used, other.unwrapped.num_steps) == before
    state["log"]["labeller"] = np.arange(12)
    with pytest.raises(ValueError, match="'log/labeller' must be a 1-D array of strings"):
        other.unwrapped.load_state_dict(state)
    # a state file from before labeller ids loads, with "" for each
    single = _run(f"PbRL/{FAST_TASK}-mistake0.3-v0")
    single.unwrapped.query(s0, s1)
    old = single.unwrapped.state_dict()
    old["log"] = {k: v for k, v in old["log"].items() if k != "labeller"}
    fresh = gym.make(f"PbRL/{FAST_TASK}-mistake0.3-v0").unwrapped
    fresh.load_state_dict(old)
    assert fresh.feedback_log().labeller.tolist() == [""] * 4


def test_labeller_ids_round_trip_through_the_schema_and_minari_export(tmp_path, monkeypatch):
    import minari

    env = _run()
    s0, s1 = _pairs(env, 10)
    env.unwrapped.query(s0, s1)
    path = env.unwrapped.export_preferences(str(tmp_path / "prefs.npz"), minari_root=tmp_path / "m")
    data = load_dataset(path)
    log = env.unwrapped.feedback_log()
    assert data["labeller"].tolist() == log.labeller.tolist() and len(data["labels"]) == 30
    assert set(data["teacher"].tolist()) == {"crowdmixed_k3"}
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "m"))
    transitions = minari.load_dataset(str(data["minari_dataset"]))
    for i in (0, 29):  # every member's row points at the pair's segments in the Minari dataset
        episode, offset = transitions[int(data["episode0"][i])], int(data["offset0"][i])
        h = env.unwrapped.segment_length
        assert (episode.observations[offset : offset + h] == data["observations0"][i]).all()
    merged = aggregate_dataset(data, "majority")
    assert len(merged["labels"]) == 10 and merged["votes"].tolist() == [3] * 10
    assert (merged["start0"] == s0).all() and set(merged["labeller"].tolist()) == {"majority"}


def test_the_offline_generator_writes_every_member_label(tmp_path):
    spec = OfflineSpec(
        FAST_TASK, teacher="crowdexperts_k3", num_pairs=30, episodes=3, seed=0, include_truth=True
    )
    made = generate(spec, tmp_path / "gen")
    data = load_dataset(made.pairs_path, include_truth=True)
    assert len(data["labels"]) == 90 and set(data["labeller"].tolist()) <= set(
        CrowdConfig.parse("crowdexperts").labellers
    )
    rows = labeller_rows(data)
    assert rows.pair.max() == 29 and (np.bincount(rows.pair) == 3).all()
    again = load_dataset(generate(spec, tmp_path / "again").pairs_path, include_truth=True)
    assert (again["labeller"] == data["labeller"]).all() and np.array_equal(
        again["labels"], data["labels"], equal_nan=True
    )
    with pytest.raises(ValueError, match="crowd redundancy k=4 is larger than the crowd"):
        OfflineSpec(FAST_TASK, teacher="crowd(mistake0.1,oracle)_k4")


@pytest.mark.parametrize(
    ("teacher", "message"),
    [
        ("crowd(mistake0.1,nonsense0.2)", "unknown crowd member spec 'nonsense0.2' (member 1)"),
        ("crowdmixed_k7", "crowd redundancy k=7 is larger than the crowd (5 members)"),
        ("crowdmixed_k0", "crowd redundancy k=0 is below 1"),
        ("crowd()", "a crowd needs at least one member, got 0"),
    ],
)
def test_gym_make_with_a_bad_crowd_is_one_line_naming_it(teacher, message):
    with pytest.raises(ValueError) as error:
        gym.make(f"PbRL/{FAST_TASK}-oracle-v0", teacher=teacher)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_a_crowd_config_object_and_its_spec_make_the_same_env():
    config = CrowdConfig(("mistake0.1", "mistake0.2", "oracle"), redundancy=2)
    by_object, by_spec = _run(teacher=config, teacher_seed=3), _run(teacher=config.name, teacher_seed=3)
    s0, s1 = _pairs(by_object, 10)
    a, b = by_object.unwrapped.query(s0, s1), by_spec.unwrapped.query(s0, s1)
    assert (a.labels == b.labels).all() and (a.labellers == b.labellers).all() and len(a) == 20
