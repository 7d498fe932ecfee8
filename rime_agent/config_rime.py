"""The sections that configure RIME's own method: the denoising discriminator and the warm start.

The discriminator's semantics and thresholds are :mod:`rime_agent.denoise`'s, the warm start's target
:mod:`rime_agent.warm_start`'s; ADT's sample selection shares the ``denoise`` section. The classes
import from :mod:`rime_agent.config` too.

Example:
    >>> DenoiseConfig().tau_upper == TAU_UPPER, default_rho_ema("official"), default_rho_ema("paper")
    (True, 0.9, 0.0)
    >>> DenoiseConfig(beta_min=4.0)
    Traceback (most recent call last):
    ...
    ValueError: denoise.beta_min=4.0 is above denoise.beta_max=3.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

from rime_agent.config_checks import _Section

Semantics = Literal["official", "paper"]
"""The discriminator's semantics (:mod:`rime_agent.denoise`)."""
WarmStartTarget = Literal["official", "paper"]
"""What the warm start regresses, and how (:mod:`rime_agent.warm_start`)."""
TAU_UPPER = 3.0 * math.log(10.0)
"""The paper's upper bound on the KL divergence, above which a label is flipped."""
OFFICIAL_RHO_EMA = 0.9
"""The official KL statistics' EMA (``RunningMeanStd(mode='fixed', lr=0.1)``): the old value's weight."""


def default_rho_ema(semantics: Semantics) -> float:
    """``denoise.rho_ema`` when left ``None``: 0.9 official, 0 paper (the last epoch's maximum)."""
    return OFFICIAL_RHO_EMA if semantics == "official" else 0.0


@dataclass(frozen=True)
class DenoiseConfig(_Section):
    """RIME's denoising discriminator, and the ADT sample-selection baseline.

    Attributes:
        semantics: official (the official code's KL, rho and uncertainty term, see
            :mod:`rime_agent.denoise`) or paper (the paper's text).
        lower_bound: Train only on trusted samples, KL < tau_lower = -ln(rho) + alpha*rho + uncertainty.
        upper_bound: Flip the labels of samples with KL > tau_upper.
        first_session_flips: Flip in the first session too (where the reward model is the warm-started one).
        alpha: The alpha of tau_lower.
        beta_max: beta_t at the first reward-training epoch.
        beta_min: The floor of beta_t = max(beta_min, beta_max - k*t), t in reward-training epochs.
        beta_decay: The k of beta_t; None: 1/30 DMControl, 1/300 Meta-World.
        tau_upper: The flipping threshold (the paper's 3 ln 10).
        rho_ema: Weight of the previous rho when updating it; None: 0.9 official (rho += 0.1 (max - rho)),
            0 paper (the last epoch's maximum).
        uncertainty_cap: The official cap on tau_lower's uncertainty term beta_t * var.
        adt: Adaptive denoising training: drop the largest-loss fraction of each minibatch.
        adt_drop_max: ADT's largest drop fraction (tau_max).
        adt_drop_rate: ADT's drop-fraction growth per epoch (gamma); None: 0.003 DMControl, 0.0003 Meta-World.
    """

    section: ClassVar[str] = "denoise"
    positive: ClassVar[tuple[str, ...]] = ("tau_upper", "uncertainty_cap")
    unit: ClassVar[tuple[str, ...]] = ("rho_ema", "adt_drop_max")
    semantics: Semantics = "official"
    lower_bound: bool = True
    upper_bound: bool = True
    first_session_flips: bool = True
    alpha: float = 0.5
    beta_max: float = 3.0
    beta_min: float = 1.0
    beta_decay: float | None = None
    tau_upper: float = TAU_UPPER
    rho_ema: float | None = None
    uncertainty_cap: float = 3.0
    adt: bool = False
    adt_drop_max: float = 0.3
    adt_drop_rate: float | None = None

    def __post_init__(self) -> None:  # noqa: D105
        super().__post_init__()
        if self.beta_min > self.beta_max:
            raise ValueError(f"denoise.beta_min={self.beta_min} is above denoise.beta_max={self.beta_max}")


@dataclass(frozen=True)
class WarmStartConfig(_Section):
    """RIME's warm start: the reward model regresses the k-NN state entropy during pre-training.

    Attributes:
        enabled: Warm-start the reward model (and, unless reset_critic says otherwise, keep the critic).
        target: official (train_RIME.py, which produced the paper's tables): after each SAC update,
            ``updates`` Adam steps, each on a fresh replay batch with its own k-NN against the whole
            buffer, of the members' summed MSE to ``((x - mean) / std) / scale``, ``scale`` the larger
            of ``|(min - mean) / std|`` and ``|(max - mean) / std|`` over the running statistics of SAC's
            batches; paper (Algorithm 1): one step of half the MSE per SAC update, on SAC's own batch
            and the clipped reward SAC itself receives, ``clip((x - mean) / (3 std))``.
        updates: Adam steps per env step of the official target; None: 5 (train_RIME.py).
        batch_size: Rows of each official step's fresh batch; None: SAC's batch (as there).
        delta: The delta of the clip to (-1 + delta, 1 - delta); the paper's 1e-8 rounds away in float32.
        reset_critic: Re-initialise the critic after pre-training; None: exactly when warm start is off.
    """

    section: ClassVar[str] = "warm_start"
    positive: ClassVar[tuple[str, ...]] = ("delta", "updates", "batch_size")
    enabled: bool = True
    target: WarmStartTarget = "official"
    updates: int | None = None
    batch_size: int | None = None
    delta: float = 1e-8
    reset_critic: bool | None = None
