"""The reward ensemble and its training: shapes, seeding, chunking, soft and skipped labels, stopping rule."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from rime_agent.denoise import Discriminator
from rime_agent.preferences import PreferenceDataset
from rime_agent.reward_model import RewardEnsemble
from rime_agent.reward_training import RewardTrainer


def synthetic(n: int, noise: float = 0.0, seed: int = 0, h: int = 10) -> tuple[PreferenceDataset, np.ndarray]:
    """Pairs whose true reward is the first observation coordinate; ``noise`` of the labels flipped."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(2, n, h, 3)).astype(np.float32)
    act = np.zeros((2, n, h, 1), np.float32)
    clean = (obs[1, :, :, 0].sum(1) > obs[0, :, :, 0].sum(1)).astype(np.float32)
    flip = rng.random(n) < noise
    labels = np.where(flip, 1 - clean, clean).astype(np.float32)
    data = PreferenceDataset(h, 3, 1)
    data.add(obs[0], act[0], obs[1], act[1], labels, np.arange(n), np.arange(n), np.arange(n))
    return data, flip


def trainer(discriminator: Discriminator, **kwargs) -> RewardTrainer:
    g = torch.Generator().manual_seed(0)
    model = RewardEnsemble(3, 1, hidden_dim=32, generator=g)
    return RewardTrainer(model, discriminator, g, batch_size=32, **kwargs)


def test_ensemble_shapes_and_member_specific_inputs():
    model = RewardEnsemble(4, 2, ensemble_size=3, hidden_dim=16, generator=torch.Generator().manual_seed(0))
    assert model(torch.zeros(7, 4), torch.zeros(7, 2)).shape == (3, 7)
    assert model.forward_each(torch.zeros(3, 5, 10, 4), torch.zeros(3, 5, 10, 2)).shape == (3, 5, 10)
    out = model(torch.randn(11, 4), torch.randn(11, 2))
    assert (out.abs() < 1).all()  # tanh output


def test_predict_each_is_forward_each_without_gradients_in_any_chunk_size():
    model = RewardEnsemble(4, 2, ensemble_size=3, hidden_dim=16, generator=torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(1)
    obs, act = torch.randn(3, 5, 10, 4, generator=g), torch.randn(3, 5, 10, 2, generator=g)
    expected = model.forward_each(obs, act)
    for chunk in (7, 50, 4096):  # a chunk that splits segments, one per member's rows, one above them
        got = model.predict_each(obs, act, chunk=chunk)
        assert got.shape == (3, 5, 10) and not got.requires_grad
        torch.testing.assert_close(got, expected.detach())


def test_initialisation_comes_from_the_generator():
    a = RewardEnsemble(4, 2, generator=torch.Generator().manual_seed(3))
    torch.manual_seed(0)
    b = RewardEnsemble(4, 2, generator=torch.Generator().manual_seed(3))
    assert all(torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters(), strict=True))
    assert not torch.equal(a.members[0][0].weight, a.members[1][0].weight)  # members differ


def test_predict_rewards_does_not_depend_on_the_chunk():
    model = RewardEnsemble(4, 2, hidden_dim=16, generator=torch.Generator().manual_seed(0))
    obs, act = np.random.default_rng(0).normal(size=(2, 100, 4)).astype(np.float32)[:, :, :4]
    act = act[:, :2]
    whole = model.predict_rewards(obs, act, chunk=1000)
    np.testing.assert_allclose(model.predict_rewards(obs, act, chunk=7), whole, rtol=1e-6)
    expected = model(torch.from_numpy(obs), torch.from_numpy(act)).mean(0).detach().numpy()
    np.testing.assert_allclose(whole, expected, rtol=1e-6)


def test_pair_logits_are_the_preference_logits_in_any_chunk_size():
    model = RewardEnsemble(3, 1, hidden_dim=16, generator=torch.Generator().manual_seed(0))
    data, _ = synthetic(70)
    expected = model.preference_logits(*(torch.from_numpy(a) for a in data.pairs)).detach()
    for chunk in (1, 32, 1000):  # chunks that divide 70, do not, and exceed it
        torch.testing.assert_close(model.pair_logits(data.pairs, chunk=chunk), expected, rtol=1e-6, atol=1e-6)


def test_pebble_training_learns_a_clean_problem():
    data, _ = synthetic(256)
    t = trainer(Discriminator(use_lower=False, use_upper=False), max_epochs=30, min_epochs=1)
    stats = t.train_session(data)
    assert stats.accuracy > 0.9 and stats.used.all() and not stats.flipped.any()
    assert t.epochs == stats.epochs


