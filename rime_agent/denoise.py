"""RIME's denoising discriminator: trust samples below tau_lower, flip labels above tau_upper.

``tau_lower = -ln(rho) + alpha * rho + beta_t * s_KL`` with ``beta_t = max(beta_min, beta_max - k t)``,
``t`` counted in reward-training epochs over the whole run. ``rho`` and ``s_KL`` are the maximum and the
standard deviation of the KL divergence, against the labels trained on, of the samples the previous
epoch trained on (``D_t`` and ``D_f``); before the first epoch ``rho`` is infinite (every sample is
trusted), as in the paper's Algorithm 1.

Example:
    >>> import torch
    >>> from rime_agent.denoise import Discriminator
    >>> disc = Discriminator(alpha=0.5, beta_max=3.0, beta_min=1.0, beta_decay=1 / 30)
    >>> labels = torch.tensor([0.0, 1.0, 1.0, 0.5])
    >>> kl = torch.tensor([0.1, 0.5, 9.0, 0.2])
    >>> sel = disc.select(kl, labels, epoch=0)  # rho is still infinite: all but the flip are trusted
    >>> sel.trusted.tolist(), sel.flipped.tolist()
    ([True, True, False, True], [False, False, True, False])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch


def beta_at(epoch: int, beta_max: float, beta_min: float, decay: float) -> float:
    """``beta_t = max(beta_min, beta_max - decay * t)`` at reward-training epoch ``t``."""
    return max(beta_min, beta_max - decay * epoch)


def tau_lower(rho: float | None, s_kl: float, alpha: float, beta: float) -> float:
    """``-ln(rho) + alpha * rho + beta * s_KL``; infinite while ``rho`` is unknown (``None``)."""
    if rho is None:
        return math.inf
    rho = max(rho, 1e-8)
    return -math.log(rho) + alpha * rho + beta * s_kl


def select(
    kl: torch.Tensor,
    labels: torch.Tensor,
    lower: float,
    upper: float,
    use_lower: bool = True,
    use_upper: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The trusted and flipped masks, bool ``(N,)`` each, disjoint.

    Args:
        kl: ``KL(label || P)`` per sample ``(N,)``.
        labels: The annotated labels ``(N,)`` (0, 1 or 0.5).
        lower: tau_lower; with ``use_lower`` off every unflipped sample is trusted.
        upper: tau_upper; with ``use_upper`` off nothing is flipped.
        use_lower: Apply the lower bound.
        use_upper: Apply the upper bound.

    A 0.5 label is never flipped (``1 - 0.5`` is the same label); above tau_upper it is simply not trusted.
    """
    hard = (labels == 0) | (labels == 1)
    flipped = hard & (kl > upper) if use_upper else torch.zeros_like(hard)
    trusted = kl < lower if use_lower else torch.ones_like(hard)
    return trusted & ~flipped, flipped


def training_labels(labels: torch.Tensor, flipped: torch.Tensor) -> torch.Tensor:
    """``1 - y`` where flipped, ``y`` elsewhere."""
    return torch.where(flipped, 1.0 - labels, labels)


@dataclass(frozen=True)
class Selection:
    """One epoch's decision about every labelled sample."""

    trusted: torch.Tensor
    """bool ``(N,)``: KL below tau_lower (and not flipped)."""
    flipped: torch.Tensor
    """bool ``(N,)``: hard labels with KL above tau_upper, trained on with ``1 - y``."""
    tau_lower: float
    """The threshold used."""
    beta: float
    """beta_t of this epoch."""

    @property
    def used(self) -> torch.Tensor:
        """Bool ``(N,)``: the samples trained on, ``D_t | D_f``."""
        return self.trusted | self.flipped


class Discriminator:
    """The stateful part: ``rho`` and ``s_KL`` carried from epoch to epoch (and session to session).

    Args:
        alpha: The alpha of tau_lower.
        beta_max: beta_t at epoch 0.
        beta_min: beta_t's floor.
        beta_decay: beta_t's slope k per epoch.
        tau_upper: The flipping threshold.
        use_lower: Apply the lower bound.
        use_upper: Apply the upper bound.
        rho_ema: Weight of the previous rho in its update (0: the last epoch's maximum).
    """

    def __init__(
        self,
        alpha: float = 0.5,
        beta_max: float = 3.0,
        beta_min: float = 1.0,
        beta_decay: float = 1 / 30,
        tau_upper: float = 3 * math.log(10),
        use_lower: bool = True,
        use_upper: bool = True,
        rho_ema: float = 0.0,
    ) -> None:
        self.alpha, self.beta_max, self.beta_min, self.beta_decay = alpha, beta_max, beta_min, beta_decay
        self.tau_upper, self.use_lower, self.use_upper, self.rho_ema = (
            tau_upper,
            use_lower,
            use_upper,
            rho_ema,
        )
        self.rho: float | None = None
        self.s_kl = 0.0

    @property
    def active(self) -> bool:
        """Whether it filters or flips anything (PEBBLE and the loss baselines: no)."""
        return self.use_lower or self.use_upper

    def select(self, kl: torch.Tensor, labels: torch.Tensor, epoch: int) -> Selection:
        """Decide every sample at reward-training epoch ``epoch`` (counted over the run)."""
        beta = beta_at(epoch, self.beta_max, self.beta_min, self.beta_decay)
        lower = tau_lower(self.rho, self.s_kl, self.alpha, beta)
        trusted, flipped = select(kl, labels, lower, self.tau_upper, self.use_lower, self.use_upper)
        return Selection(trusted=trusted, flipped=flipped, tau_lower=lower, beta=beta)

    def update(self, kl_used: torch.Tensor) -> None:
        """Set ``rho``, ``s_KL`` from the KLs ``(M,)`` (against the labels trained on) of the samples used."""
        if kl_used.numel() == 0:
            self.rho, self.s_kl = None, 0.0  # nothing was usable: trust everything again next epoch
            return
        new_rho = float(kl_used.max())
        self.s_kl = float(kl_used.double().std(unbiased=False))
        self.rho = new_rho if self.rho is None else self.rho_ema * self.rho + (1 - self.rho_ema) * new_rho

    def state_dict(self) -> dict[str, Any]:
        """``rho`` (None while unknown) and ``s_kl``."""
        return {"rho": self.rho, "s_kl": self.s_kl}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.rho = None if state["rho"] is None else float(state["rho"])
        self.s_kl = float(state["s_kl"])
