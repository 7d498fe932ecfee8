"""Per-sample preference losses: Bradley-Terry cross-entropy (soft targets), MAE, t-CE, label smoothing, ADT.

Every loss takes ensemble logits ``(E, B)`` of ``P[sigma1 > sigma0]`` and targets ``(B,)`` or ``(E, B)``
in ``[0, 1]`` (``0``: the first segment is preferred, ``1``: the second, ``0.5``: equal) and returns
per-sample losses ``(E, B)``.

Example:
    >>> import torch
    >>> from rime_agent.losses import cross_entropy, tce
    >>> logits, targets = torch.tensor([[2.0, -1.0]]), torch.tensor([1.0, 0.0])
    >>> torch.allclose(tce(logits, targets, order=200), cross_entropy(logits, targets), atol=1e-4)
    True
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

_EPS = 1e-7


def cross_entropy(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Bradley-Terry cross-entropy ``-[y ln p + (1 - y) ln(1 - p)]``; a 0.5 label is a soft target."""
    return F.binary_cross_entropy_with_logits(logits, targets.expand_as(logits), reduction="none")


def smoothed(targets: torch.Tensor, r: float) -> torch.Tensor:
    """Label-smoothed targets ``(1 - r) y + r / 2``."""
    return (1.0 - r) * targets + 0.5 * r


def mae(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Mean absolute error between the label and the predicted preference vectors, ``|y - p|``."""
    return (targets - torch.sigmoid(logits)).abs()


def tce(logits: torch.Tensor, targets: torch.Tensor, order: int = 4) -> torch.Tensor:
    """Taylor cross-entropy ``sum_{i=1..t} (1 - y^T P)^i / i`` (cross-entropy as ``t -> inf``)."""
    p = torch.sigmoid(logits)
    agreement = targets * p + (1.0 - targets) * (1.0 - p)
    gap = 1.0 - agreement
    return sum(gap**i / i for i in range(1, order + 1))  # type: ignore[return-value]


def preference_loss(
    name: str, logits: torch.Tensor, targets: torch.Tensor, tce_order: int = 4, smoothing: float = 0.1
) -> torch.Tensor:
    """The per-sample loss ``name`` (``ce``, ``mae``, ``tce``, ``label_smoothing``) ``(E, B)``."""
    if name == "ce":
        return cross_entropy(logits, targets)
    if name == "label_smoothing":
        return cross_entropy(logits, smoothed(targets, smoothing))
    if name == "mae":
        return mae(logits, targets.expand_as(logits))
    if name == "tce":
        return tce(logits, targets.expand_as(logits), tce_order)
    raise ValueError(f"unknown loss {name!r}; allowed: ce, mae, tce, label_smoothing")


def entropy(targets: torch.Tensor) -> torch.Tensor:
    """Entropy of the label distributions ``(y, 1 - y)``: 0 for hard labels, ln 2 for 0.5."""
    t = targets.clamp(_EPS, 1 - _EPS)
    return torch.where((targets == 0) | (targets == 1), 0.0, -(t * t.log() + (1 - t) * (1 - t).log()))


def kl_divergence(targets: torch.Tensor, probs: torch.Tensor) -> torch.Tensor:
    """``KL(y || P)`` per sample, of label ``y`` and predicted ``P[sigma1 > sigma0]``, both ``(B,)``.

    For hard labels this is the cross-entropy (as in the official code); for a 0.5 label it is the
    cross-entropy minus ln 2, so a perfectly predicted tie has KL 0.
    """
    p = probs.clamp(_EPS, 1 - _EPS)
    ce = -(targets * p.log() + (1 - targets) * (1 - p).log())
    return (ce - entropy(targets)).clamp_min(0.0)


def ensemble_cross_entropy(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """``-[y ln P + (1 - y) ln(1 - P)]`` per sample ``(N,)``, ``P`` the ensemble-mean ``P[sigma1 > sigma0]``.

    The official discriminator's "KL" (``reward_model_RIME.py``): the cross-entropy of the label against
    the members' mean probability, with no clamp. For a hard label it is the KL divergence; for a 0.5
    label it is the KL plus ln 2. ``ln P`` is computed exactly, as the log-mean-exp of the members'
    log-sigmoids in float64, so it stays finite where ``P`` itself rounds to 0 or 1 in float32.

    Args:
        logits: The members' Bradley-Terry logits ``(E, N)``.
        targets: Labels ``(N,)`` in ``[0, 1]``.

    Example:
        >>> import math, torch
        >>> logits = torch.tensor([[math.log(4.0)], [math.log(4.0)]])  # both members: P = 0.8
        >>> round(ensemble_cross_entropy(logits, torch.tensor([1.0])).item(), 6), round(-math.log(0.8), 6)
        (0.223144, 0.223144)
    """
    z = logits.double()
    log_mean = math.log(z.shape[0])
    log_p = torch.logsumexp(F.logsigmoid(z), dim=0) - log_mean
    log_q = torch.logsumexp(F.logsigmoid(-z), dim=0) - log_mean
    y = targets.double()
    zero = torch.zeros_like(y)  # 0 * ln 0 is 0, not nan, where a label's weight is 0
    return -(torch.where(y > 0, y * log_p, zero) + torch.where(y < 1, (1 - y) * log_q, zero))


def adt_drop_fraction(epoch: int, rate: float, maximum: float) -> float:
    """ADT's drop fraction ``tau(t) = min(rate * t, maximum)`` at reward-training epoch ``t``."""
    return min(rate * epoch, maximum)


def adt_keep_mask(losses: torch.Tensor, drop: float) -> torch.Tensor:
    """Keep, per member, all but the ``drop`` fraction of samples with the largest loss: bool ``(E, B)``."""
    n = losses.shape[-1]
    keep = n - math.floor(drop * n)
    if keep >= n:
        return torch.ones_like(losses, dtype=torch.bool)
    order = losses.argsort(dim=-1)
    mask = torch.zeros_like(losses, dtype=torch.bool)
    return mask.scatter_(-1, order[..., :keep], True)


def hard_accuracy(logits: torch.Tensor, targets: torch.Tensor) -> tuple[int, int]:
    """(correct, counted) over members and the hard (0/1) targets; ties are not counted."""
    targets = targets.expand_as(logits)
    hard = (targets == 0) | (targets == 1)
    correct = ((logits > 0) == (targets > 0.5)) & hard
    return int(correct.sum()), int(hard.sum())
