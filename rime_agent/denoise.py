"""RIME's denoising discriminator: trust samples below tau_lower, flip labels above tau_upper.

Every reward-training epoch starts with one pass over all labelled pairs that scores each with a "KL"
against the ensemble's mean prediction; samples below ``tau_lower`` are trusted, hard labels above
``tau_upper`` (``-ln 0.001 = 3 ln 10``) are flipped for that epoch only, the rest is left out.
``beta_t = max(beta_min, beta_max - k t)``, ``t`` counted in reward-training epochs over the whole run.
``denoise.semantics`` picks how the KL and ``tau_lower`` are computed:

``official`` (the default): what ``reward_model_RIME.py`` of CJReinforce/RIME_ICML2024 computes, the code
behind the paper's tables.

- The KL is the cross-entropy of the label against the ensemble-mean probability, with no clamp
  (:func:`rime_agent.losses.ensemble_cross_entropy`; for a 0.5 label it is the KL plus ln 2).
- ``tau_lower = -ln(rho + 1e-8) + alpha * rho + min(beta_t * var, cap)`` with ``cap`` 3.
- ``rho`` and ``var`` are running statistics (:class:`KLStatistics`, the official ``RunningMeanStd`` in
  mode ``fixed``) of the KLs of the samples trusted in each epoch (KL below that epoch's ``tau_lower``,
  against the stored labels, before the epoch's gradient steps).
- ``rho`` is an EMA of each epoch's largest trusted KL, ``rho += 0.1 * (max - rho)``, from 0: the first
  epoch's ``tau_lower`` is ``-ln(1e-8) + min(beta_0 * 1, 3) = 21.4``, so it trusts everything, and the
  threshold tightens over the following tens of epochs.
- ``var`` pools every epoch's trusted KLs since the start of the run (a count-weighted merge whose
  between-epoch term is measured from an EMA of the means, as the official code's is); it starts at 1.

``paper``: the paper's text (Algorithm 1 and its appendix).

- The KL is ``KL(y || P)``: 0 for a perfectly predicted tie.
- ``tau_lower = -ln(rho) + alpha * rho + beta_t * s_KL``, where ``rho`` and ``s_KL`` are the largest KL
  and the standard deviation of the KLs, against the labels trained on (a flipped sample with its new
  label), of the samples the previous epoch trained on; ``rho`` is infinite before the first epoch.

Both: a 0.5 label is never flipped (``1 - 0.5`` is the same label; the official code stores ties as -1 and
its flip writes 2, an index out of range), and the trusted and flipped sets are disjoint.

Example:
    >>> import torch
    >>> from rime_agent.denoise import Discriminator
    >>> disc = Discriminator(alpha=0.5, beta_max=3.0, beta_min=1.0, beta_decay=1 / 30)
    >>> labels = torch.tensor([0.0, 1.0, 1.0, 0.5])
    >>> kl = torch.tensor([0.1, 0.5, 9.0, 0.8])
    >>> sel = disc.select(kl, labels, epoch=0)  # rho is still 0: all but the flip are trusted
    >>> round(sel.tau_lower, 2), sel.trusted.tolist(), sel.flipped.tolist()
    (21.42, [True, True, False, True], [False, False, True, False])
    >>> disc.observe(kl, sel)  # the trusted KLs, including the flipped one: max 9.0
    >>> round(disc.rho, 2), round(disc.select(kl, labels, epoch=1).tau_lower, 2)
    (0.9, 3.56)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, get_args

import torch

from rime_agent import losses
from rime_agent.config import OFFICIAL_RHO_EMA, Semantics, default_rho_ema

SEMANTICS: tuple[str, ...] = get_args(Semantics)


def beta_at(epoch: int, beta_max: float, beta_min: float, decay: float) -> float:
    """``beta_t = max(beta_min, beta_max - decay * t)`` at reward-training epoch ``t``."""
    return max(beta_min, beta_max - decay * epoch)


def tau_lower(rho: float | None, s_kl: float, alpha: float, beta: float) -> float:
    """The paper's ``-ln(rho) + alpha * rho + beta * s_KL``; infinite while ``rho`` is unknown (``None``)."""
    if rho is None:
        return math.inf
    rho = max(rho, 1e-8)
    return -math.log(rho) + alpha * rho + beta * s_kl


