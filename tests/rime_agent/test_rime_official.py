"""What the official code runs: the warm-start targets, PEBBLE as train_PEBBLE.py, the steps after
pre-training, and the opt-in dead-member guard, each on hand-computed cases."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from rime_helpers import FAST_ENV, tiny_config

import pbrl_envs  # noqa: F401  (registers the envs)
from rime_agent import RIME, RIMEConfig
from rime_agent.buffer import PbRLReplayBuffer
from rime_agent.config import WarmStartConfig
from rime_agent.denoise import Discriminator
from rime_agent.intrinsic import (
    RunningMeanStd,
    StateEntropyReward,
    knn_distance,
    normalise,
    official_target,
    smallest_distances,
)
from rime_agent.preferences import PreferenceDataset
from rime_agent.presets import resolve
from rime_agent.reward_model import RewardEnsemble
from rime_agent.reward_training import RewardTrainer, build_reward_learner
from rime_agent.warm_start import WarmStart


def resolved(algo: str, env_id: str = "PbRL/Button-press-mistake0.3-v0", **overrides: object) -> RIMEConfig:
    env = gym.make(env_id).unwrapped
    cfg = RIMEConfig.preset("cpu", algo=algo).override(overrides)
    return resolve(cfg, env.task, env.protocol, env.feedback_left)


# ----------------------------------------------------------------------------------------- the target
def test_the_official_target_is_standardised_then_divided_by_the_larger_end_of_the_range():
    stats = RunningMeanStd()
    stats.update(torch.tensor([2.0, 4.0, 6.0]))  # mean 4, std sqrt(8/3)
    std = math.sqrt(8 / 3)
    low, high = 1.0, 9.0  # |(1 - 4) / std| = 1.84, |(9 - 4) / std| = 3.06: the scale is the second
    values = torch.tensor([1.0, 4.0, 9.0, 5.0])
    expected = [(v - 4.0) / std / (5.0 / std) for v in values.tolist()]
    assert official_target(values, stats, low, high).tolist() == pytest.approx(expected)
    assert official_target(values, stats, low, high).tolist() == pytest.approx([-0.6, 0.0, 1.0, 0.2])
    # the paper's target of the same values: clipped at 3 std, a different amplitude
    assert normalise(values, stats).tolist() == pytest.approx([-3 / (3 * std), 0.0, 1.0, 1 / (3 * std)])


def test_the_official_target_uses_the_statistics_of_sac_s_batches_and_leaves_them_as_they_are():
    reward = StateEntropyReward(k=2, log_distance=False)
    stored = torch.tensor([[0.0], [1.0], [3.0], [7.0], [15.0]])
    reward(stored[:3], stored)  # SAC's batch: the 2-NN distances of 0, 1, 3 are 3, 2, 3
    assert (reward.low, reward.high) == (2.0, 3.0)
    before = reward.state_dict()
    fresh = stored[3:]  # 2-NN distances 6 (of 7: 3 and 1 are 4 and 6 away) and 12
    target = reward.target(fresh, stored)
    assert reward.state_dict() == before
    d = knn_distance(fresh, stored, 2)
    assert d.tolist() == [6.0, 12.0]
    assert target.tolist() == pytest.approx(official_target(d, reward.stats, 2.0, 3.0).tolist())


def tiny_buffer(rows: int = 40, dim: int = 3) -> PbRLReplayBuffer:
    box = spaces.Box(-1, 1, (dim,), np.float32)
    buf = PbRLReplayBuffer(100, box, box, seed=0)
    rng = np.random.default_rng(0)
    for i in range(rows):
        buf.add_step(rng.normal(size=dim).astype(np.float32), np.zeros(dim, np.float32),
                     rng.uniform(-1, 1, dim).astype(np.float32), False, False, i, 0)  # fmt: skip
    return buf


@pytest.mark.parametrize("cached_knn", [True, False])
def test_the_official_warm_start_takes_its_steps_on_fresh_batches_with_the_summed_mse(cached_knn):
    buf = tiny_buffer()
    config = RIMEConfig(warm_start=WarmStartConfig(updates=5, batch_size=16))
    _, trainer = build_reward_learner(config, 3, 3, torch.Generator().manual_seed(0))
    intrinsic = StateEntropyReward(log_distance=False)
    stored = torch.as_tensor(buf.observations[:40, 0])
    sac_obs, sac_act = stored[:8], torch.as_tensor(buf.actions[:8, 0])
    sac_reward = intrinsic(sac_obs, stored)
    calls: list[tuple[torch.Tensor, torch.Tensor, float]] = []
    step = trainer.warm_start_step

    def recorded(obs: torch.Tensor, act: torch.Tensor, target: torch.Tensor, scale: float = 0.5) -> float:
        calls.append((obs, target, scale))
        return step(obs, act, target, scale)

    trainer.warm_start_step = recorded  # type: ignore[method-assign]
    warm = WarmStart(config.warm_start, trainer, intrinsic, buf, np.random.default_rng(3), cached_knn)
    warm.step(sac_obs, sac_act, sac_reward)
    assert len(calls) == 5 and all(len(obs) == 16 and scale == 1.0 for obs, _, scale in calls)
    rows = np.random.default_rng(3).integers(0, 40, size=16)  # the first fresh batch: its own stream
    assert torch.equal(calls[0][0], stored[rows])
    if cached_knn:  # the k-NN lists' distances, each from its two rows (rime_agent.intrinsic_cache)
        distance = smallest_distances(stored[rows], stored, intrinsic.k + 1, intrinsic.chunk, exact=True)
        expected = intrinsic.target_of_distance(distance[:, intrinsic.k])
    else:
        expected = intrinsic.target(stored[rows], stored)
    assert calls[0][1].tolist() == pytest.approx(expected.tolist())
    assert calls[0][1].tolist() == pytest.approx(intrinsic.target(stored[rows], stored).tolist(), rel=1e-5)
    assert not torch.equal(calls[0][0], calls[1][0])  # each step its own batch

    calls.clear()
    paper = WarmStart(WarmStartConfig(target="paper"), trainer, intrinsic, buf, np.random.default_rng(3))
    paper.step(sac_obs, sac_act, sac_reward)
    assert len(calls) == 1 and torch.equal(calls[0][0], sac_obs) and calls[0][2] == 0.5
    assert torch.equal(calls[0][1], sac_reward)  # the reward SAC itself received


def test_the_warm_start_loss_is_the_members_summed_mean_squared_error_times_its_scale():
    g = torch.Generator().manual_seed(0)
    model = RewardEnsemble(3, 1, hidden_dim=8, generator=g)
    obs, act, target = torch.randn(6, 3), torch.zeros(6, 1), torch.rand(6)
    expected = (model(obs, act) - target).pow(2).mean(dim=1).detach()  # (E,)
    for scale in (0.5, 1.0):
        same = RewardEnsemble(3, 1, hidden_dim=8, generator=torch.Generator().manual_seed(0))
        trainer = RewardTrainer(same, Discriminator(), g)
        assert trainer.warm_start_step(obs, act, target, scale) == pytest.approx(
            scale * float(expected.mean()), rel=1e-5
        )


# --------------------------------------------------------------------------------------- resolution
def test_every_rime_variant_warm_starts_as_the_official_code_unless_told_the_paper():
    official = resolved("rime")
    assert official.warm_start.target == "official"
    assert (official.warm_start.updates, official.warm_start.batch_size) == (5, official.sac.batch_size)
    assert official.pretrain.log_distance is False  # the official k-NN reward: the raw distance
    paper = resolved("rime", **{"warm_start.target": "paper"})
    assert (paper.warm_start.updates, paper.pretrain.log_distance) == (1, True)
    named = resolved("rime-paper-ws")
    assert named.warm_start == paper.warm_start and named.pretrain == paper.pretrain
    assert named.denoise == paper.denoise and named.reward == paper.reward
    explicit = resolved("rime", **{"pretrain.log_distance": True, "warm_start.batch_size": 512})
    assert (explicit.pretrain.log_distance, explicit.warm_start.batch_size) == (True, 512)
    for algo in ("rime-ws-only", "rime-no-lower", "rime-no-upper", "surf+rime", "rune+rime", "mrn+rime"):
        assert resolved(algo).warm_start.target == "official"


@pytest.mark.parametrize(("env_id", "max_epochs"), [("PbRL/Button-press-mistake0.3-v0", 10),
                                                    ("PbRL/Walker-walk-mistake0.3-v0", 50)])  # fmt: skip
def test_pebble_is_train_pebble_py_and_rime_with_components_off_keeps_rime_s_schedule(env_id, max_epochs):
    pebble, off = resolved("pebble", env_id), resolved("rime-components-off", env_id)
    rime = resolved("rime", env_id)
    r = pebble.reward
    assert (r.stop_accuracy, r.min_epochs, r.max_epochs, r.warmup_epochs) == (0.97, 1, max_epochs, 0)
    assert pebble.warm_start.enabled is False and pebble.warm_start.reset_critic is True
    assert pebble.pretrain.log_distance is False and pebble.pretrain.updates_after_pretraining == 100
    assert not (pebble.denoise.lower_bound or pebble.denoise.upper_bound)
    # RIME with its switches off: everything RIME's but the three switches
    assert off.reward == rime.reward and off.reward.stop_accuracy == 0.98 and off.reward.warmup_epochs > 0
    assert (off.warm_start.enabled, off.denoise.lower_bound, off.denoise.upper_bound) == (False,) * 3
    for algo in ("pebble-adt", "pebble-mae", "pebble-tce", "pebble-ls", "surf", "rune", "mrn"):
        assert resolved(algo, env_id).reward.warmup_epochs == 0, algo  # PEBBLE's trainer underneath
        assert resolved(algo, env_id).reward.stop_accuracy == 0.97, algo


def test_a_bad_warm_start_target_names_the_allowed_values():
    with pytest.raises(ValueError, match=r"warm_start.target='text' is not allowed; allowed: official, pa"):
        RIMEConfig().override({"warm_start.target": "text"})
    with pytest.raises(ValueError, match=r"warm_start.updates must be positive"):
        RIMEConfig().override({"warm_start.updates": 0})


# ----------------------------------------------------------------------------------- PEBBLE's stop
def separable(n: int = 64) -> PreferenceDataset:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2, n, 10, 3)).astype(np.float32)
    labels = (obs[1, :, :, 0].sum(1) > obs[0, :, :, 0].sum(1)).astype(np.float32)
    data = PreferenceDataset(10, 3, 1)
    act = np.zeros((n, 10, 1), np.float32)
    data.add(obs[0], act, obs[1], act, labels, np.arange(n), np.arange(n), np.arange(n))
    return data


def test_pebble_stops_at_the_first_epoch_above_0_97_where_rime_trains_its_minimum():
    data = separable()
    g = torch.Generator().manual_seed(0)
    model = RewardEnsemble(3, 1, hidden_dim=32, generator=g)
    fit = RewardTrainer(model, Discriminator(use_lower=False, use_upper=False), g, learning_rate=3e-3,
                        batch_size=32, max_epochs=200, min_epochs=1, stop_accuracy=0.97)  # fmt: skip
    first = fit.train_session(data)
    assert first.accuracy > 0.97 and first.trajectory[-2].accuracy <= 0.97  # stopped at the first above
    again = RewardTrainer(model, Discriminator(use_lower=False, use_upper=False), g, batch_size=32,
                          max_epochs=10, min_epochs=1, stop_accuracy=0.97).train_session(data)  # fmt: skip
    assert again.epochs == 1  # already above 0.97: PEBBLE's one epoch
    plain = Discriminator(use_lower=False, use_upper=False)
    rime_like = RewardTrainer(model, plain, g, batch_size=32, max_epochs=10, min_epochs=7, stop_accuracy=0.97)
    rime_like = rime_like.train_session(data)
    assert rime_like.epochs == 7  # RIME's minimum, whatever the accuracy


# ------------------------------------------------------------------------ the steps after pre-training
def test_the_step_that_ends_pre_training_takes_the_official_hundred_sac_updates(tmp_path):
    agent = RIME(FAST_ENV, tiny_config("pebble"), seed=0, run_dir=tmp_path / "a").learn()
    # one gradient step a step after the seed steps, and 99 more at the end of pre-training
    assert agent.model._n_updates == (700 - 100) + 99
    single = tiny_config("pebble", pretrain__updates_after_pretraining=1)
    assert RIME(FAST_ENV, single, seed=0, run_dir=tmp_path / "b").learn().model._n_updates == 600


def test_a_run_warm_started_officially_resumes_exactly(tmp_path):
    config = tiny_config(  # a checkpoint inside pre-training (from step 150)
        "rime", run__checkpoint_every=150, run__eval_every=0, pretrain__unsupervised_steps=300,
        run__total_steps=600,
    )
    whole = RIME(FAST_ENV, config, seed=1, run_dir=tmp_path / "whole").learn()
    first = RIME(FAST_ENV, config, seed=1, run_dir=tmp_path / "cut")
    first.learn(total_steps=250)
    resumed = RIME.resume(tmp_path / "cut")
    assert 150 <= resumed.step < 300  # from a checkpoint taken during the warm start
    resumed.learn()
    for a, b in zip(whole.reward_model.parameters(), resumed.reward_model.parameters(), strict=True):
        assert torch.equal(a, b)
    assert np.array_equal(whole.data.labels, resumed.data.labels)


# --------------------------------------------------------------------------------------- the guard
def saturate(model: RewardEnsemble, member: int) -> None:
    """Push ``member``'s output pre-activation far beyond 3 everywhere."""
    with torch.no_grad():
        model.members[member][-2].bias.fill_(50.0)