@pytest.mark.parametrize("semantics", ["official", "paper"])
def test_rime_discriminator_keeps_mostly_clean_samples(semantics):
    data, flip = synthetic(400, noise=0.3, seed=1)
    t = trainer(Discriminator(semantics=semantics), max_epochs=40, min_epochs=40)
    stats = t.train_session(data)
    trusted = stats.used & ~stats.flipped
    assert (~flip[trusted]).mean() > (~flip).mean() + 0.1  # trusted set is cleaner than the data
    if stats.flipped.any():
        assert flip[stats.flipped].mean() > 0.5  # flips mostly undo mistakes


def test_a_session_without_labels_trains_nothing_and_leaves_the_schedules_where_they_are():
    data, _ = synthetic(0)
    t = trainer(Discriminator(), max_epochs=10, min_epochs=5, adt=True)
    stats = t.train_session(data)
    assert (stats.epochs, t.epochs) == (0, 0)  # beta_t and ADT's drop rate count trained epochs only
    data, _ = synthetic(64)
    assert t.train_session(data).epochs >= 5 and t.epochs >= 5


def test_skipped_labels_are_never_stored():
    data = PreferenceDataset(2, 1, 1)
    seg = np.zeros((3, 2, 1), np.float32)
    labels, ids = np.array([np.nan, 1.0, np.nan], np.float32), np.arange(3)
    added = data.add(seg, seg, seg, seg, labels, ids, ids, ids)
    assert added == 1 and data.query_ids.tolist() == [1]


def test_equal_labels_train_with_soft_targets_and_are_never_flipped():
    data, _ = synthetic(64)
    labels = data.labels
    labels[:16] = 0.5
    t = trainer(Discriminator(tau_upper=1e-3), max_epochs=3, min_epochs=3)  # flip nearly everything
    stats = t.train_session(data)
    assert not stats.flipped[:16].any()
    assert np.isfinite(stats.loss)


def test_a_session_of_equal_labels_only_has_no_accuracy_and_never_stops_early():
    data, _ = synthetic(64)
    data.labels[:] = 0.5
    off = Discriminator(use_lower=False, use_upper=False)
    t = trainer(off, stop_accuracy=0.0, min_epochs=2, max_epochs=6)
    stats = t.train_session(data)
    assert np.isnan(stats.accuracy)
    assert stats.epochs == 6


@pytest.mark.parametrize("loss", ["mae", "tce", "label_smoothing"])
def test_robust_losses_train(loss):
    data, _ = synthetic(128)
    stats = trainer(Discriminator(use_lower=False, use_upper=False), loss=loss, max_epochs=20,
                    min_epochs=20).train_session(data)  # fmt: skip
    assert stats.accuracy > 0.75


def test_adt_drops_the_scheduled_fraction():
    data, _ = synthetic(100)
    off = Discriminator(use_lower=False, use_upper=False)
    t = trainer(off, adt=True, adt_drop_rate=0.1, adt_drop_max=0.3, max_epochs=5, min_epochs=5)
    stats = t.train_session(data)
    assert stats.drop == pytest.approx(0.3)
    assert 0.6 <= stats.used.mean() <= 0.75


def test_stopping_rule_respects_min_and_max_epochs():
    data, _ = synthetic(64)
    t = trainer(
        Discriminator(use_lower=False, use_upper=False), stop_accuracy=0.0, min_epochs=4, max_epochs=10
    )
    assert t.train_session(data).epochs == 4
    t = trainer(
        Discriminator(use_lower=False, use_upper=False), stop_accuracy=1.0, min_epochs=1, max_epochs=3
    )
    assert t.train_session(data).epochs == 3


def test_learning_rate_warms_up_linearly_from_zero_once_per_epoch_over_the_run():
    data, _ = synthetic(64)
    t = trainer(Discriminator(), learning_rate=1e-3, warmup_epochs=4, max_epochs=3, min_epochs=3)
    before = [p.detach().clone() for p in t.model.parameters()]
    first = t.train_session(data)
    rates = [e.learning_rate for e in first.trajectory]
    assert rates == pytest.approx([0.0, 2.5e-4, 5e-4])  # transformers' constant schedule with warm-up
    second = t.train_session(data)
    assert [e.learning_rate for e in second.trajectory] == pytest.approx([7.5e-4, 1e-3, 1e-3])
    assert [e.epoch for e in first.trajectory + second.trajectory] == list(range(6))
    assert t.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)  # stepped after the last epoch
    zero = trainer(Discriminator(), learning_rate=1e-3, warmup_epochs=4, max_epochs=1, min_epochs=1)
    zero.train_session(data)  # one epoch at lr 0 moves nothing
    assert all(torch.equal(a, b) for a, b in zip(before, zero.model.parameters(), strict=True))