def official_tau_lower(rho: float, var: float, alpha: float, beta: float, cap: float) -> float:
    """The official ``-ln(rho + 1e-8) + alpha * rho + min(beta * var, cap)``."""
    return -math.log(rho + 1e-8) + alpha * rho + min(beta * var, cap)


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
        kl: The KL per sample ``(N,)``.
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


class KLStatistics:
    """Running statistics of the trusted KLs: the official ``utils.RunningMeanStd(mode='fixed', lr=0.1)``.

    Per update with a batch of ``n`` values (mean ``m``, population variance ``v``), with ``r = rate``:
    ``max += r (batch max - max)``, ``mean += r (m - mean)``, and ``var`` is the count-weighted merge
    ``(var * count + v * n + (m - mean_old)^2 * count * n / (count + n)) / (count + n)``. ``max`` and
    ``mean`` start at 0, ``var`` at 1 with ``count`` 0 (so the first batch's variance replaces it).

    Args:
        rate: The EMA rate ``r`` of ``max`` and ``mean``.

    Example:
        >>> stats = KLStatistics()
        >>> stats.update([1.0, 3.0])
        >>> round(stats.max, 9), round(stats.mean, 9), stats.var, stats.count
        (0.3, 0.2, 1.0, 2)
    """

    def __init__(self, rate: float = 1 - OFFICIAL_RHO_EMA) -> None:
        self.rate = rate
        self.max, self.mean, self.var, self.count = 0.0, 0.0, 1.0, 0

    def update(self, values: Any) -> None:
        """Merge a batch of KLs (anything ``torch.as_tensor`` takes); an empty batch changes nothing.

        (The official code raises on an empty batch, a crash when no sample is trusted.)
        """
        batch = torch.as_tensor(values, dtype=torch.float64).flatten()
        n = batch.numel()
        if n == 0:
            return
        batch_mean, batch_max = float(batch.mean()), float(batch.max())
        batch_var = float(batch.var(unbiased=False))
        delta, total = batch_mean - self.mean, self.count + n
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / total
        self.mean += self.rate * delta
        self.max += self.rate * (batch_max - self.max)
        self.var, self.count = m2 / total, total

    def state_dict(self) -> dict[str, Any]:
        """The four statistics."""
        return {"max": self.max, "mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.max, self.mean, self.var = float(state["max"]), float(state["mean"]), float(state["var"])
        self.count = int(state["count"])


@dataclass(frozen=True)
class Selection:
    """One epoch's decision about every labelled sample, and the threshold behind it."""

    trusted: torch.Tensor
    """bool ``(N,)``: KL below tau_lower (and not flipped)."""
    flipped: torch.Tensor
    """bool ``(N,)``: hard labels with KL above tau_upper, trained on with ``1 - y``."""
    tau_lower: float
    """The threshold used."""
    beta: float
    """beta_t of this epoch."""
    rho: float
    """The rho in tau_lower (official: the EMA of the trusted maxima; paper: inf before the first epoch)."""
    uncertainty: float
    """tau_lower's uncertainty term: ``min(beta_t * var, cap)`` (official) or ``beta_t * s_KL`` (paper)."""

    @property
    def used(self) -> torch.Tensor:
        """Bool ``(N,)``: the samples trained on, ``D_t | D_f``."""
        return self.trusted | self.flipped


class Discriminator:
    """The stateful part: the KL statistics carried from epoch to epoch (and session to session).

    Args:
        alpha: The alpha of tau_lower.
        beta_max: beta_t at epoch 0.
        beta_min: beta_t's floor.
        beta_decay: beta_t's slope k per epoch.
        tau_upper: The flipping threshold.
        use_lower: Apply the lower bound.
        use_upper: Apply the upper bound.
        rho_ema: Weight of the previous rho in its update; None: 0.9 official, 0 paper (the last maximum).
        semantics: ``official`` or ``paper`` (see the module docstring).
        uncertainty_cap: The official cap on ``beta_t * var``.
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
        rho_ema: float | None = None,
        semantics: Semantics = "official",
        uncertainty_cap: float = 3.0,
    ) -> None:
        if semantics not in SEMANTICS:
            raise ValueError(f"semantics={semantics!r} is not allowed; allowed: {', '.join(SEMANTICS)}")
        if rho_ema is None:
            rho_ema = default_rho_ema(semantics)
        self.alpha, self.beta_max, self.beta_min, self.beta_decay = alpha, beta_max, beta_min, beta_decay
        self.tau_upper, self.use_lower, self.use_upper = tau_upper, use_lower, use_upper
        self.rho_ema, self.semantics, self.uncertainty_cap = rho_ema, semantics, uncertainty_cap
        self.stats = KLStatistics(rate=1.0 - rho_ema)
        """The official statistics (unused under the paper's semantics)."""
        self.paper_rho: float | None = None
        """The paper's rho (None while unknown; unused under the official semantics)."""
        self.s_kl = 0.0
        """The paper's s_KL (unused under the official semantics)."""

    @property
    def active(self) -> bool:
        """Whether it filters or flips anything (PEBBLE and the loss baselines: no)."""
        return self.use_lower or self.use_upper

    @property
    def rho(self) -> float | None:
        """The rho the next epoch's tau_lower uses (paper: None before the first epoch)."""
        return self.stats.max if self.semantics == "official" else self.paper_rho

    def divergence(self, logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Each sample's KL ``(N,)`` from the members' logits ``(E, N)`` and the labels ``(N,)``."""
        if self.semantics == "official":
            return losses.ensemble_cross_entropy(logits, labels).float()
        return losses.kl_divergence(labels, torch.sigmoid(logits).mean(dim=0))

    def select(self, kl: torch.Tensor, labels: torch.Tensor, epoch: int, flip: bool = True) -> Selection:
        """Decide every sample at reward-training epoch ``epoch`` (counted over the run); no state changes.

        ``flip`` False leaves every label as given (the first session, with ``first_session_flips`` off).
        """
        beta = beta_at(epoch, self.beta_max, self.beta_min, self.beta_decay)
        if self.semantics == "official":
            rho, var = self.stats.max, self.stats.var
            uncertainty = min(beta * var, self.uncertainty_cap)
            lower = official_tau_lower(rho, var, self.alpha, beta, self.uncertainty_cap)
        else:
            rho = math.inf if self.paper_rho is None else self.paper_rho
            uncertainty = beta * self.s_kl
            lower = tau_lower(self.paper_rho, self.s_kl, self.alpha, beta)
        upper = self.use_upper and flip
        trusted, flipped = select(kl, labels, lower, self.tau_upper, self.use_lower, upper)
        return Selection(trusted, flipped, lower, beta, rho, uncertainty)

    def judge(self, logits: torch.Tensor, labels: torch.Tensor, epoch: int, flip: bool = True) -> Selection:
        """:meth:`select` from the members' logits ``(E, N)``, then update the statistics."""
        kl = self.divergence(logits, labels)
        selection = self.select(kl, labels, epoch, flip)
        if self.semantics == "official":
            self.observe(kl, selection)
        else:
            targets = training_labels(labels, selection.flipped)
            self.update(self.divergence(logits, targets)[selection.used])
        return selection

    def observe(self, kl: torch.Tensor, selection: Selection) -> None:
        """Official: merge the KLs below the epoch's tau_lower into the statistics.

        These are the KLs against the stored labels, of every sample below the threshold, flipped or not
        (the official trusted set, which can overlap the flipped one while tau_lower exceeds tau_upper).
        """
        self.stats.update(kl[kl < selection.tau_lower])

    def update(self, kl_used: torch.Tensor) -> None:
        """Paper: ``rho``, ``s_KL`` from the KLs ``(M,)`` of the samples used, against their new labels."""
        if kl_used.numel() == 0:
            self.paper_rho, self.s_kl = None, 0.0  # nothing was usable: trust everything again next epoch
            return
        new_rho = float(kl_used.max())
        self.s_kl = float(kl_used.double().std(unbiased=False))
        old = self.paper_rho
        self.paper_rho = new_rho if old is None else self.rho_ema * old + (1 - self.rho_ema) * new_rho

    def state_dict(self) -> dict[str, Any]:
        """The semantics and both kinds of statistics (the paper's rho is None while unknown)."""
        return {
            "semantics": self.semantics,
            "rho": self.paper_rho,
            "s_kl": self.s_kl,
            "stats": self.stats.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        Raises:
            ValueError: If the state was saved under the other semantics.
        """
        if state["semantics"] != self.semantics:
            raise ValueError(
                f"the discriminator state is for semantics={state['semantics']!r}, not {self.semantics!r}"
            )
        self.paper_rho = None if state["rho"] is None else float(state["rho"])
        self.s_kl = float(state["s_kl"])
        self.stats.load_state_dict(state["stats"])
