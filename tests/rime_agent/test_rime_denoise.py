"""The denoising discriminator on hand-made KL values, under both semantics.

Official (``reward_model_RIME.py`` + ``utils.RunningMeanStd(mode='fixed')``): cross-entropy against the
ensemble-mean probability, rho an EMA of the trusted maxima from 0, the pooled variance, the cap at 3.
Paper: KL(y || P), rho the last epoch's maximum (infinite at first), s_KL the last epoch's std.
The expected numbers are worked out by hand in the comments.
"""

from __future__ import annotations

import math

import pytest
import torch

from rime_agent.config import TAU_UPPER
from rime_agent.denoise import (
    Discriminator,
    KLStatistics,
    beta_at,
    official_tau_lower,
    select,
    tau_lower,
    training_labels,
)
from rime_agent.losses import ensemble_cross_entropy, kl_divergence

LN_1E8 = -math.log(1e-8)  # 18.420681: the official tau_lower's first term while rho is 0


def test_tau_upper_is_three_ln_ten():
    assert TAU_UPPER == pytest.approx(3 * math.log(10)) == pytest.approx(6.9078, abs=1e-4)


@pytest.mark.parametrize(("epoch", "expected"), [(0, 3.0), (15, 2.5), (30, 2.0), (60, 1.0), (1000, 1.0)])
def test_beta_decays_linearly_per_epoch_to_its_floor(epoch, expected):
    assert beta_at(epoch, beta_max=3.0, beta_min=1.0, decay=1 / 30) == pytest.approx(expected)


def test_tau_lower_formula():
    rho, s_kl, alpha, beta = 0.8, 0.2, 0.5, 2.0
    assert tau_lower(rho, s_kl, alpha, beta) == pytest.approx(-math.log(0.8) + 0.4 + 0.4)
    assert tau_lower(None, 0.3, alpha, beta) == math.inf  # rho unknown before the first epoch
    assert math.isfinite(tau_lower(0.0, 0.0, alpha, beta))  # rho = 0 is floored, not -ln(0)


def test_select_trusts_below_lower_flips_above_upper_and_drops_between():
    labels = torch.tensor([0.0, 1.0, 0.0, 1.0, 0.5, 0.5])
    kl = torch.tensor([0.2, 0.9, 3.0, 7.5, 0.1, 8.0])
    trusted, flipped = select(kl, labels, lower=1.0, upper=TAU_UPPER)
    assert trusted.tolist() == [True, True, False, False, True, False]
    assert flipped.tolist() == [False, False, False, True, False, False]  # a 0.5 label is never flipped
    assert not (trusted & flipped).any()
    assert training_labels(labels, flipped).tolist() == [0.0, 1.0, 0.0, 0.0, 0.5, 0.5]


def test_select_keeps_the_sets_disjoint_when_lower_exceeds_upper():
    labels = torch.tensor([1.0, 0.0])
    trusted, flipped = select(torch.tensor([9.0, 0.1]), labels, lower=math.inf, upper=TAU_UPPER)
    assert flipped.tolist() == [True, False] and trusted.tolist() == [False, True]


def test_switches_turn_the_bounds_off():
    labels, kl = torch.tensor([0.0, 1.0, 1.0]), torch.tensor([0.1, 3.0, 9.0])
    trusted, flipped = select(kl, labels, 1.0, TAU_UPPER, use_lower=False, use_upper=True)
    assert trusted.tolist() == [True, True, False] and flipped.tolist() == [False, False, True]
    trusted, flipped = select(kl, labels, 1.0, TAU_UPPER, use_lower=True, use_upper=False)
    assert trusted.tolist() == [True, False, False] and not flipped.any()
    trusted, flipped = select(kl, labels, 1.0, TAU_UPPER, use_lower=False, use_upper=False)
    assert trusted.all() and not flipped.any()


