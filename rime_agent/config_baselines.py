"""The sections that configure the robust-PbRL baselines built on PEBBLE: SURF, RUNE and MRN.

Each is off unless its variant turns it on (:mod:`rime_agent.variants`); the methods themselves are in
:mod:`rime_agent.baselines`. The classes import from :mod:`rime_agent.config` too.

Example:
    >>> SURFConfig().enabled, RUNEConfig().beta_init, MRNConfig().outer_weight
    (False, 0.05, 0.1)
    >>> SURFConfig(margin=2, crop_range=3)
    Traceback (most recent call last):
    ...
    ValueError: surf.crop_range=3 exceeds surf.margin=2: a crop of H + crop_range steps would not fit ...
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from rime_agent.config_checks import _Section


@dataclass(frozen=True)
class SURFConfig(_Section):
    """SURF (Park et al., 2022): semi-supervised pseudo-labels and temporal cropping (the paper's table).

    Attributes:
        enabled: Train the reward model the SURF way.
        threshold: Pseudo-label threshold tau on max(p, 1 - p); None: 0.999 Cheetah and Sweep Into, else 0.99.
        unlabelled_ratio: Unlabelled pairs drawn per label asked; None: 100 DMControl, 10 Meta-World.
        budget_epochs: The official fixed schedule: each session trains exactly
            ceil(budget_epochs * labels / reward.batch_size) minibatches, with no early stop (the
            official ``reward_update``); None: 1000 DMControl, 20 Meta-World (the cpu preset: 50, since
            1000 costs about 13 h of reward training a Walker run on one core); 0: the shared stopping rule.
        mu: Unlabelled pairs per labelled pair in a minibatch.
        loss_weight: Lambda, the weight of the pseudo-label loss.
        margin: Steps stored before and after each queried segment (50 + 2 x 5 = 60 steps before cropping).
        crop_range: Cropped segments keep H - crop_range to H + crop_range steps (45 to 55 for H = 50).
    """

    section: ClassVar[str] = "surf"
    positive: ClassVar[tuple[str, ...]] = ("unlabelled_ratio", "mu")
    unit: ClassVar[tuple[str, ...]] = ("threshold",)
    enabled: bool = False
    threshold: float | None = None
    unlabelled_ratio: int | None = None
    budget_epochs: int | None = None
    mu: int = 4
    loss_weight: float = 1.0
    margin: int = 5
    crop_range: int = 5

    def __post_init__(self) -> None:  # noqa: D105
        super().__post_init__()
        if self.crop_range > self.margin:
            raise ValueError(
                f"surf.crop_range={self.crop_range} exceeds surf.margin={self.margin}: a crop of "
                "H + crop_range steps would not fit the stored segment"
            )


@dataclass(frozen=True)
class RUNEConfig(_Section):
    """RUNE (Liang et al., 2022): the reward ensemble's std as an exploration bonus (the paper's table).

    Attributes:
        enabled: Add beta_t * std(r_hat) to SAC's reward.
        beta_init: beta_0, the bonus weight at step 0.
        decay: rho of beta_t = beta_0 (1 - rho)^t, t in env steps; None: the paper's rho for the task.
    """

    section: ClassVar[str] = "rune"
    unit: ClassVar[tuple[str, ...]] = ("decay",)
    enabled: bool = False
    beta_init: float = 0.05
    decay: float | None = None


@dataclass(frozen=True)
class MRNConfig(_Section):
    """MRN (Liu et al., 2022): the bi-level reward update through a pseudo-updated critic.

    Attributes:
        enabled: Run the bi-level update.
        every: Env steps between bi-level updates; None: the paper's N for the task (1000 on Walker).
        outer_batch: Newest labelled pairs in the outer loss; None: one session's (the official code's).
        outer_weight: Weight of the outer loss (cross-entropy of the critic's preferences).
        while_feedback: Only while feedback is still being asked (the official code); False: the whole run.
    """

    section: ClassVar[str] = "mrn"
    positive: ClassVar[tuple[str, ...]] = ("every", "outer_batch", "outer_weight")
    enabled: bool = False
    every: int | None = None
    outer_batch: int | None = None
    outer_weight: float = 0.1
    while_feedback: bool = True
