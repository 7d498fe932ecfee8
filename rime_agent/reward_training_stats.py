"""What reward training did: one epoch's record (``epochs.csv``) and one session's (``sessions.csv``).

:class:`rime_agent.reward_training.RewardTrainer` makes them; they are importable from there too.

Example:
    >>> import numpy as np
    >>> from rime_agent.reward_training_stats import EpochStats, SessionStats
    >>> epoch = EpochStats(0, 0.5, 0.1, 0.0, 1.0, 3e-4, trusted=8, flipped=2, accuracy=0.9, loss=0.4,
    ...                    batches=1)
    >>> stats = SessionStats(1, 0.9, 0.4, np.ones(10, bool), np.zeros(10, bool), 0.5, 1.0, 0.0, (epoch,))
    >>> stats.tau_lower_first, stats.rho
    (0.5, 0.1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EpochStats:
    """One reward-training epoch: the discriminator's threshold and what it decided (``epochs.csv``)."""

    epoch: int
    """The run-wide epoch ``t`` (from 0), of beta_t and the learning-rate warm-up."""
    tau_lower: float
    """The epoch's tau_lower (NaN without the lower bound)."""
    rho: float
    """The rho in tau_lower (NaN without the discriminator)."""
    uncertainty: float
    """tau_lower's uncertainty term (NaN without the discriminator)."""
    beta: float
    """beta_t (NaN without the discriminator)."""
    learning_rate: float
    """The reward optimiser's learning rate in this epoch."""
    trusted: int
    """Samples trained on with their given label."""
    flipped: int
    """Samples trained on with the flipped label."""
    accuracy: float
    """Training accuracy on the labels trained on (hard labels only; NaN when there were none)."""
    loss: float
    """Mean minibatch loss."""
    batches: int
    """Minibatches trained."""


@dataclass(frozen=True)
class SessionStats:
    """What one session's reward training did (its last epoch, unless noted)."""

    epochs: int
    """Epochs run in this session."""
    accuracy: float
    """Training accuracy of the last epoch on the labels trained on (hard labels only; NaN: none)."""
    loss: float
    """Mean minibatch loss of the last epoch."""
    used: np.ndarray
    """bool ``(N,)``: samples trained on in the last epoch (ADT: kept by member 0)."""
    flipped: np.ndarray
    """bool ``(N,)``: samples trained on with the flipped label."""
    tau_lower: float
    """The last epoch's tau_lower (NaN without the lower bound)."""
    beta: float
    """The last epoch's beta_t (NaN without the discriminator)."""
    drop: float
    """ADT's drop fraction in the last epoch (0 without ADT)."""
    trajectory: tuple[EpochStats, ...] = ()
    """Every epoch of the session, in order."""
    member_resets: int = 0
    """Members the dead-member guard re-initialised in this session (0 without the guard)."""

    @property
    def tau_lower_first(self) -> float:
        """The session's first tau_lower (NaN without epochs or the lower bound)."""
        return self.trajectory[0].tau_lower if self.trajectory else math.nan

    @property
    def rho(self) -> float:
        """The last epoch's rho (NaN without epochs or the discriminator)."""
        return self.trajectory[-1].rho if self.trajectory else math.nan

    @property
    def uncertainty(self) -> float:
        """The last epoch's uncertainty term (NaN without epochs or the discriminator)."""
        return self.trajectory[-1].uncertainty if self.trajectory else math.nan

    @property
    def learning_rate(self) -> float:
        """The last epoch's learning rate (NaN without epochs)."""
        return self.trajectory[-1].learning_rate if self.trajectory else math.nan