def test_warm_start_runs_at_the_full_rate_before_the_first_session():
    t = trainer(Discriminator(), learning_rate=1e-3, warmup_epochs=50)
    t.warm_start_step(torch.randn(8, 3), torch.zeros(8, 1), torch.zeros(8))
    assert t.optimizer.param_groups[0]["lr"] == 1e-3


def test_a_resumed_trainer_continues_the_warm_up_and_the_statistics_exactly():
    data, _ = synthetic(64, noise=0.2)
    whole = trainer(Discriminator(), warmup_epochs=5, max_epochs=3, min_epochs=3)
    cut = trainer(Discriminator(), warmup_epochs=5, max_epochs=3, min_epochs=3)
    for t in (whole, cut):
        t.train_session(data)
    resumed = trainer(Discriminator(), warmup_epochs=5, max_epochs=3, min_epochs=3)
    resumed.load_state_dict(copy.deepcopy(cut.state_dict()))
    a, b = whole.train_session(data), resumed.train_session(data)
    assert a.trajectory == b.trajectory  # lr, tau_lower, rho, uncertainty, decisions and losses
    assert resumed.sessions == whole.sessions == 2


def test_a_fixed_budget_trains_its_minibatches_without_early_stop():
    data, _ = synthetic(100)  # batch 32: 4 minibatches a pass
    t = trainer(Discriminator(use_lower=False, use_upper=False), budget_epochs=10, stop_accuracy=0.0,
                max_epochs=2, min_epochs=1)  # fmt: skip
    stats = t.train_session(data)
    # ceil(10 * 100 / 32) = 32 minibatches: 8 full passes, whatever max_epochs and the accuracy say
    assert sum(e.batches for e in stats.trajectory) == 32 and stats.epochs == 8
    data, _ = synthetic(70)  # 3 minibatches a pass; ceil(10 * 70 / 32) = 22: 7 passes and one of 1
    stats = trainer(Discriminator(use_lower=False, use_upper=False), budget_epochs=10).train_session(data)
    assert [e.batches for e in stats.trajectory] == [3] * 7 + [1]


def test_first_session_flips_can_be_turned_off():
    data, _ = synthetic(64)
    data.labels[:] = 1.0 - data.labels  # every label wrong: a trained model flips many of them
    flips = trainer(Discriminator(tau_upper=0.5), max_epochs=5, min_epochs=5)
    assert any(e.flipped for e in flips.train_session(data).trajectory)
    t = trainer(Discriminator(tau_upper=0.5), max_epochs=5, min_epochs=5, first_session_flips=False)
    assert not any(e.flipped for e in t.train_session(data).trajectory)
    assert t.sessions == 1 and any(e.flipped for e in t.train_session(data).trajectory)


def test_warm_start_regresses_the_target():
    g = torch.Generator().manual_seed(0)
    t = RewardTrainer(
        RewardEnsemble(3, 1, hidden_dim=32, generator=g), Discriminator(), g, learning_rate=1e-2
    )
    obs, act = torch.randn(256, 3), torch.zeros(256, 1)
    target = torch.tanh(obs[:, 0]) * 0.8
    first = t.warm_start_step(obs, act, target)
    for _ in range(200):
        last = t.warm_start_step(obs, act, target)
    assert last < 0.1 * first


def test_trainer_state_round_trip():
    data, _ = synthetic(64)
    a = trainer(Discriminator(), max_epochs=2, min_epochs=2)
    a.train_session(data)
    b = trainer(Discriminator(), max_epochs=2, min_epochs=2)
    b.load_state_dict(copy.deepcopy(a.state_dict()))  # as if through a file: no shared tensors
    assert b.epochs == a.epochs and b.discriminator.rho == a.discriminator.rho and b.sessions == 1
    sa, sb = a.train_session(data), b.train_session(data)
    assert sa.loss == pytest.approx(sb.loss)