def test_paper_discriminator_tracks_rho_and_s_kl_of_the_samples_used():
    disc = Discriminator(alpha=0.5, beta_max=3.0, beta_min=1.0, beta_decay=1 / 30, semantics="paper")
    labels = torch.tensor([0.0, 1.0, 1.0, 0.0])
    first = disc.select(torch.tensor([0.3, 0.6, 8.0, 2.0]), labels, epoch=0)
    assert first.tau_lower == math.inf and first.beta == 3.0
    assert first.trusted.tolist() == [True, True, False, True] and first.flipped.tolist() == [
        False,
        False,
        True,
        False,
    ]
    used_kl = torch.tensor([0.3, 0.6, 0.05, 2.0])  # the flipped one has a small KL against its new label
    disc.update(used_kl)
    assert disc.rho == pytest.approx(2.0)
    assert disc.s_kl == pytest.approx(float(used_kl.double().std(unbiased=False)))
    second = disc.select(torch.tensor([0.3, 0.6, 8.0, 2.0]), labels, epoch=30)
    expected = -math.log(2.0) + 0.5 * 2.0 + 2.0 * disc.s_kl
    assert second.beta == pytest.approx(2.0) and second.tau_lower == pytest.approx(expected)
    assert second.trusted.tolist() == [True, True, False, False]


def test_paper_nothing_usable_resets_rho_so_the_next_epoch_trusts_all():
    disc = Discriminator(semantics="paper")
    disc.update(torch.tensor([1.0]))
    disc.update(torch.zeros(0))
    assert disc.rho is None and disc.select(torch.tensor([5.0]), torch.tensor([1.0]), 0).trusted.all()


def test_paper_rho_ema_smooths_the_maximum():
    disc = Discriminator(rho_ema=0.9, semantics="paper")
    disc.update(torch.tensor([1.0]))
    disc.update(torch.tensor([2.0]))
    assert disc.rho == pytest.approx(0.9 * 1.0 + 0.1 * 2.0)


def test_kl_divergence_is_zero_for_a_perfect_tie_and_minus_log_p_for_hard_labels():
    probs = torch.tensor([0.9, 0.9, 0.5, 0.2])
    labels = torch.tensor([1.0, 0.0, 0.5, 0.5])
    kl = kl_divergence(labels, probs)
    assert kl[0] == pytest.approx(-math.log(0.9), rel=1e-5)
    assert kl[1] == pytest.approx(-math.log(0.1), rel=1e-5)
    assert kl[2] == pytest.approx(0.0, abs=1e-6)
    assert kl[3] == pytest.approx(-0.5 * math.log(0.2) - 0.5 * math.log(0.8) - math.log(2), rel=1e-5)


@pytest.mark.parametrize("semantics", ["official", "paper"])
def test_state_dict_round_trip(semantics):
    disc = Discriminator(semantics=semantics)
    labels = torch.tensor([0.0, 1.0, 1.0])
    for epoch in range(3):
        disc.judge(torch.tensor([[0.5, -1.0, 3.0], [0.2, 0.4, -2.0]]) * (epoch + 1), labels, epoch)
    other = Discriminator(semantics=semantics)
    other.load_state_dict(disc.state_dict())
    assert other.state_dict() == disc.state_dict()
    kl = torch.tensor([0.3, 1.2, 2.5])
    assert other.select(kl, labels, 3).tau_lower == disc.select(kl, labels, 3).tau_lower


def test_state_of_the_other_semantics_is_refused():
    with pytest.raises(ValueError, match="semantics='paper', not 'official'"):
        Discriminator().load_state_dict(Discriminator(semantics="paper").state_dict())
    with pytest.raises(ValueError, match="semantics='text' is not allowed; allowed: official, paper"):
        Discriminator(semantics="text")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------- official semantics
