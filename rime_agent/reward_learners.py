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

``rime-ws`` and ``rime-ws-paper`` (``rime_agent.reward_learners:RimeWarmStart`` and
``:RimeWarmStartPaper``) are full RIME, the ``rime`` variant: before their first session they run RIME's
warm start (:func:`rime_agent.pool_warm_start.warm_start_on_segments`, the agent's ``WarmStart`` and
``StateEntropyReward``) on the states of the first session's segments, which stand for the agent's
pre-training buffer (1000 labels in sessions of 100 give 10,000 states, the cpu preset's 1000 + 9000
pre-training steps on Meta-World), with the official target or the paper's; ``warm_start_calls``
pre-training calls (default :data:`WARM_START_CALLS`, what ``benchmarks/results/reward_robustness_metaworld``
ran: the preset's 9000 cost 11 CPU minutes a run). The selecting learners (``rime``,
``rime-paper``, ``adt``) report ``trusted``/``flipped`` masks of their last session's last epoch
(ADT: the pairs member 0 kept), so the track measures their corruption detection. The torch generator of
the initial weights and minibatches is drawn from the cell's seed, the same for every learner.

Two settings of the track's own, besides the RIMEConfig fields (``--set LEARNER:KEY=VALUE``):
``mixed_precision`` (``false``, the default; ``true``; ``auto``: on where the CPU has bf16 matmuls) trains
in bf16 with float32 weights (:mod:`rime_agent.reward_mixed_precision`: a third of the time on a CPU with
bf16 matmuls, scored in float32; never the default, as a CPU without them runs bf16 several times slower and
a default would make a cell's numbers depend on the machine), and ``warm_start_calls`` (the warm-started
learners).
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
from rime_agent.reward_mixed_precision import bf16_matmuls, mixed_precision_
from rime_agent.reward_training import SessionStats, build_reward_learner

_WEIGHTS_STREAM, _WARM_STREAM = 0x3EA9D, 0x3EA9E
"""Mixed into the cell's seed for the learner's torch generator and the warm start's draws."""
TRACK_SETTINGS = {"mixed_precision": False, "warm_start_calls": 1000}
"""The track's own learner settings (not RIMEConfig fields) and their defaults."""
WARM_START_CALLS = TRACK_SETTINGS["warm_start_calls"]
"""Warm-start calls of ``rime-ws`` unless ``warm_start_calls`` says otherwise."""


def track_settings(config: RewardLearnerConfig) -> dict[str, Any]:
    """The track's own settings of ``config.overrides`` with their defaults, checked (one line if bad)."""
    found = {**TRACK_SETTINGS, **{k: v for k, v in config.overrides.items() if k in TRACK_SETTINGS}}
    mixed = found["mixed_precision"]
    if mixed not in ("auto", True, False):
        raise ValueError(f"mixed_precision must be auto, true or false, got {mixed!r}")
    calls = found["warm_start_calls"]
    if isinstance(calls, bool) or not isinstance(calls, int) or calls < 1:
        raise ValueError(f"warm_start_calls must be an int >= 1, got {calls!r}")
    found["mixed_precision"] = bf16_matmuls() if mixed == "auto" else mixed
    return found


