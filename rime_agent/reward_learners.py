"""The reference reward learners of ``pbrl-bench reward``: exactly what the agent's reward learning trains.

Each learner is the reward ensemble and trainer of one rime_agent variant
(:func:`rime_agent.reward_training.build_reward_learner`, :meth:`RewardTrainer.train_session` on a
:class:`rime_agent.preferences.PreferenceDataset` of every label so far), with the config the agent
would resolve for the task: the ``preset`` of the cell (``cpu`` by default) of that variant, with the
cell's labels and sessions (``feedback.total``, ``feedback.per_session``: what depends on them, the
learning-rate warm-up, is derived as for an agent asking them), the learner's own overrides and the
sweep's ``--set`` ones, resolved by :func:`rime_agent.presets.resolve` for the task's protocol. These
are the methods of ``benchmarks/reward_robustness.py``, registered in the entry-point group
``pbrl_envs.reward_learners``:

============== =========================== ====================================================
name           rime_agent variant          reward learning
============== =========================== ====================================================
``pebble``     ``pebble``                  cross-entropy (CE), PEBBLE's training
``rime``       ``rime-no-ws``              RIME's denoising discriminator, official semantics
``rime-paper`` ``rime-no-ws``, paper        the discriminator as the paper's text defines it
``adt``        ``pebble-adt``              adaptive denoising training (drops large losses)
``mae``        ``pebble-mae``              mean absolute error loss
``tce``        ``pebble-tce``              t-CE loss (t = 4)
``ls``         ``pebble-ls``               label smoothing (r = 0.1)
============== =========================== ====================================================

No learner warm-starts (RIME's warm start needs the RL pre-training's states; ``reward_robustness.py``
runs it on the pool's states, a later pass of the track). The selecting learners (``rime``,
``rime-paper``, ``adt``) report ``trusted``/``flipped`` masks of their last session's last epoch
(ADT: the pairs member 0 kept), so the track measures their corruption detection. The torch generator of
the initial weights and minibatches is drawn from the cell's seed, the same for every learner.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

import pbrl_envs
from pbrl_envs import RewardLearnerConfig
from rime_agent.config import RIMEConfig
from rime_agent.preferences import PreferenceDataset
from rime_agent.presets import resolve
from rime_agent.reward_training import SessionStats, build_reward_learner

_WEIGHTS_STREAM = 0x3EA9D
"""Mixed into the cell's seed for the learner's torch generator."""


def rime_config(variant: str, config: RewardLearnerConfig, own: dict[str, Any]) -> RIMEConfig:
    """The resolved config of ``variant`` for the cell: the preset, the labels, ``own`` and the overrides.

    Raises:
        ValueError: An unknown preset or setting, or a schedule the preset refuses (one line).
    """
    settings = {"feedback.total": config.labels, "feedback.per_session": config.per_session, **own,
                **config.overrides}  # fmt: skip
    try:
        preset = RIMEConfig.preset(config.preset, variant).override(settings)
        return resolve(
            preset, pbrl_envs.tasks()[config.task], pbrl_envs.protocol_for(config.task), config.labels
        )
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(f"reward learner {variant} ({config.task}): {error}") from None


class AgentRewardLearner:
    """The reward learning of the rime_agent variant :attr:`variant` with :attr:`own` settings.

    Args:
        config: The track's :class:`pbrl_envs.RewardLearnerConfig`; its ``overrides`` are RIMEConfig
            fields (dotted ``section.field`` keys, e.g. ``reward.max_epochs``).
    """

    variant: ClassVar[str] = "pebble"
    own: ClassVar[dict[str, Any]] = {}
    description: ClassVar[str] = "CE (PEBBLE): the pebble variant's reward learning"

    def __init__(self, config: RewardLearnerConfig) -> None:
        self.config = rime_config(self.variant, config, self.own)
        seed = int(np.random.SeedSequence([config.seed, _WEIGHTS_STREAM]).generate_state(1)[0])
        generator = torch.Generator().manual_seed(seed)
        self.model, self.trainer = build_reward_learner(
            self.config, config.obs_dim, config.act_dim, generator
        )
        self.data = PreferenceDataset(config.segment_length, config.obs_dim, config.act_dim)
        self.stats: SessionStats | None = None

    def fit_session(
        self, obs_a: np.ndarray, act_a: np.ndarray, obs_b: np.ndarray, act_b: np.ndarray, labels: np.ndarray
    ) -> None:
        """Add the session's pairs to every label so far and train one session on them, as the agent does."""
        ids = np.arange(len(self.data), len(self.data) + len(labels))
        self.data.add(obs_a, act_a, obs_b, act_b, np.asarray(labels, np.float32), ids, ids, ids)
        self.stats = self.trainer.train_session(self.data)

    def reward(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """The ensemble-mean reward ``(M,)`` of ``(M, obs_dim)``, ``(M, act_dim)`` transitions."""
        return self.model.predict_rewards(np.asarray(obs, np.float32), np.asarray(act, np.float32))

    def diagnostics(self) -> dict[str, Any]:
        """The variant, its resolved reward settings, epochs run, and the last session's state."""
        r, last = self.config.reward, self.stats
        return {
            "variant": self.variant, "own": dict(self.own), "epochs": self.trainer.epochs,
            "max_epochs": r.max_epochs, "min_epochs": r.min_epochs, "warmup_epochs": r.warmup_epochs,
            "hidden_dim": r.hidden_dim, "loss": r.loss, "semantics": self.config.denoise.semantics,
            "last_accuracy": None if last is None else last.accuracy,
            "tau_lower": None if last is None else last.tau_lower,
        }  # fmt: skip


class SelectingRewardLearner(AgentRewardLearner):
    """A learner that chooses which labels to train on (RIME's discriminator, ADT): it reports the masks."""

    def trusted(self) -> np.ndarray:
        """Bool ``(L,)``: trained on with the label as given in the last epoch of the last session."""
        if self.stats is None:
            return np.zeros(len(self.data), dtype=bool)
        return self.stats.used & ~self.stats.flipped

    def flipped(self) -> np.ndarray:
        """Bool ``(L,)``: trained on with the label flipped in that epoch."""
        if self.stats is None:
            return np.zeros(len(self.data), dtype=bool)
        return self.stats.flipped.copy()


class Pebble(AgentRewardLearner):
    """CE (PEBBLE): the ``pebble`` variant's reward learning, cross-entropy on every label."""

    variant, description = "pebble", "CE (PEBBLE): the pebble variant's reward learning"


class Rime(SelectingRewardLearner):
    """RIME's denoising discriminator, official semantics (the ``rime-no-ws`` variant's reward learning)."""

    variant, description = "rime-no-ws", "RIME's discriminator, official semantics (rime-no-ws)"


class RimePaper(SelectingRewardLearner):
    """RIME's denoising discriminator as the paper's text defines it (``denoise.semantics paper``)."""

    variant, own = "rime-no-ws", {"denoise.semantics": "paper"}
    description = "RIME's discriminator, the paper's semantics (rime-no-ws, denoise.semantics paper)"


class Adt(SelectingRewardLearner):
    """Adaptive denoising training (the ``pebble-adt`` variant's reward learning)."""

    variant, description = "pebble-adt", "ADT: PEBBLE + adaptive denoising training (pebble-adt)"


class Mae(AgentRewardLearner):
    """Mean absolute error loss (the ``pebble-mae`` variant's reward learning)."""

    variant, description = "pebble-mae", "MAE: PEBBLE + mean absolute error loss (pebble-mae)"


class Tce(AgentRewardLearner):
    """t-CE loss, t = 4 (the ``pebble-tce`` variant's reward learning)."""

    variant, description = "pebble-tce", "t-CE: PEBBLE + t-CE loss, t = 4 (pebble-tce)"


class LabelSmoothing(AgentRewardLearner):
    """Label smoothing, r = 0.1 (the ``pebble-ls`` variant's reward learning)."""

    variant, description = "pebble-ls", "LS: PEBBLE + label smoothing, r = 0.1 (pebble-ls)"