def test_official_kl_is_the_cross_entropy_against_the_mean_probability_with_no_clamp():
    # two members predicting P = 0.9 (logit ln 9) and 0.5 (logit 0): the mean is 0.7
    logits = torch.tensor([[math.log(9.0)] * 3, [0.0] * 3])
    kl = ensemble_cross_entropy(logits, torch.tensor([1.0, 0.0, 0.5]))
    assert kl[0].item() == pytest.approx(-math.log(0.7))
    assert kl[1].item() == pytest.approx(-math.log(0.3))
    assert kl[2].item() == pytest.approx(-0.5 * math.log(0.7) - 0.5 * math.log(0.3))  # KL + ln 2 for a tie
    # P[first preferred] = (sigma(-120) + sigma(-100)) / 2 = (e^-120 + e^-100) / 2, far below any clamp:
    # -ln of it is 100 + ln 2 - ln(1 + e^-20) = 100.693147
    extreme = ensemble_cross_entropy(torch.tensor([[120.0], [100.0]]), torch.tensor([0.0]))
    assert extreme.item() == pytest.approx(100.0 + math.log(2.0), abs=1e-6)
    assert kl_divergence(torch.tensor([0.0]), torch.tensor([1.0])).item() < 17  # the paper's is clamped


def test_official_kl_statistics_by_hand():
    stats = KLStatistics()
    assert (stats.max, stats.mean, stats.var, stats.count) == (0.0, 0.0, 1.0, 0)
    stats.update([1.0, 2.0, 3.0])
    # batch mean 2, variance 2/3, max 3; count 0, so the initial var 1 drops out
    assert stats.max == pytest.approx(0.3) and stats.mean == pytest.approx(0.2)
    assert stats.var == pytest.approx(2 / 3) and stats.count == 3
    stats.update([1.0, 2.0, 3.2])
    # batch mean 31/15, variance 546/675; delta from the EMA mean 31/15 - 1/5 = 28/15
    # var = (2/3 * 3 + 546/675 * 3 + (28/15)^2 * 3 * 3 / 6) / 6 = 9.653333 / 6
    assert stats.var == pytest.approx(9.653333333 / 6) and stats.count == 6
    assert stats.max == pytest.approx(0.3 + 0.1 * (3.2 - 0.3)) == pytest.approx(0.59)
    assert stats.mean == pytest.approx(0.2 + 0.1 * 28 / 15)
    stats.update([])  # nothing trusted: unchanged (the official code raises here)
    assert stats.count == 6 and stats.max == pytest.approx(0.59)


def test_official_threshold_over_three_epochs_first_ema_pooled_variance_and_cap():
    disc = Discriminator(alpha=0.5, beta_max=3.0, beta_min=1.0, beta_decay=1 / 30)
    hard = torch.tensor([0.0, 1.0, 0.0])
    # epoch 0: rho 0, var 1: -ln(1e-8) + 0 + min(3 * 1, 3) = 21.420681; everything is trusted
    first = disc.select(torch.tensor([1.0, 2.0, 3.0]), hard, epoch=0)
    assert first.tau_lower == pytest.approx(LN_1E8 + 3.0) and first.rho == 0.0 and first.uncertainty == 3.0
    assert first.trusted.all() and not first.flipped.any()
    disc.observe(torch.tensor([1.0, 2.0, 3.0]), first)
    # epoch 1: rho 0.3, var 2/3, beta 3 - 1/30: -ln(0.3) + 0.15 + 2.966667 * 2/3 = 3.331749
    labels = torch.tensor([0.0, 1.0, 0.0, 1.0])
    kl = torch.tensor([1.0, 2.0, 4.0, 3.2])
    second = disc.select(kl, labels, epoch=1)
    assert second.tau_lower == pytest.approx(-math.log(0.3 + 1e-8) + 0.15 + (3 - 1 / 30) * 2 / 3)
    assert second.trusted.tolist() == [True, True, False, True] and not second.flipped.any()
    disc.observe(kl, second)  # the trusted KLs 1.0, 2.0, 3.2 (test_official_kl_statistics_by_hand)
    # epoch 2: rho 0.59, var 1.608889, beta 2.933333: beta * var = 4.719 is capped at 3
    # -ln(0.59) + 0.295 + 3 = 3.822633; a hard label at KL 8 > 6.907755 is flipped
    third = disc.select(torch.tensor([3.7, 3.9, 8.0, 0.1]), labels, epoch=2)
    assert third.uncertainty == 3.0 and third.rho == pytest.approx(0.59)
    assert third.tau_lower == pytest.approx(-math.log(0.59 + 1e-8) + 0.295 + 3.0)
    assert third.trusted.tolist() == [True, False, False, True] and third.flipped.tolist() == [0, 0, 1, 0]
    assert official_tau_lower(0.59, 1.608889, 0.5, 3 - 2 / 30, cap=10.0) == pytest.approx(
        -math.log(0.59) + 0.295 + (3 - 2 / 30) * 1.608889, rel=1e-6
    )  # without the cap