def rime_config(variant: str, config: RewardLearnerConfig, own: dict[str, Any]) -> RIMEConfig:
    """The resolved config of ``variant`` for the cell: the preset, the labels, ``own`` and the overrides.

    Raises:
        ValueError: An unknown preset or setting, or a schedule the preset refuses (one line).
    """
    given = {k: v for k, v in config.overrides.items() if k not in TRACK_SETTINGS}
    settings = {"feedback.total": config.labels, "feedback.per_session": config.per_session, **own,
                **given}  # fmt: skip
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
        self.settings = track_settings(config)
        self.config = rime_config(self.variant, config, self.own)
        self.seed = config.seed
        seed = int(np.random.SeedSequence([config.seed, _WEIGHTS_STREAM]).generate_state(1)[0])
        generator = torch.Generator().manual_seed(seed)
        self.model, self.trainer = build_reward_learner(
            self.config, config.obs_dim, config.act_dim, generator
        )
        if self.settings["mixed_precision"]:
            mixed_precision_(self.model)
        self.data = PreferenceDataset(config.segment_length, config.obs_dim, config.act_dim)
        self.stats: SessionStats | None = None
        self.warm: dict[str, float] | None = None
        self.segments = DistinctSegments()
        if self.trainer.discriminator.active:  # the discriminator's judging pass: each distinct segment once
            self.model.pair_logits = self._pair_logits  # type: ignore[method-assign]

    def fit_session(
        self, obs_a: np.ndarray, act_a: np.ndarray, obs_b: np.ndarray, act_b: np.ndarray, labels: np.ndarray
    ) -> None:
        """Add the session's pairs to every label so far and train one session on them, as the agent does."""
        if self.config.warm_start.enabled and self.warm is None:
            self._warm_start(np.concatenate([obs_a, obs_b]), np.concatenate([act_a, act_b]))
        self.segments.add(obs_a, act_a, obs_b, act_b)
        ids = np.arange(len(self.data), len(self.data) + len(labels))
        self.data.add(obs_a, act_a, obs_b, act_b, np.asarray(labels, np.float32), ids, ids, ids)
        self.stats = self.trainer.train_session(self.data)

    @torch.no_grad()
    def _pair_logits(self, pairs: tuple[np.ndarray, ...], chunk: int = 32) -> torch.Tensor:
        """:meth:`RewardEnsemble.pair_logits` of every label so far from each distinct segment's returns.

        The judging pass scores all ``N`` pairs every epoch, ``2N`` segment forwards; a track's pool holds a
        few hundred training segments, each in many pairs, so the same logits cost ``U << 2N`` forwards.
        Other pairs go to the ensemble's own method.
        """
        first, second = self.segments.pairs
        if len(pairs[0]) != len(first):
            return type(self.model).pair_logits(self.model, pairs, chunk)
        obs, act = self.segments.arrays()
        device = self.model.device
        returns = torch.cat([
            self.model.segment_returns(torch.as_tensor(obs[i : i + 2 * chunk], device=device),
                                       torch.as_tensor(act[i : i + 2 * chunk], device=device))
            for i in range(0, len(obs), 2 * chunk)
        ], dim=1).cpu()  # fmt: skip
        return returns[:, second] - returns[:, first]

    def _warm_start(self, obs: np.ndarray, act: np.ndarray) -> None:
        """RIME's warm start on the first session's distinct segments, before their labels train anything."""
        from rime_agent.pool_warm_start import warm_start_on_segments

        _, first = np.unique(obs.reshape(len(obs), -1), axis=0, return_index=True)
        obs, act = obs[np.sort(first)], act[np.sort(first)]  # a segment in two pairs is one in the buffer
        seeds = np.random.SeedSequence([self.seed, _WARM_STREAM]).spawn(2)
        self.warm = warm_start_on_segments(
            obs, act, self.config, self.trainer, self.settings["warm_start_calls"], seeds
        )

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
            "mixed_precision": bool(self.settings["mixed_precision"]), "warm_start": self.warm,
        }  # fmt: skip


class DistinctSegments:
    """The distinct segments of the labels so far (by their bytes) and each label's two, in order."""

    def __init__(self) -> None:
        self.index: dict[bytes, int] = {}
        self.obs: list[np.ndarray] = []
        self.act: list[np.ndarray] = []
        self.first: list[int] = []
        self.second: list[int] = []
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None

    def _id(self, obs: np.ndarray, act: np.ndarray) -> int:
        key = obs.tobytes() + act.tobytes()
        found = self.index.get(key)
        if found is None:
            found = self.index[key] = len(self.obs)
            self.obs.append(obs)
            self.act.append(act)
            self._arrays = None
        return found

    def add(self, obs_a: np.ndarray, act_a: np.ndarray, obs_b: np.ndarray, act_b: np.ndarray) -> None:
        """A session's pairs, ``(N, H, dim)`` each."""
        for i in range(len(obs_a)):
            self.first.append(self._id(np.ascontiguousarray(obs_a[i], np.float32),
                                       np.ascontiguousarray(act_a[i], np.float32)))  # fmt: skip
            self.second.append(self._id(np.ascontiguousarray(obs_b[i], np.float32),
                                        np.ascontiguousarray(act_b[i], np.float32)))  # fmt: skip

    @property
    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """int64 ``(N,)`` twice: each label's first and second segment among the distinct ones."""
        return np.asarray(self.first, np.int64), np.asarray(self.second, np.int64)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The distinct segments, ``(U, H, obs_dim)`` and ``(U, H, act_dim)`` float32."""
        if self._arrays is None:
            self._arrays = (np.stack(self.obs), np.stack(self.act))
        return self._arrays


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


class RimeNoFirstSessionFlips(SelectingRewardLearner):
    """RIME's discriminator, official semantics, that does not flip labels in the first session."""

    variant, own = "rime-no-ws", {"denoise.first_session_flips": False}
    description = "RIME's discriminator, official, no first-session flips (rime-no-ws)"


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


class RimeWarmStart(SelectingRewardLearner):
    """Full RIME (the ``rime`` variant): the official warm start on the first session's states, then RIME."""

    variant = "rime"
    description = "RIME + warm start (official target) on the first session's states (rime)"


class RimeWarmStartPaper(SelectingRewardLearner):
    """Full RIME with the paper's warm-start target (``warm_start.target paper``)."""

    variant, own = "rime", {"warm_start.target": "paper"}
    description = "RIME + warm start (the paper's target) on the first session's states (rime)"