def test_the_guard_reinitialises_a_saturated_member_with_a_fresh_optimiser_state():
    data = separable()
    g = torch.Generator().manual_seed(0)
    model = RewardEnsemble(3, 1, hidden_dim=32, generator=g)
    saturate(model, 1)
    guarded = RewardTrainer(model, Discriminator(), g, batch_size=32, max_epochs=2, min_epochs=2,
                            reset_dead_members=True)  # fmt: skip
    stats = guarded.train_session(data)
    assert stats.member_resets == 1
    obs = data.pairs[0].reshape(-1, 3)
    act = data.pairs[1].reshape(-1, 1)
    shares = model.saturated_shares(obs, act)
    assert shares[1] < 0.9
    last = model.members[1][-2].weight
    kept = model.members[0][-2].weight
    assert guarded.optimizer.state[last]["step"] < guarded.optimizer.state[kept]["step"]

    g = torch.Generator().manual_seed(0)
    unguarded_model = RewardEnsemble(3, 1, hidden_dim=32, generator=g)
    saturate(unguarded_model, 1)
    plain = RewardTrainer(unguarded_model, Discriminator(), g, batch_size=32, max_epochs=2, min_epochs=2)
    assert plain.train_session(data).member_resets == 0
    assert unguarded_model.saturated_shares(obs, act)[1] == 1.0  # off by default: it stays dead


