"""Preference losses: BT cross-entropy with soft targets, label smoothing, MAE, t-CE and ADT selection."""

from __future__ import annotations

import math

import pytest
import torch

from rime_agent import losses


def test_cross_entropy_with_soft_target_for_equal_labels():
    logits = torch.tensor([[0.0, 2.0, 2.0]])
    targets = torch.tensor([0.5, 1.0, 0.5])
    ce = losses.cross_entropy(logits, targets)[0]
    p = torch.sigmoid(torch.tensor(2.0))
    assert ce[0] == pytest.approx(math.log(2))
    assert ce[1] == pytest.approx(float(-torch.log(p)))
    assert ce[2] == pytest.approx(float(-0.5 * torch.log(p) - 0.5 * torch.log(1 - p)))


def test_label_smoothing_targets():
    smoothed = losses.smoothed(torch.tensor([0.0, 1.0, 0.5]), 0.1)
    assert smoothed.tolist() == pytest.approx([0.05, 0.95, 0.5])


def test_mae_and_tce():
    logits, targets = torch.tensor([[0.0, 1.0]]), torch.tensor([1.0, 0.0])
    p = torch.sigmoid(logits)
    assert torch.allclose(losses.mae(logits, targets), (targets - p).abs())
    gap = 1 - torch.tensor([p[0, 0], 1 - p[0, 1]])
    expected = sum(gap**i / i for i in range(1, 5))
    assert losses.tce(logits, targets, order=4)[0].tolist() == pytest.approx(expected.tolist())
    # t-CE tends to cross-entropy for hard labels
    long = losses.tce(logits, targets, order=400)
    assert torch.allclose(long, losses.cross_entropy(logits, targets), atol=1e-4)


@pytest.mark.parametrize("name", ["ce", "mae", "tce", "label_smoothing"])
def test_every_loss_is_per_sample_and_differentiable(name):
    logits = torch.randn(3, 8, requires_grad=True)
    out = losses.preference_loss(name, logits, torch.tensor([0, 1, 0.5, 1, 0, 0, 1, 0.5]))
    assert out.shape == (3, 8)
    out.sum().backward()
    assert logits.grad is not None and torch.isfinite(logits.grad).all()


def test_unknown_loss_names_the_allowed_ones():
    with pytest.raises(ValueError, match="unknown loss 'hinge'; allowed: ce, mae, tce, label_smoothing"):
        losses.preference_loss("hinge", torch.zeros(1, 1), torch.zeros(1))


def test_adt_keeps_the_smallest_losses_per_member():
    per_sample = torch.tensor([[0.1, 5.0, 0.3, 9.0, 0.2], [9.0, 0.1, 0.2, 0.3, 0.4]])
    keep = losses.adt_keep_mask(per_sample, drop=0.4)
    assert keep.tolist() == [[True, False, True, False, True], [False, True, True, True, False]]
    assert losses.adt_keep_mask(per_sample, drop=0.0).all()
    assert losses.adt_drop_fraction(50, 0.003, 0.3) == pytest.approx(0.15)
    assert losses.adt_drop_fraction(500, 0.003, 0.3) == pytest.approx(0.3)


def test_accuracy_ignores_ties():
    logits = torch.tensor([[1.0, -1.0, 1.0, 3.0]])
    assert losses.hard_accuracy(logits, torch.tensor([1.0, 1.0, 0.5, 1.0])) == (2, 3)
