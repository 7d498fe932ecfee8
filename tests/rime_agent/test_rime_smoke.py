"""Short training runs of every variant, the run directory's outputs, save/load, seeding."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import torch
from rime_helpers import FAST_ENV, QUIET, tiny_config

from rime_agent import ALGORITHMS, RIME, RIMEConfig


@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_every_variant_trains_and_spends_its_budget(algo, tmp_path):
    agent = RIME(FAST_ENV, tiny_config(algo), seed=0, run_dir=tmp_path).learn()
    assert agent.step == 700 and agent.sessions == 3
    assert agent.pbrl.feedback_used == agent.feedback_asked == 30
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["algo"] == algo and summary["feedback_used"] == 30 and summary["final_eval"] is not None
    sessions = (tmp_path / "sessions.csv").read_text().splitlines()
    assert len(sessions) == 1 + 3


def test_warm_start_trains_the_reward_model_during_pretraining_and_pebble_resets_the_critic(tmp_path):
    def after_pretraining(algo: str) -> tuple[RIME, RIME]:
        cfg = tiny_config(algo, feedback__total=0)
        fresh = RIME(FAST_ENV, cfg, seed=0, run_dir=tmp_path / f"{algo}-0")
        trained = RIME(FAST_ENV, cfg, seed=0, run_dir=tmp_path / algo).learn(total_steps=300)
        return fresh, trained

    fresh, rime = after_pretraining("rime")
    changed = [
        not torch.equal(a, b)
        for a, b in zip(fresh.reward_model.parameters(), rime.reward_model.parameters(), strict=True)
    ]
    assert all(changed)
    assert rime.timers.totals["warm_start"] > 0

    fresh, pebble = after_pretraining("pebble")
    same = [
        torch.equal(a, b)
        for a, b in zip(fresh.reward_model.parameters(), pebble.reward_model.parameters(), strict=True)
    ]
    assert all(same)  # no warm start

    # PEBBLE's critic optimiser was rebuilt at step 300, which then took the official 100 updates after
    # pre-training; RIME's kept its 199 steps of pre-training and took the same 100
    def adam_steps(agent: RIME) -> int:
        return int(next(iter(agent.model.critic.optimizer.state.values()))["step"])

    assert adam_steps(pebble) == 100 and adam_steps(rime) == 299


def test_queried_segments_are_the_agents_own_transitions(tmp_path):
    agent = RIME(FAST_ENV, tiny_config(), seed=0, run_dir=tmp_path).learn(total_steps=400)
    data = agent.data
    for i in range(0, len(data), 7):
        start = int(data.column("starts0")[i])
        segment = agent.pbrl.segment(start)
        np.testing.assert_array_equal(segment.observations, data.column("obs0")[i])
        np.testing.assert_allclose(segment.actions, data.column("act0")[i], atol=1e-6)  # [-1, 1] rescaling


def test_smoke_preset_writes_the_whole_run_directory(tmp_path):
    cfg = RIMEConfig.preset("smoke").override({"run.progress_bar": False})
    agent = RIME(FAST_ENV, cfg, seed=0, run_dir=tmp_path).learn()
    names = ["config.json", "metrics.csv", "evaluations.csv", "sessions.csv", "summary.json", "curve.png"]
    names += ["model.pt", "checkpoint/state.pt", "checkpoint/env.npz", "checkpoint/buffer.npz"]
    for name in names:
        assert (tmp_path / name).exists(), name
    assert any((tmp_path / "tb").iterdir())
    header = (tmp_path / "sessions.csv").read_text().splitlines()[0].split(",")
    columns = ["tau_lower", "rho", "trusted_frac", "flipped_frac", "rational_agreement"]
    for column in [*columns, "trust_precision", "trust_recall", "flip_accuracy"]:
        assert column in header
    evaluations = (tmp_path / "evaluations.csv").read_text().splitlines()
    assert [row.split(",")[0] for row in evaluations[1:]] == ["1000", "2000"]
    # the threshold's trajectory: every epoch in epochs.csv, first and last per session in sessions.csv
    with (tmp_path / "epochs.csv").open(newline="") as f:
        epochs = list(csv.DictReader(f))
    with (tmp_path / "sessions.csv").open(newline="") as f:
        sessions = list(csv.DictReader(f))
    assert len(epochs) == sum(int(r["epochs"]) for r in sessions)
    assert [int(r["epoch"]) for r in epochs] == list(range(len(epochs)))
    first = epochs[0]  # official semantics: rho 0 and var 1, so -ln(1e-8) + min(3 * 1, 3); warm-up from 0
    assert float(first["tau_lower"]) == pytest.approx(-math.log(1e-8) + 3.0, rel=1e-5)
    assert [float(first[k]) for k in ("rho", "uncertainty", "learning_rate")] == [0.0, 3.0, 0.0]
    for row in sessions:
        mine = [e for e in epochs if e["session"] == row["session"]]
        assert row["tau_lower_first"] == mine[0]["tau_lower"] and row["tau_lower"] == mine[-1]["tau_lower"]
        assert row["rho"] == mine[-1]["rho"] and row["uncertainty"] == mine[-1]["uncertainty"]
        assert float(row["kl_var"]) > 0
    # each session's own reward-training and relabelling seconds; together the run's totals
    for part, column in (("reward_training", "reward_seconds"), ("relabel_sessions", "relabel_seconds")):
        per_session = [float(r[column]) for r in sessions]
        assert all(s > 0 for s in per_session)
        assert sum(per_session) <= agent.diagnostics()["seconds"][part] + 1e-3 * len(per_session)
    assert sum(float(r["reward_seconds"]) for r in sessions) == pytest.approx(
        agent.timers.totals["reward_training"], rel=1e-3
    )
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["seed"] == 0 and config["config"]["feedback"]["total"] == 60
    assert agent.pbrl.feedback_used == 60


def test_save_and_load_give_the_same_policy_and_reward_model(tmp_path):
    agent = RIME(FAST_ENV, tiny_config(), seed=0, run_dir=tmp_path).learn(total_steps=350)
    agent.save(tmp_path / "agent.pt")
    loaded = RIME.load(tmp_path / "agent.pt")
    obs = np.random.default_rng(0).normal(size=(5, 10)).astype(np.float32)
    for o in obs:
        np.testing.assert_allclose(loaded.predict(o), agent.predict(o), rtol=1e-6)
    np.testing.assert_allclose(
        loaded.reward_model.predict_rewards(obs, obs[:, :2]),
        agent.reward_model.predict_rewards(obs, obs[:, :2]),
    )
    assert loaded.config == agent.config


def test_seed_zero_stays_zero_and_runs_repeat(tmp_path):
    cfg = tiny_config(run__total_steps=400, **{"run.eval_every": 0})
    a = RIME(FAST_ENV, cfg, seed=0, run_dir=tmp_path / "a").learn()
    b = RIME(FAST_ENV, cfg, seed=0, run_dir=tmp_path / "b").learn()
    c = RIME(FAST_ENV, cfg, seed=42, run_dir=tmp_path / "c").learn()
    assert a.seed == 0 and a.model.seed == 0
    log_a, log_b, log_c = (x.pbrl.feedback_log() for x in (a, b, c))
    np.testing.assert_array_equal(log_a.starts0, log_b.starts0)
    np.testing.assert_array_equal(log_a.labels, log_b.labels)
    assert not np.array_equal(log_a.starts0, log_c.starts0)  # seed 0 is not silently another seed


def test_bad_seed_is_refused():
    with pytest.raises(ValueError, match="seed must be a non-negative int, got -1"):
        RIME(FAST_ENV, tiny_config(), seed=-1)


def test_a_non_pbrl_env_is_refused():
    import gymnasium as gym

    with pytest.raises(ValueError, match="RIME needs a PbRL/... env"):
        RIME(gym.make("Pendulum-v1"), RIMEConfig.preset("smoke").override(QUIET))


def test_a_uniform_session_with_fewer_distinct_pairs_than_asked_asks_those_it_has(tmp_path):
    # One 50-step Reacher episode holds 26 segment starts: 200 uniform draws repeat pairs, which are dropped.
    cfg = tiny_config(feedback__per_session=200, feedback__total=200, feedback__recent_episodes=1)
    agent = RIME(FAST_ENV, cfg, seed=0, run_dir=tmp_path).learn(total_steps=310)
    assert agent.sessions == 1 and 0 < agent.feedback_asked < 200
    assert agent.pbrl.feedback_used == agent.feedback_asked == len(agent.data)


def test_time_parts_count_each_second_once_labelling_inside_mrn_and_relabels_included():
    from rime_agent.timing import Timers, time_parts

    timers = Timers()
    with timers("sac_update"):
        with timers("knn"):
            pass
    assert set(timers.totals) == {"sac_update", "knn", "knn@sac_update"}
    totals = {"sac_update": 10.0, "knn": 2.0, "knn@sac_update": 2.0, "label": 8.0, "label@sac_update": 1.0,
              "label@relabel": 3.0, "label@mrn": 4.0, "relabel": 3.5, "mrn": 6.0}  # fmt: skip
    parts = time_parts(totals)
    assert (parts["sac_updates"], parts["knn"], parts["label_new_transitions"]) == (7.0, 2.0, 1.0)
    assert (parts["mrn_bilevel"], parts["relabel_sessions"]) == (6.0, 3.5)
    assert sum(parts.values()) == 10.0 + 3.5 + 6.0  # the top-level sections, nothing twice
