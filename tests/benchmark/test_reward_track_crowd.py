"""Crowd teachers in the reward track (issue 44 item 5): equal total labels, aggregation, the sweep file."""

from __future__ import annotations

import argparse
import pathlib

import numpy as np
import pytest

from pbrl_envs import aggregate_labels
from pbrl_envs.reward_track.cells import RewardCell, RewardPlan, run_reward_cell
from pbrl_envs.reward_track.crowd import session_batch
from pbrl_envs.reward_track.pools import load_pool
from pbrl_envs.reward_track.sessions import parse_teacher, training_pairs

ROOT = pathlib.Path(__file__).resolve().parents[2]
SWEEP = ROOT / "benchmarks/sweeps/reward_track_crowd.toml"
FLOOR = "pbrl_envs.reward_track.cells:ActionSize"


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    return RewardPlan(labels=60, per_session=30, heldout_pairs=100, policies=("random", "linear"), episodes=6,
                      cache=str(cache))  # fmt: skip


def test_a_crowd_at_k3_asks_a_third_of_the_pairs_for_the_same_labels(plan):
    pool = load_pool(plan.pool_spec("Reacher"), plan.cache)
    one = training_pairs(pool, "crowdmixed", seed=2, labels=60, per_session=30)
    three = training_pairs(pool, "crowdmixed_k3", seed=2, labels=60, per_session=30)
    assert len(one.first) == len(three.first) == 60
    # the k = 3 cell's 20 pairs are the first 20 of the k = 1 cell's 60, each asked 3 times in one session
    assert (three.first[::3] == one.first[:20]).all() and (three.second[::3] == one.second[:20]).all()
    assert (np.bincount(three.answer.pair) == 3).all() and three.session.tolist() == [1] * 30 + [2] * 30
    for i in range(20):  # 3 distinct members a pair
        assert len(set(three.answer.labeller[three.answer.pair == i].tolist())) == 3


def test_aggregated_sessions_give_one_label_a_pair_by_crowd_kit(plan):
    pool = load_pool(plan.pool_spec("Reacher"), plan.cache)
    pairs = training_pairs(pool, "crowdadversary_k3", seed=0, labels=60, per_session=30)
    teacher = parse_teacher("crowdadversary_k3+majority")
    rows, labels, corrupted = session_batch(pairs, 1, teacher)
    answer = pairs.answer
    names = np.array(teacher.config.labellers)[answer.labeller[:30]]
    expected = aggregate_labels(answer.pair[:30], names, answer.labels[:30], "majority")
    assert (labels == expected.labels).all() and (rows == np.arange(0, 30, 3)).all()
    assert (corrupted == (labels != answer.rational[rows])).all()
    raw_rows, raw_labels, raw_corrupted = session_batch(pairs, 1, parse_teacher("crowdadversary_k3"))
    assert (raw_rows == np.arange(30)).all() and (raw_corrupted == answer.corrupted[:30]).all()


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("mistake0.3+majority", "only a crowd's labels are aggregated"),
        ("crowdmixed_k3+mean", "unknown aggregator 'mean'"),
        ("crowdmixed_k9", "crowd redundancy k=9 is larger than the crowd"),
    ],
)
def test_bad_crowd_teachers_are_one_line(spec, message):
    with pytest.raises(ValueError, match=message) as error:
        parse_teacher(spec)
    assert str(error.value).startswith(f"teacher {spec!r} does not parse") and "\n" not in str(error.value)


@pytest.mark.parametrize("learner", [FLOOR, "pebble", "rime"])
def test_crowd_cells_run_through_the_track_with_the_ce_and_rime_learners(plan, learner, tmp_path):
    records = {
        teacher: run_reward_cell(RewardCell(learner, "Reacher", teacher, 0), plan, tmp_path / teacher)
        for teacher in ("crowdmixed", "crowdmixed_k3+majority", "crowdmixed_k3+dawid-skene")
    }
    for teacher, record in records.items():
        assert record["labels"]["asked"] == 60 and record["teacher"] == teacher
        crowd = record["crowd"]
        assert crowd["redundancy"] == (1 if teacher == "crowdmixed" else 3)
        assert crowd["pairs"] == 60 // crowd["redundancy"] and 0.0 <= record["metrics"]["agreement"] <= 1.0
        assert set(crowd["member_accuracy"]) <= set(parse_teacher("crowdmixed").config.labellers)
    assert records["crowdmixed_k3+majority"]["labels"]["given"] == 20
    assert [s["labels"] for s in records["crowdmixed_k3+dawid-skene"]["sessions"]] == [10, 10]


def test_the_crowd_sweep_file_is_a_valid_grid_at_equal_labels():
    from pbrl_envs.benchmark.sweep import parse_seeds
    from pbrl_envs.reward_track.cli import _settings
    from pbrl_envs.reward_track.sweep import RewardSweep

    args = argparse.Namespace(sweep=SWEEP, set=[])
    settings = _settings(args)
    assert settings["labels"] % 3 == 0 and settings["per_session"] % 3 == 0
    plan = RewardPlan(labels=settings["labels"], per_session=settings["per_session"], cache="unused")
    sweep = RewardSweep(settings["learners"], settings["tasks"], settings["teachers"],
                        parse_seeds(settings["seeds"]), plan)  # fmt: skip
    assert sweep.teachers == ["crowdmixed", "crowdmixed_k3+majority", "crowdmixed_k3+dawid-skene"]
    assert len(sweep.tasks) == 2 and set(sweep.learners) == {"pebble", "rime"} and len(sweep.cells) == 60
    assert "pbrl-bench reward run --sweep benchmarks/sweeps/reward_track_crowd.toml" in SWEEP.read_text()


def test_a_sweep_of_crowd_teachers_runs_and_reports(plan, tmp_path):
    from pbrl_envs.reward_track.report import write_report
    from pbrl_envs.reward_track.sweep import RewardSweep

    teachers = ["crowdmixed", "crowdmixed_k3+majority", "crowdmixed_k3+dawid-skene"]
    sweep = RewardSweep([FLOOR], ["Reacher"], teachers, [0], plan)
    summary = sweep.run(tmp_path / "out", workers=1, progress=False)
    assert summary.finished == 3 and not summary.errors
    write_report(tmp_path / "out")  # no teacher on the mistake axis: the figure has no legend, no error
    report = (tmp_path / "out" / "report.md").read_text()
    assert all(f"| {t} |" in report for t in teachers)