def test_reset_critic_reinitialises_from_the_generator():
    from gymnasium import spaces

    from rime_agent.sac import make_sac, reset_critic

    box = spaces.Box(-1, 1, (3,), np.float32)
    model = make_sac(box, box, net_arch=(16,), learning_rate=1e-3, batch_size=4, buffer_size=10,
                     learning_starts=0, seed=0, buffer_seed=0)  # fmt: skip
    with torch.no_grad():
        for p in model.critic.parameters():
            p.add_(1.0)
    reset_critic(model, torch.Generator().manual_seed(5))
    first = [p.clone() for p in model.critic.parameters()]
    reset_critic(model, torch.Generator().manual_seed(5))
    assert all(torch.equal(a, b) for a, b in zip(first, model.critic.parameters(), strict=True))
    assert all(
        torch.equal(a, b)
        for a, b in zip(model.critic.parameters(), model.critic_target.parameters(), strict=True)
    )
    assert model.critic.optimizer.state == {} or not model.critic.optimizer.state
    assert all(p.abs().max() < 1.0 for p in model.critic.parameters())


def test_build_reward_learner_hands_the_config_to_the_trainer_and_discriminator():
    import gymnasium as gym

    from rime_agent import RIMEConfig
    from rime_agent.presets import resolve
    from rime_agent.reward_training import build_reward_learner

    env = gym.make("PbRL/Walker-walk-mistake0.3-v0").unwrapped
    # the cpu preset cuts SURF's official 1000; SURF trains as PEBBLE does, with no warm-up
    for algo, budget, warmup, least in (("rime", 0, 50, 17), ("surf", 50, 0, 1)):
        config = RIMEConfig.preset("cpu", algo).override({"denoise.first_session_flips": False})
        config = resolve(config, env.task, env.protocol, env.feedback_left)
        _, t = build_reward_learner(config, 3, 1, torch.Generator().manual_seed(0))
        assert (t.warmup_epochs, t.budget_epochs, t.min_epochs, t.max_epochs) == (warmup, budget, least, 50)
        assert t.first_session_flips is False
        d = t.discriminator
        assert (d.semantics, d.rho_ema, d.uncertainty_cap) == ("official", 0.9, 3.0)
        assert d.stats.rate == pytest.approx(0.1)
    paper = resolve(RIMEConfig.preset("cpu").override({"denoise.semantics": "paper"}), env.task, env.protocol,
                    env.feedback_left)  # fmt: skip
    _, t = build_reward_learner(paper, 3, 1, torch.Generator().manual_seed(0))
    assert (t.discriminator.semantics, t.discriminator.rho_ema, t.discriminator.rho) == ("paper", 0.0, None)


@pytest.mark.parametrize("chunk", [1, 7, 20])
def test_a_minibatch_taken_in_chunks_trains_what_one_pass_trains(chunk):
    # 70 pairs, batch 32: minibatches of 32, 32 and 6, cut into chunks that do not divide them
    data, _ = synthetic(70, noise=0.2)
    whole = trainer(Discriminator(), max_epochs=4, min_epochs=4, chunk_pairs=0)
    chunked = trainer(Discriminator(), max_epochs=4, min_epochs=4, chunk_pairs=chunk)
    passes = {"whole": 0, "chunked": 0}
    for name, t in (("whole", whole), ("chunked", chunked)):
        def count(*_, name=name):
            passes[name] += 1
        t.model.members[0][0].register_forward_hook(count)
    for _ in range(2):
        a, b = whole.train_session(data), chunked.train_session(data)
        assert [e.trusted for e in a.trajectory] == [e.trusted for e in b.trajectory]
        assert [e.flipped for e in a.trajectory] == [e.flipped for e in b.trajectory]
        assert [e.accuracy for e in a.trajectory] == [e.accuracy for e in b.trajectory]
        np.testing.assert_allclose([e.loss for e in a.trajectory], [e.loss for e in b.trajectory], rtol=1e-5)
        assert (a.used == b.used).all() and (a.flipped == b.flipped).all()
    for p, q in zip(whole.model.parameters(), chunked.model.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)
    # member 0 in each of the 8 epochs, 2 sides each: the judging pass over all 70 pairs (one chunk of up to
    # 512 without chunking), then each training pass
    chunks = -(-70 // chunk) + sum(-(-width // chunk) for width in (32, 32, 6))
    assert passes == {"whole": 8 * 2 * (1 + 3), "chunked": 8 * 2 * chunks}


def test_a_negative_chunk_is_refused():
    with pytest.raises(ValueError, match=r"chunk_pairs must be >= 0 .*got -1"):
        trainer(Discriminator(), chunk_pairs=-1)
