"""SURF, RUNE and MRN: each new part on constructed data, then inside the agent."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from gymnasium import spaces
from rime_helpers import FAST_ENV, tiny_config

from rime_agent import RIME, RIMEConfig
from rime_agent.baselines import mrn
from rime_agent.baselines.rune import bonus_weight
from rime_agent.baselines.surf import SURF, UnlabelledPairs, crop_masks, pseudo_labels
from rime_agent.buffer import PbRLReplayBuffer
from rime_agent.config import SURFConfig
from rime_agent.denoise import Discriminator
from rime_agent.preferences import PreferenceDataset
from rime_agent.presets import resolve
from rime_agent.reward_model import RewardEnsemble
from rime_agent.reward_training import RewardTrainer
from rime_agent.sac import make_sac


def _buffer(n: int, capacity: int, dim: int = 2) -> PbRLReplayBuffer:
    """A buffer whose i-th added transition has observation ``[i, i]`` and action ``[-i, -i]``."""
    box = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    buf = PbRLReplayBuffer(capacity, box, box, device="cpu", seed=0)
    for i in range(n):
        obs = np.full(dim, i, np.float32)
        buf.add_step(obs, obs + 1, -obs, done=False, timeout=False, step_id=i, episode=0)
    return buf


# --------------------------------------------------------------------------------------------- SURF
def test_crops_keep_one_length_per_pair_in_range_at_independent_offsets():
    m0, m1 = crop_masks((3, 2000), 60, 45, 55, torch.Generator().manual_seed(0))
    assert m0.shape == m1.shape == (3, 2000, 60)
    kept0, kept1 = m0.sum(-1), m1.sum(-1)
    assert torch.equal(kept0, kept1)
    assert int(kept0.min()) == 45 and int(kept0.max()) == 55
    assert set(kept0.unique().tolist()) == set(range(45, 56))
    for mask in (m0, m1):  # one contiguous run of ones
        assert torch.equal(mask.diff(dim=-1).abs().sum(-1) <= 2, torch.ones_like(kept0, dtype=torch.bool))
    first0, first1 = m0.argmax(-1), m1.argmax(-1)
    assert (first0 != first1).float().mean() > 0.8
    assert int(first0.max()) == 60 - 45 and int(first0.min()) == 0


@pytest.mark.parametrize("bounds", [(0, 10), (12, 11), (5, 61)])
def test_bad_crop_lengths_are_refused(bounds):
    with pytest.raises(ValueError, match="crop lengths"):
        crop_masks((2,), 60, *bounds, torch.Generator())


def test_pseudo_labels_keep_exactly_the_pairs_above_the_threshold():
    p = torch.tensor([0.5, 0.985, 0.9899, 0.9901, 0.999, 0.0099, 0.0101, 0.3])
    labels, mask = pseudo_labels(torch.logit(p.double()).float(), threshold=0.99)
    assert mask.tolist() == [False, False, False, True, True, True, False, False]
    assert labels.tolist() == [0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]


def test_unlabelled_pairs_are_named_by_position_read_from_the_buffer_and_pruned_when_overwritten():
    buf = _buffer(30, capacity=40)
    pool = UnlabelledPairs(buf, length=6)
    rows, _, _ = buf.chronological()
    pool.add(np.array([0, 10]), np.array([20, 3]))
    obs0, act0, obs1, act1 = pool.sample((50,), torch.Generator().manual_seed(0))
    assert obs0.shape == (50, 6, 2)
    for o0, a0, o1 in zip(obs0, act0, obs1, strict=True):
        start = int(o0[0, 0])
        assert start in (0, 10) and o1[0, 0] == {0: 20, 10: 3}[start]
        assert np.array_equal(o0[:, 0], np.arange(start, start + 6)) and np.array_equal(a0, -o0)
    for i in range(30, 52):  # the buffer wraps: transitions 0..11 are overwritten
        buf.add_step(np.full(2, i, np.float32), np.zeros(2, np.float32), np.zeros(2, np.float32), False,
                     False, i, 0)  # fmt: skip
    pool.prune()
    assert len(pool) == 0  # transitions 0..11 are gone: pair (0, 20) lost 0..5, pair (10, 3) lost 3..8
    pool.add(np.array([0]), np.array([5]))  # positions in the wrapped buffer: transitions 12 and 17
    obs0, _, obs1, _ = pool.sample((4,), torch.Generator())
    assert obs0[0, 0, 0] == 12 and obs1[0, 0, 0] == 17 and obs0[0, -1, 0] == 17


def _surf(threshold: float, margin: int = 2, length: int = 10) -> tuple[SURF, RewardEnsemble]:
    buf = _buffer(200, capacity=200)
    pool = UnlabelledPairs(buf, length=length)
    rng = np.random.default_rng(0)
    pool.add(rng.integers(0, 190, 64), rng.integers(0, 190, 64))
    config = SURFConfig(enabled=True, threshold=threshold, margin=margin, crop_range=2, mu=2)
    model = RewardEnsemble(2, 2, ensemble_size=3, hidden_dim=16, generator=torch.Generator().manual_seed(1))
    return SURF(config, pool), model


def test_the_pseudo_label_loss_counts_only_confident_pairs_and_averages_over_the_whole_batch():
    none, model = _surf(threshold=1.0)
    assert torch.equal(none.unlabelled_loss(model, 16, torch.Generator().manual_seed(0)), torch.zeros(3))
    assert none.confident == 0.0
    every, _ = _surf(threshold=0.0)
    loss = every.unlabelled_loss(model, 16, torch.Generator().manual_seed(0))
    assert loss.shape == (3,) and bool((loss > 0).all()) and every.confident == 1.0
    loss.sum().backward()  # the gradient reaches every member
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters() if p.dim() == 2)

    # by hand, for one member: mean over all 2 * 16 pairs of mask * CE(cropped logits, pseudo-label)
    half, _ = _surf(threshold=0.75)
    gen = torch.Generator().manual_seed(3)
    state = gen.get_state()
    got = half.unlabelled_loss(model, 16, gen)
    gen.set_state(state)
    obs0, act0, obs1, act1 = (torch.from_numpy(a) for a in half.pool.sample((3, 32), gen))
    m0, m1 = half.crop((3, 32), gen)
    with torch.no_grad():
        r0, r1 = model.forward_each(obs0, act0), model.forward_each(obs1, act1)
        p = torch.sigmoid(r1[..., 2:-2].sum(-1) - r0[..., 2:-2].sum(-1))
        logits = (r1 * m1).sum(-1) - (r0 * m0).sum(-1)
    keep, label = torch.maximum(p, 1 - p) >= 0.75, (p > 0.5).float()
    assert 0 < keep.float().mean() < 1
    ce = -(label * torch.log(torch.sigmoid(logits)) + (1 - label) * torch.log(torch.sigmoid(-logits)))
    torch.testing.assert_close(got.detach(), (ce * keep).sum(dim=1) / 32)


def test_surf_returns_sum_the_kept_steps_with_gradients_and_the_centre_without():
    surf, model = _surf(threshold=0.9)  # 10-step stored segments, margin 2: the queried centre is 2..8
    g = torch.Generator().manual_seed(5)
    obs, act = torch.randn(3, 6, 10, 2, generator=g), torch.randn(3, 6, 10, 2, generator=g)
    crop = surf.crop((3, 6), g)[0]
    crop[1, 0] = 0.0  # a pair with no kept step returns 0 and costs nothing
    cropped, centre = surf.returns(model, obs, act, crop, centre=True)
    rewards = model.forward_each(obs, act)
    torch.testing.assert_close(cropped, (rewards * crop).sum(-1))
    assert cropped[1, 0] == 0.0
    assert centre is not None and not centre.requires_grad
    torch.testing.assert_close(centre, rewards[..., 2:8].sum(-1).detach())
    assert surf.returns(model, obs, act, crop, centre=False)[1] is None
    # the gradient is the masked sum's: steps outside the crop contribute nothing
    weights = torch.randn(3, 6, generator=g)
    ours = torch.autograd.grad((cropped * weights).sum(), list(model.parameters()))
    masked = torch.autograd.grad(((rewards * crop).sum(-1) * weights).sum(), list(model.parameters()))
    for a, b in zip(ours, masked, strict=True):
        torch.testing.assert_close(a, b)


def test_surf_training_scores_the_queried_centre_and_draws_mu_times_the_reward_batch():
    surf, model = _surf(threshold=0.9)  # 10-step stored segments, margin 2: the queried centre is 2..8
    rng = np.random.default_rng(4)
    obs = rng.normal(size=(2, 20, 10, 2)).astype(np.float32)
    act = rng.normal(size=(2, 20, 10, 2)).astype(np.float32)
    with torch.no_grad():  # every label is the model's own preference on the centre
        centre = [
            model(torch.from_numpy(o[:, 2:8]), torch.from_numpy(a[:, 2:8])).sum(-1)
            for o, a in zip(obs, act, strict=True)
        ]
    labels = (centre[1] > centre[0]).numpy().astype(np.float32)  # (members, 20)
    assert (labels == labels[0]).all(axis=0).mean() < 1  # members disagree on some pairs
    data = PreferenceDataset(10, 2, 2)
    data.add(obs[0], act[0], obs[1], act[1], labels[0], np.arange(20), np.arange(20), np.arange(20))
    shapes = []
    sample = surf.pool.sample
    surf.pool.sample = lambda shape, generator: shapes.append(shape) or sample(shape, generator)
    off = Discriminator(use_lower=False, use_upper=False)
    trainer = RewardTrainer(model, off, torch.Generator().manual_seed(0), learning_rate=0.0, batch_size=16,
                            max_epochs=1, min_epochs=1, surf=surf)  # fmt: skip
    stats = trainer.train_session(data)
    # Each member is scored by its own centre returns against the labels (member 0's preferences).
    expected = float(np.mean([(labels[e] == labels[0]).mean() for e in range(3)]))
    assert stats.accuracy == pytest.approx(expected)  # the crops (4 to 8 steps anywhere in 10) would lower it
    assert shapes == [(3, 32), (3, 32)]  # mu x 16 unlabelled pairs for the full minibatch and the last 4


def test_surf_config_and_crop_range_are_checked():
    with pytest.raises(ValueError, match="surf.crop_range=6 exceeds surf.margin=5"):
        SURFConfig(crop_range=6)
    with pytest.raises(ValueError, match=r"surf.threshold must be in \[0, 1\], got 1.5"):
        SURFConfig(threshold=1.5)
    with pytest.raises(ValueError, match="surf.crop_range=5 must be below the segment length 4"):
        SURF(SURFConfig(threshold=0.9, margin=5, crop_range=5), UnlabelledPairs(_buffer(1, 10), 14))


def test_surf_stores_the_queried_segment_with_its_margin_and_draws_unlabelled_pairs(tmp_path):
    agent = RIME(FAST_ENV, tiny_config("surf"), seed=0, run_dir=tmp_path).learn()
    margin, length = agent.window
    assert (margin, length) == (5, agent.pbrl.segment_length + 10)
    obs0 = agent.data.pairs[0]
    assert obs0.shape[1] == length
    rows, step_ids, _ = agent.buffer.chronological()
    where = {int(s): int(r) for r, s in zip(rows, step_ids, strict=True)}
    for i, start in enumerate(agent.data.column("starts0")):  # the teacher's segment is the centre
        np.testing.assert_array_equal(obs0[i, margin], agent.buffer.observations[where[int(start)], 0])
        np.testing.assert_array_equal(obs0[i, 0], agent.buffer.observations[where[int(start) - margin], 0])
    assert len(agent.surf.pool) > 0.5 * agent.feedback_asked * agent.config.surf.unlabelled_ratio
    assert 0.0 <= agent.surf.confident <= 1.0
    # the official fixed budget (the smoke preset's 3 passes): ceil(3 * labels / 128) minibatches a session
    budget, batch = agent.config.surf.budget_epochs, agent.config.reward.batch_size
    trained = {}
    for row in agent.run.epochs.rows():
        trained[row["session"]] = trained.get(row["session"], 0) + int(row["batches"])
    expected = {r["session"]: math.ceil(budget * int(r["labels"]) / batch) for r in agent.run.sessions.rows()}
    assert budget == 3 and trained == expected and len(expected) == 3


# --------------------------------------------------------------------------------------------- RUNE
def test_the_bonus_weight_decays_geometrically_from_beta_zero():
    assert bonus_weight(0, 0.05, 1e-3) == 0.05
    ratios = [bonus_weight(t + 1, 0.05, 1e-3) / bonus_weight(t, 0.05, 1e-3) for t in (0, 10, 5000)]
    np.testing.assert_allclose(ratios, 0.999)
    assert bonus_weight(10_000, 0.05, 1e-3) == pytest.approx(0.05 * math.exp(10_000 * math.log(0.999)))
    assert bonus_weight(123, 0.05, 0.0) == 0.05
    with pytest.raises(ValueError, match="step must be non-negative, got -1"):
        bonus_weight(-1, 0.05, 1e-3)


def test_the_buffer_adds_the_weighted_bonus_to_sampled_rewards():
    buf = _buffer(20, capacity=20)
    buf.labeller = lambda obs, act: (obs[:, 0].copy(), np.full(len(obs), 2.0, np.float32))
    buf.relabel()
    plain = buf.sample(8)
    assert torch.equal(plain.rewards.squeeze(1), plain.observations[:, 0])
    buf.bonus_weight = 0.25
    boosted = buf.sample(8)
    torch.testing.assert_close(boosted.rewards.squeeze(1), boosted.observations[:, 0] + 0.5)


def test_ensemble_std_is_the_population_std_over_members():
    model = RewardEnsemble(3, 1, generator=torch.Generator().manual_seed(0))
    obs, act = (
        np.random.default_rng(0).normal(size=(2, 7, 3)).astype(np.float32)[0],
        np.ones((7, 1), np.float32),
    )
    mean, std = model.predict_mean_std(obs, act, chunk=3)
    each = model(torch.from_numpy(obs), torch.from_numpy(act)).detach().numpy()
    np.testing.assert_allclose(mean, each.mean(0), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(std, each.std(0), rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(model.predict_rewards(obs, act, chunk=3), mean)


def test_rune_trains_on_r_hat_plus_the_decayed_std(tmp_path):
    agent = RIME(FAST_ENV, tiny_config("rune", rune__decay=1e-3), seed=0, run_dir=tmp_path).learn()
    assert agent.buffer.bonus_weight == pytest.approx(0.05 * 0.999**700)
    held = agent.buffer.labelled
    _, std = agent.reward_model.predict_mean_std(
        agent.buffer.observations[:held, 0], agent.buffer.actions[:held, 0]
    )
    np.testing.assert_allclose(agent.buffer.bonus[:held], std, rtol=1e-5, atol=1e-7)
    assert std.mean() > 0
    pebble = RIME(FAST_ENV, tiny_config("pebble"), seed=0, run_dir=tmp_path / "p").learn()
    assert pebble.buffer.bonus_weight == 0.0


# ---------------------------------------------------------------------------------------------- MRN
def _mrn_setup(seed: int = 0):
    rng = np.random.default_rng(seed)
    box = spaces.Box(-1, 1, (3,), np.float32)
    sac = make_sac(box, box, net_arch=(32, 32), learning_rate=0.1, batch_size=64, buffer_size=200,
                   learning_starts=0, seed=seed, buffer_seed=seed)  # fmt: skip
    for i in range(200):
        o, a = rng.uniform(-1, 1, (2, 3)).astype(np.float32)
        sac.replay_buffer.add_step(o, rng.uniform(-1, 1, 3).astype(np.float32), a, False, False, i, i // 50)
    reward = RewardEnsemble(3, 3, hidden_dim=32, generator=torch.Generator().manual_seed(seed))
    first = tuple(torch.as_tensor(rng.uniform(-1, 1, (32, 3)), dtype=torch.float32) for _ in range(4))
    labels = torch.as_tensor(rng.integers(0, 2, 32), dtype=torch.float32)
    return sac, reward, sac.replay_buffer.sample(64), first, labels


def _outer(sac, reward, batch, first, labels) -> float:
    with torch.random.fork_rng():  # SB3's actor samples next actions from torch's global generator
        torch.manual_seed(0)
        return float(mrn.outer_loss(sac, mrn.inner_critic(sac, reward, batch), first, labels).detach())


def test_the_bilevel_step_moves_the_reward_parameters_downhill_on_the_outer_loss():
    sac, reward, batch, first, labels = _mrn_setup()
    critic_before = [p.detach().clone() for p in sac.critic.parameters()]
    before = _outer(sac, reward, batch, first, labels)
    with torch.random.fork_rng():
        torch.manual_seed(0)
        params = mrn.inner_critic(sac, reward, batch)
    gradient = torch.autograd.grad(mrn.outer_loss(sac, params, first, labels), list(reward.parameters()))
    assert sum(float(g.abs().sum()) for g in gradient) > 0  # the outer loss depends on psi via theta'
    start = [p.detach().clone() for p in reward.parameters()]
    squared_norm = sum(float(g.pow(2).sum()) for g in gradient)
    lr = 1e-3 * before / squared_norm  # a step whose first-order decrease is 0.1% of the loss
    optimizer = torch.optim.SGD(reward.parameters(), lr=lr)
    with torch.random.fork_rng():
        torch.manual_seed(0)
        returned = mrn.bilevel_update(sac, reward, optimizer, batch, first, labels, weight=1.0)
    assert returned == pytest.approx(before, rel=1e-5)
    step = [p.detach() - s for p, s in zip(reward.parameters(), start, strict=True)]
    for d, g in zip(step, gradient, strict=True):
        torch.testing.assert_close(d, -lr * g, rtol=1e-3, atol=1e-7)
    decrease = before - _outer(sac, reward, batch, first, labels)
    assert 0.5 < decrease / (lr * squared_norm) < 1.5
    for p, q in zip(sac.critic.parameters(), critic_before, strict=True):  # the critic is not changed
        assert torch.equal(p, q) and p.grad is None


def test_the_inner_step_is_sgd_on_the_official_summed_td_loss():
    sac, reward, batch, _, _ = _mrn_setup(1)
    with torch.random.fork_rng():
        torch.manual_seed(0)
        new = mrn.inner_critic(sac, reward, batch)
    with torch.no_grad(), torch.random.fork_rng():
        torch.manual_seed(0)
        next_a, logp = sac.actor.action_log_prob(batch.next_observations)
        next_q = torch.cat(sac.critic_target(batch.next_observations, next_a), dim=1).min(1, keepdim=True)[0]
        target = reward(batch.observations, batch.actions).mean(0, keepdim=True).T + (
            1 - batch.dones
        ) * sac.gamma * (next_q - sac.log_ent_coef.exp() * logp.reshape(-1, 1))
    heads = sac.critic(batch.observations, batch.actions)
    loss = sum(torch.nn.functional.mse_loss(q, target) for q in heads)  # train_MRN.py: no 0.5 (SB3 has it)
    grads = torch.autograd.grad(loss, list(sac.critic.parameters()))
    for (name, p), g in zip(sac.critic.named_parameters(), grads, strict=True):
        torch.testing.assert_close(new[name].detach(), p.detach() - 0.1 * g, rtol=1e-4, atol=1e-6)


def test_mrn_runs_the_bilevel_update_every_n_steps_while_feedback_lasts(tmp_path):
    cfg = tiny_config("mrn", mrn__every=50)
    agent = RIME(FAST_ENV, cfg, seed=0, run_dir=tmp_path).learn()
    # labels exist from the session at step 300; the last session is at 500, so updates at 350..500
    assert agent.timers.totals["mrn"] > 0
    losses = [r["train/mrn_outer_loss"] for r in agent.run.metrics.rows() if r["train/mrn_outer_loss"]]
    assert losses and all(float(v) > 0 for v in losses)
    pebble = RIME(FAST_ENV, tiny_config("pebble"), seed=0, run_dir=tmp_path / "p").learn()
    assert "mrn" not in pebble.timers.totals


@pytest.mark.parametrize("algo", ["mrn", "mrn+rime"])
def test_the_outer_loss_takes_the_newest_labels_and_with_rime_the_discriminators(algo, tmp_path, monkeypatch):
    agent = RIME(FAST_ENV, tiny_config(algo, mrn__outer_batch=8), seed=0, run_dir=tmp_path).learn()
    n = len(agent.data)
    used, flipped = np.ones(n, bool), np.zeros(n, bool)
    used[n - 3], flipped[n - 1], flipped[n - 2] = False, True, True
    agent.last_training = (used, flipped)
    seen = {}

    def capture(sac, reward, optimizer, batch, first, labels, weight):
        seen.update(first=first, labels=labels, weight=weight)
        return 1.0

    monkeypatch.setattr(mrn, "bilevel_update", capture)
    assert agent._bilevel_update() == 1.0
    labels = agent.data.labels
    if algo == "mrn":  # the 8 newest labels as given
        expected, rows = labels[n - 8 :], np.arange(n - 8, n)
    else:  # without the untrusted one, the flipped ones flipped
        rows = np.array([n - 8, n - 7, n - 6, n - 5, n - 4, n - 2, n - 1])
        expected = np.concatenate([labels[n - 8 : n - 3], 1 - labels[n - 2 :]])
    np.testing.assert_array_equal(seen["labels"].numpy(), expected)
    np.testing.assert_array_equal(seen["first"][0].numpy(), agent.data.pairs[0][rows, 0])
    np.testing.assert_array_equal(seen["first"][3].numpy(), agent.data.pairs[3][rows, 0])
    assert seen["weight"] == 0.1


# -------------------------------------------------------------------------------------- the tables
def test_the_papers_per_task_hyperparameters_are_resolved():
    import gymnasium as gym

    def resolved(env_id: str, algo: str) -> RIMEConfig:
        pbrl = gym.make(env_id).unwrapped
        return resolve(RIMEConfig.preset("cpu", algo), pbrl.task, pbrl.protocol, pbrl.feedback_left)

    walker, cheetah = (
        resolved("PbRL/Walker-walk-mistake0.3-v0", "surf"),
        resolved("PbRL/Cheetah-run-oracle-v0", "rune"),
    )
    hammer = resolved("PbRL/Hammer-mistake0.3-v0", "mrn")
    assert walker.surf.enabled and not walker.warm_start.enabled and not walker.denoise.lower_bound
    assert (walker.surf.threshold, walker.rune.decay, walker.mrn.every) == (0.99, 1e-3, 1000)
    assert (cheetah.surf.threshold, cheetah.rune.decay, cheetah.mrn.every) == (0.999, 1e-4, 5000)
    assert (hammer.surf.threshold, hammer.rune.decay, hammer.mrn.every, hammer.surf.unlabelled_ratio) == (
        0.99, 1e-5, 5000, 10,
    )  # fmt: skip
    assert walker.surf.unlabelled_ratio == 100 and (walker.surf.mu, walker.surf.loss_weight) == (4, 1.0)
    assert (walker.surf.budget_epochs, hammer.surf.budget_epochs) == (50, 50)  # cpu preset; paper: 1000, 20
    combined = RIMEConfig.preset("cpu", "rune+rime")
    assert combined.rune.enabled and combined.warm_start.enabled and combined.denoise.upper_bound


def test_surfs_pool_and_the_discriminators_last_masks_survive_a_checkpoint(tmp_path):
    surf = RIME(FAST_ENV, tiny_config("surf"), seed=0, run_dir=tmp_path / "surf").learn(total_steps=450)
    resumed = RIME.resume(tmp_path / "surf")
    assert resumed.step == 450 and len(resumed.surf.pool) == len(surf.surf.pool) > 0
    np.testing.assert_array_equal(resumed.surf.pool.starts, surf.surf.pool.starts)
    both = RIME(FAST_ENV, tiny_config("mrn+rime"), seed=0, run_dir=tmp_path / "mrn").learn(total_steps=450)
    again = RIME.resume(tmp_path / "mrn")
    for saved, restored in zip(both.last_training, again.last_training, strict=True):
        np.testing.assert_array_equal(saved, restored)