def test_a_member_is_dead_after_two_epochs_in_a_row_at_ln_2():
    data = separable(8)
    g = torch.Generator().manual_seed(0)
    t = RewardTrainer(RewardEnsemble(3, 1, hidden_dim=8, generator=g), Discriminator(), g,
                      reset_dead_members=True)  # fmt: skip
    ln2 = math.log(2.0)
    at = np.array([ln2, ln2 + 5e-4, ln2 + 2e-3])
    assert t.dead_members(data, at).tolist() == [False, False, False]  # one epoch is not two
    assert t.dead_members(data, at).tolist() == [True, True, False]
    assert t.dead_members(data, np.array([0.3, ln2, ln2])).tolist() == [False, True, False]


def test_the_guard_s_resets_reach_the_session_table(tmp_path):
    config = tiny_config("rime", reward__reset_dead_members=True)
    agent = RIME(FAST_ENV, config, seed=0, run_dir=tmp_path / "run").learn()
    rows = agent.diagnostics()["sessions"]
    assert len(rows) == 3 and all(isinstance(row["member_resets"], float) for row in rows)
    plain = RIME(FAST_ENV, tiny_config("rime"), seed=0, run_dir=tmp_path / "plain").learn()
    assert all(row["member_resets"] is None for row in plain.diagnostics()["sessions"])


# --------------------------------------------------------------------------- the learned reward's API
def test_the_agent_s_learned_reward_is_the_ensemble_mean_of_env_actions(tmp_path):
    agent = RIME(FAST_ENV, tiny_config("pebble"), seed=0, run_dir=tmp_path / "run").learn()
    env = gym.make(FAST_ENV).unwrapped
    obs = np.random.default_rng(0).normal(size=(20, env.observation_space.shape[0])).astype(np.float32)
    low, high = env.action_space.low, env.action_space.high
    act = np.random.default_rng(1).uniform(low, high, (20, 2)).astype(np.float32)
    scaled = agent.model.policy.scale_action(act)
    expected = agent.reward_model(torch.as_tensor(obs), torch.as_tensor(scaled)).mean(dim=0).detach().numpy()
    assert agent.reward(obs, act) == pytest.approx(expected, abs=1e-6)
    assert 0.0 <= agent.reward_saturation(obs, act) <= 1.0
    saturate(agent.reward_model, 0)
    shares = agent.reward_model.saturated_shares(obs, scaled)
    assert shares[0] == 1.0 and agent.reward_saturation(obs, act) == pytest.approx(shares.mean())
