"""What RUNE and MRN do at every step after pre-training, before SAC's update (the agent's side of them).

The functions are handed the agent (:class:`rime_agent.RIME`, which imports this module; nothing here
imports the agent): :class:`Stepping` names the attributes they read and write. The methods themselves
are :mod:`rime_agent.baselines.rune` and :mod:`rime_agent.baselines.mrn`::

    RUNE: the replay buffer's bonus weight beta_t for this step
    MRN: every mrn.every steps, once there are labels (and, by default, while feedback is asked):
        the bi-level update on the newest labelled pairs -> relabel the replay buffer
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from rime_agent.baselines import mrn, rune
from rime_agent.denoise import training_labels

if TYPE_CHECKING:
    from stable_baselines3 import SAC

    from rime_agent.buffer import PbRLReplayBuffer
    from rime_agent.config import RIMEConfig
    from rime_agent.preferences import PreferenceDataset
    from rime_agent.reward_model import RewardEnsemble
    from rime_agent.reward_training import RewardTrainer
    from rime_agent.timing import Timers


class Stepping(Protocol):
    """What of the agent (:class:`rime_agent.RIME`) RUNE's and MRN's steps read and write."""

    config: RIMEConfig
    step: int
    feedback_asked: int
    device: torch.device
    model: SAC
    buffer: PbRLReplayBuffer
    reward_model: RewardEnsemble
    trainer: RewardTrainer
    data: PreferenceDataset
    last_training: tuple[np.ndarray, np.ndarray] | None
    recent: dict[str, list[float]]
    timers: Timers


def baseline_steps(agent: Stepping) -> None:
    """RUNE's bonus weight for this step, and MRN's bi-level update when one is due."""
    cfg = agent.config
    if cfg.rune.enabled:
        agent.buffer.bonus_weight = rune.bonus_weight(agent.step, cfg.rune.beta_init, cfg.rune.decay)
    asking = agent.feedback_asked < cfg.feedback.total or not cfg.mrn.while_feedback
    if cfg.mrn.enabled and agent.step % cfg.mrn.every == 0 and len(agent.data) and asking:
        with agent.timers("mrn"):
            agent.recent.setdefault("train/mrn_outer_loss", []).append(mrn_update(agent))
        with agent.timers("relabel"):
            agent.buffer.relabel()


def mrn_update(agent: Stepping) -> float:
    """MRN's update on the newest labelled pairs (with the discriminator: its trusted, flipped labels).

    Returns:
        The outer loss; NaN (and no update) when the discriminator trusted none of them.
    """
    newest = np.arange(max(0, len(agent.data) - agent.config.mrn.outer_batch), len(agent.data))
    labels = torch.as_tensor(agent.data.labels[newest])
    if agent.last_training is not None and agent.trainer.discriminator.active:
        used, flipped = (torch.as_tensor(mask[newest]) for mask in agent.last_training)
        newest, labels = newest[used.numpy()], training_labels(labels, flipped)[used]
    if len(newest) == 0:
        return math.nan
    first = tuple(torch.as_tensor(a[newest, 0], device=agent.device) for a in agent.data.pairs)
    return mrn.bilevel_update(
        agent.model, agent.reward_model, agent.trainer.optimizer,
        agent.buffer.sample(agent.config.sac.batch_size), first,  # type: ignore[arg-type]
        labels.to(agent.device), agent.config.mrn.outer_weight,
    )  # fmt: skip