def test_official_statistics_take_the_kls_below_tau_lower_against_the_stored_labels():
    disc = Discriminator()
    # member logits 8 and 6: P = (sigma(8) + sigma(6)) / 2 for every pair; a label 0 is badly predicted
    logits = torch.tensor([[8.0, 8.0], [6.0, 6.0]])
    labels = torch.tensor([1.0, 0.0])
    p = (1 / (1 + math.exp(-8)) + 1 / (1 + math.exp(-6))) / 2
    selection = disc.judge(logits, labels, epoch=0)
    assert selection.flipped.tolist() == [False, False]  # -ln(1 - p) = 6.31 < 6.91: not flipped
    kl_wrong = -math.log(1 - p)
    # both are below 21.42, so both enter the statistics with the KL of the label as stored
    assert disc.stats.count == 2 and disc.rho == pytest.approx(0.1 * kl_wrong)
    assert disc.stats.mean == pytest.approx(0.1 * (kl_wrong - math.log(p)) / 2)


def test_official_statistics_include_a_trusted_sample_that_is_also_flipped():
    disc = Discriminator()
    labels = torch.tensor([1.0, 1.0])
    selection = disc.select(torch.tensor([9.0, 0.5]), labels, epoch=0)  # tau_lower 21.4 > tau_upper 6.9
    assert selection.flipped.tolist() == [True, False] and selection.trusted.tolist() == [False, True]
    disc.observe(torch.tensor([9.0, 0.5]), selection)
    assert disc.rho == pytest.approx(0.9)  # 0.1 * 9.0: the flipped one is below tau_lower too


@pytest.mark.parametrize("semantics", ["official", "paper"])
def test_no_flips_when_flipping_is_off_for_the_session(semantics):
    disc = Discriminator(semantics=semantics)
    selection = disc.select(torch.tensor([9.0, 0.5]), torch.tensor([1.0, 0.0]), epoch=0, flip=False)
    assert not selection.flipped.any() and selection.trusted.tolist() == [True, True]


def test_paper_semantics_judge_updates_from_the_used_samples_against_their_training_labels():
    disc = Discriminator(semantics="paper")
    logits = torch.tensor([[8.0, 8.0, 0.0]] * 3)  # P = sigma(8) for the first two, 0.5 for the third
    selection = disc.judge(logits, torch.tensor([1.0, 0.0, 0.5]), epoch=0)
    assert selection.tau_lower == math.inf and selection.flipped.tolist() == [False, True, False]
    # trained on: label 1 (KL -ln sigma(8)), flipped 0 -> 1 (the same), the tie (KL 0)
    small = -math.log(1 / (1 + math.exp(-8)))
    assert disc.rho == pytest.approx(small, rel=1e-3)
    assert disc.s_kl == pytest.approx(float(torch.tensor([small, small, 0.0]).std(unbiased=False)), rel=1e-3)
