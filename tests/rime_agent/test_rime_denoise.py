"""The denoising discriminator on hand-made KL values: thresholds, trusted and flipped sets, rho and s_KL."""

from __future__ import annotations

import math

import pytest
import torch

from rime_agent.config import TAU_UPPER
from rime_agent.denoise import Discriminator, beta_at, select, tau_lower, training_labels
from rime_agent.losses import kl_divergence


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


def test_discriminator_tracks_rho_and_s_kl_of_the_samples_used():
    disc = Discriminator(alpha=0.5, beta_max=3.0, beta_min=1.0, beta_decay=1 / 30)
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


def test_nothing_usable_resets_rho_so_the_next_epoch_trusts_all():
    disc = Discriminator()
    disc.update(torch.tensor([1.0]))
    disc.update(torch.zeros(0))
    assert disc.rho is None and disc.select(torch.tensor([5.0]), torch.tensor([1.0]), 0).trusted.all()


def test_rho_ema_smooths_the_maximum():
    disc = Discriminator(rho_ema=0.9)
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


def test_state_dict_round_trip():
    disc = Discriminator()
    disc.update(torch.tensor([0.5, 1.5]))
    other = Discriminator()
    other.load_state_dict(disc.state_dict())
    assert (other.rho, other.s_kl) == (disc.rho, disc.s_kl)
