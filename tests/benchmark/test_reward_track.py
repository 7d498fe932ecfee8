"""The reward-learning track's parts: pools, the sampler, metrics, learners, records and their errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from pbrl_envs import RewardLearner, RewardLearnerConfig
from pbrl_envs.reward_track import metrics
from pbrl_envs.reward_track.cells import RewardCell, RewardPlan, run_reward_cell
from pbrl_envs.reward_track.learner import load_learner
from pbrl_envs.reward_track.pools import PoolSpec, load_pool, pool_folder, read_pool
from pbrl_envs.reward_track.records import cell_state, read_records, record_problem
from pbrl_envs.reward_track.sessions import distinct_pairs, heldout_pairs, parse_teacher, training_pairs

SPEC = PoolSpec("Reacher", policies=("random", "linear"), episodes=6, seed=0)
"""24 segments of 25 steps: 16 in training, 8 held out."""


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("cache")
    load_pool(SPEC, path)
    return path


def tiny_plan(cache, **fields) -> RewardPlan:
    settings = {"labels": 40, "per_session": 20, "heldout_pairs": 100, "policies": SPEC.policies,
                "episodes": SPEC.episodes, "cache": str(cache), "preset": "smoke", **fields}  # fmt: skip
    return RewardPlan(**settings)


HERE = __file__


class Recorder:
    """Learns nothing (``-|a|``); its diagnostics say what it was given."""

    def __init__(self, config):
        self.config, self.labels, self.shapes = config, [], []

    def fit_session(self, obs_a, act_a, obs_b, act_b, labels):
        self.labels.extend(labels.tolist())
        self.shapes.append([list(obs_a.shape), list(act_a.shape), list(obs_b.shape), list(act_b.shape)])

    def reward(self, obs, act):
        return -np.abs(act).sum(axis=1)

    def trusted(self):
        return np.arange(len(self.labels)) % 2 == 0  # every other label flagged

    def diagnostics(self):
        return {"labels": self.labels, "shapes": self.shapes}


class WrongShape(Recorder):
    def reward(self, obs, act):
        return np.zeros((len(obs), 1))


class Nan(Recorder):
    def reward(self, obs, act):
        out = np.zeros(len(obs))
        out[3] = np.nan
        return out


class BadMask(Recorder):
    def trusted(self):
        return np.ones(3)


class NoReward:
    def __init__(self, config):
        pass

    def fit_session(self, *arrays):
        pass


# -------------------------------------------------------------------------------------------- pools
def test_two_generations_of_one_spec_are_byte_identical_and_another_seed_is_not(cache, tmp_path):
    first, again = read_pool(pool_folder(SPEC, cache)), load_pool(SPEC, tmp_path)
    assert first.content_hash == again.content_hash
    for name in ("obs", "act", "rewards", "policy", "held_out"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
    assert first.obs.shape == (24, 25, 10) and first.held_out.sum() == 8
    assert set(first.policy.tolist()) == {0, 1} and first.obs.dtype == np.float32
    other = load_pool(PoolSpec("Reacher", policies=("random", "linear"), episodes=6, seed=1), tmp_path)
    assert other.content_hash != first.content_hash and other.pool_id != first.pool_id
    spec = json.loads((first.folder / "spec.json").read_text())  # the spec file describes it
    assert spec["spec"]["policies"] == ["random", "linear"] and spec["content_hash"] == first.content_hash


def test_a_damaged_pool_cache_is_refused_in_one_line(cache, tmp_path):
    folder = tmp_path / pool_folder(SPEC, cache).name
    shutil.copytree(pool_folder(SPEC, cache), folder)
    with np.load(folder / "pool.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["rewards"][0, 0] += 1.0  # one reward edited
    np.savez_compressed(folder / "pool.npz", **arrays)
    with pytest.raises(
        ValueError, match=r"^pool cache .* is damaged: pool\.npz hashes to \w{12}, spec\.json says"
    ):
        read_pool(folder)
    (folder / "pool.npz").write_bytes(b"PK\x03\x04 cut short")
    with pytest.raises(
        ValueError, match=r"^pool cache .* cannot be read \(.*\); delete .* to make it again$"
    ):
        read_pool(folder)


def test_a_policy_without_its_snapshot_is_named(tmp_path):
    with pytest.raises(ValueError, match=r"pool policy 'sac:3000': no snapshot file .*Reacher_sac_3000\.npz"):
        load_pool(PoolSpec("Reacher", policies=("random", "sac:3000")), tmp_path)
    with pytest.raises(ValueError, match="pool episodes must be an int >= 3, got 2"):
        PoolSpec("Reacher", episodes=2)


# ----------------------------------------------------------------------------------------- sessions
def test_every_learner_and_teacher_of_a_seed_meets_the_same_pairs_and_noise(cache):
    pool = read_pool(pool_folder(SPEC, cache))
    low, high = (
        training_pairs(pool, t, seed=3, labels=60, per_session=20) for t in ("mistake0.1", "mistake0.3")
    )
    np.testing.assert_array_equal(low.first, high.first)
    np.testing.assert_array_equal(low.second, high.second)
    assert (low.answer.corrupted <= high.answer.corrupted).all() and high.answer.corrupted.sum() > 0
    assert not pool.held_out[np.concatenate([low.first, low.second])].any()
    shorter = training_pairs(pool, "mistake0.3", seed=3, labels=20, per_session=20)
    np.testing.assert_array_equal(shorter.first, high.first[:20])  # a shorter draw is the longer's prefix
    assert high.sessions == 3 and high.session.tolist() == [1] * 20 + [2] * 20 + [3] * 20
    other = training_pairs(pool, "mistake0.3", seed=4, labels=60, per_session=20)
    assert not np.array_equal(other.first, high.first)
    held = heldout_pairs(pool, seed=3, count=1000)
    assert len(held.first) == 28 and pool.held_out[np.concatenate([held.first, held.second])].all()


def test_distinct_pairs_refuses_more_pairs_than_the_segments_hold():
    with pytest.raises(ValueError, match="^11 pairs asked, but the pool's 5 segments hold 10 distinct pairs"):
        distinct_pairs(np.arange(5), 11, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("mistke0.3", r"^teacher 'mistke0.3' does not parse: unknown teacher component 'mistke0.3'"),
        ("mistake1.5", r"^teacher 'mistake1.5' does not parse: invalid value"),
        ("human", r"^teacher 'human': the reward track labels with scripted teachers only$"),
    ],
)
def test_a_teacher_spec_that_does_not_parse_is_named(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_teacher(spec)


# ------------------------------------------------------------------------------------------ metrics
def test_metrics_on_known_values():
    assert metrics.spearman(np.array([1.0, 2.0, 3.0]), np.array([3.0, 2.0, 1.0])) == pytest.approx(-1.0)
    assert metrics.spearman(np.ones(4), np.arange(4.0)) is None
    found = metrics.detection(np.array([True, False, False]), np.array([False, False, False]))
    assert found == {"detect_precision": 0.0, "detect_recall": None, "flagged": pytest.approx(1 / 3)}
    assert metrics.detection(None, np.zeros(3, bool))["flagged"] is None


# ---------------------------------------------------------------------------------------- learners
def test_a_cell_gives_the_learner_the_sessions_pairs_without_skips_and_scores_its_hooks(cache, tmp_path):
    plan = tiny_plan(cache)
    record = run_reward_cell(RewardCell(f"{HERE}:Recorder", "Reacher", "skip1_mistake0.2", 1), plan, tmp_path)
    seen = record["diagnostics"]["labels"]
    assert record["labels"]["asked"] == 40 and 0 < record["labels"]["skipped"] < 40
    assert len(seen) == record["labels"]["given"] == 40 - record["labels"]["skipped"]
    assert set(seen) <= {0.0, 0.5, 1.0}  # no NaN reaches the learner
    assert all(shape[0] == shape[2] and shape[0][1:] == [25, 10] for shape in record["diagnostics"]["shapes"])
    assert record["metrics"]["flagged"] == pytest.approx(len(seen[1::2]) / len(seen))
    assert record["teacher"] == "skip1_mistake0.2" and record["eps_mistake"] == 0.2
    assert record_problem(json.loads((tmp_path / "record.json").read_text())) is None


@pytest.mark.parametrize(
    ("learner", "message"),
    [
        (
            "WrongShape",
            r"reward\(obs \(200, 10\), act \(200, 2\)\) returned shape \(200, 1\); the track needs one "
            r"reward per transition, shape \(200,\)$",
        ),
        ("Nan", r"returned nan at 1 of 200 transitions; the track needs a finite reward per transition$"),
        (
            "BadMask",
            r"trusted\(\) returned float64 of shape \(3,\); the track needs a bool mask over the \d+ labels",
        ),
        (
            "NoReward",
            r"built a NoReward without reward; a learner needs fit_session\(.*\) and reward\(obs, act\)$",
        ),
    ],
)
def test_a_bad_learner_is_refused_in_one_line_naming_it(cache, tmp_path, learner, message):
    cell = RewardCell(f"{HERE}:{learner}", "Reacher", "mistake0.3", 0)
    with pytest.raises(ValueError, match=message) as error:
        run_reward_cell(cell, tiny_plan(cache), tmp_path)
    assert "\n" not in str(error.value) and learner in str(error.value)


def test_an_unknown_learner_names_the_registered_ones():
    with pytest.raises(
        ValueError,
        match=r"^unknown reward learner 'nope'; registered: adt, ls, mae, pebble, rime, "
        r"rime-paper, rime-ws, tce \(or give module:attr\)$",
    ):
        load_learner("nope")


def test_the_reference_learners_train_exactly_what_the_agent_trains():
    import torch

    from rime_agent.reward_learners import Pebble, Rime, rime_config
    from rime_agent.reward_training import build_reward_learner

    config = RewardLearnerConfig("Reacher", obs_dim=3, act_dim=2, segment_length=5, seed=7, labels=16,
                                 per_session=8, preset="smoke",
                                 overrides={"mixed_precision": False})  # fmt: skip
    rng = np.random.default_rng(0)
    o, a = rng.normal(size=(2, 8, 5, 3)).astype(np.float32), rng.normal(size=(2, 8, 5, 2)).astype(np.float32)
    labels = rng.integers(0, 2, 8).astype(np.float32)
    learner = Pebble(config)
    assert isinstance(learner, RewardLearner) and not hasattr(learner, "trusted")
    learner.fit_session(o[0], a[0], o[1], a[1], labels)
    resolved = rime_config("pebble", config, {})
    assert resolved == learner.config and resolved.reward.max_epochs == 3  # the smoke preset's
    generator = torch.Generator().manual_seed(_seed(7))
    model, trainer = build_reward_learner(resolved, 3, 2, generator)
    from rime_agent.preferences import PreferenceDataset

    data = PreferenceDataset(5, 3, 2)
    data.add(o[0], a[0], o[1], a[1], labels, np.arange(8), np.arange(8), np.arange(8))
    trainer.train_session(data)
    obs, act = o.reshape(-1, 3), a.reshape(-1, 2)
    np.testing.assert_array_equal(learner.reward(obs, act), model.predict_rewards(obs, act))
    rime = Rime(config)
    rime.fit_session(o[0], a[0], o[1], a[1], labels)
    assert rime.trusted().shape == (8,) and rime.trusted().dtype == bool and rime.config.denoise.lower_bound


def _seed(seed: int) -> int:
    from rime_agent.reward_learners import _WEIGHTS_STREAM

    return int(np.random.SeedSequence([seed, _WEIGHTS_STREAM]).generate_state(1)[0])


# ----------------------------------------------------------------------------------------- records
def test_records_are_checked_on_read_and_a_bad_one_is_not_finished(cache, tmp_path):
    out = tmp_path / "out"
    cell = RewardCell(f"{HERE}:Recorder", "Reacher", "mistake0.3", 0)
    record = run_reward_cell(cell, tiny_plan(cache), out / "cells" / cell.key)
    assert cell_state(out, cell) == "finished"
    path = out / "cells" / cell.key / "record.json"
    good = json.loads(path.read_text())
    for edit, problem in (
        (
            {"metrics": {**good["metrics"], "agreement": 1.5}},
            "'metrics.agreement' is 1.5, not a share in [0, 1]",
        ),
        ({"sessions": good["sessions"][:1]}, "'sessions' has 1 rows, 'labels.sessions' says 2"),
        ({"status": "failed"}, "status is 'failed', not 'finished'"),
        ({"format": "pbrl_envs.reward_record/0"}, "not a pbrl_envs.reward_record/1 record"),
    ):
        assert problem in record_problem({**good, **edit})
    path.write_text(path.read_text()[:200])
    assert cell_state(out, cell) == "invalid"
    records, invalid = read_records(out)
    assert records == [] and "not JSON" in invalid[path]
    assert record["cell"]["learner"] == cell.learner


def test_the_modules_examples_run():
    import doctest

    from pbrl_envs.reward_track import cells, learner, pools, records, sessions, sweep

    for module in (cells, learner, metrics, pools, records, sessions, sweep):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.attempted > 0 and result.failed == 0, module.__name__


def test_the_ray_backend_runs_reward_cells_as_the_local_one_does(cache, tmp_path):
    import ray  # in the test extra

    from pbrl_envs.reward_track.sweep import RewardSweep

    sweep = RewardSweep([f"{HERE}:Recorder"], ["Reacher"], ["mistake0.3"], [0, 1], tiny_plan(cache))
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        summary = sweep.run(tmp_path / "ray", backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert (summary.finished, summary.failed) == (2, 0)
    assert sweep.run(tmp_path / "local", progress=False, workers=1).finished == 2
    for backend in ("ray", "local"):
        assert [cell_state(tmp_path / backend, c) for c in sweep.cells] == ["finished", "finished"]
    ray_records, local_records = (read_records(tmp_path / backend)[0] for backend in ("ray", "local"))
    assert [r["metrics"] for r in ray_records] == [r["metrics"] for r in local_records]


def test_a_pools_id_holds_its_snapshots_content(tmp_path):
    from pathlib import Path

    repo = Path(HERE).resolve().parents[2] / "benchmarks/results/reward_robustness/cache/snapshots"
    spec = PoolSpec("Walker-walk", policies=("random", "sac:3000"))
    mine = tmp_path / "snapshots"
    mine.mkdir()
    shutil.copy(repo / "Walker-walk_sac_3000.npz", mine)
    same = pool_folder(spec, tmp_path, repo), pool_folder(spec, tmp_path)  # CACHE/snapshots by default
    assert same[0] == same[1] and same[0].parent == tmp_path / "reward_pools"
    with np.load(mine / "Walker-walk_sac_3000.npz") as data:
        weights = {k: data[k] for k in data.files}
    weights["mu.bias"] = weights["mu.bias"] + 1.0  # another SAC run's snapshot
    np.savez_compressed(mine / "Walker-walk_sac_3000.npz", **weights)
    assert pool_folder(spec, tmp_path) != same[0]
    assert spec.defining(mine)["snapshots"]["sac:3000"] != spec.defining(repo)["snapshots"]["sac:3000"]
