"""The sections that configure the PEBBLE pipeline, which every variant runs on.

SAC, pre-training, the reward ensemble, the feedback sessions and the run itself. Fields left at
``None`` are resolved from the env by :func:`rime_agent.presets.resolve`; the checks are
:class:`rime_agent.config_checks._Section`'s. :class:`rime_agent.RIMEConfig` holds one of each (and the
classes import from :mod:`rime_agent.config` too).

Example:
    >>> FeedbackConfig(per_session=10).sampling
    'disagreement'
    >>> RewardModelConfig(stop_accuracy=1.5)
    Traceback (most recent call last):
    ...
    ValueError: reward.stop_accuracy must be in [0, 1], got 1.5
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from rime_agent.config_checks import _Section

Sampling = Literal["uniform", "disagreement", "entropy"]
LossName = Literal["ce", "mae", "tce", "label_smoothing"]


@dataclass(frozen=True)
class SACConfig(_Section):
    """The SAC backbone (stable-baselines3 SAC, one gradient step per env step).

    Attributes:
        net_arch: Hidden sizes of actor and critics; None: the paper's (2x1024 DMControl, 3x256 Meta-World).
        learning_rate: Adam learning rate (actor, critics, temperature); None: the paper's per-task value.
        batch_size: SAC minibatch; None: 1024 DMControl, 512 Meta-World.
        buffer_size: Replay capacity; None: the whole run.
        gamma: Discount.
        tau: Target-critic EMA rate.
        init_temperature: Initial entropy temperature (learned, target entropy -|A|).
    """

    section: ClassVar[str] = "sac"
    positive: ClassVar[tuple[str, ...]] = ("learning_rate", "batch_size", "buffer_size", "init_temperature")
    unit: ClassVar[tuple[str, ...]] = ("gamma", "tau")
    net_arch: tuple[int, ...] | None = None
    learning_rate: float | None = None
    batch_size: int | None = None
    buffer_size: int | None = None
    gamma: float = 0.99
    tau: float = 0.005
    init_temperature: float = 0.1


@dataclass(frozen=True)
class PretrainConfig(_Section):
    """Random seed steps, then unsupervised pre-training on the k-NN state-entropy reward.

    Attributes:
        seed_steps: Uniform-random-action steps before any update; None: the env protocol's.
        unsupervised_steps: Steps of entropy pre-training after the seed steps; None: the env protocol's.
        knn_k: The k of the k-nearest-neighbour entropy estimate (the paper's 5).
        knn_chunk: Replay rows per block of the chunked distance computation (bounds memory).
        log_distance: Reward log(distance) as in the paper; False: the raw distance (the official code);
            None: log only with ``warm_start.target paper`` (the paper's equations throughout).
        updates_after_pretraining: SAC gradient steps at the step that ends pre-training, after the
            first feedback session and its relabelling, in place of that step's one (the official
            ``update_after_reset`` with ``reset_update`` 100, in RIME and PEBBLE alike; 1: none extra).
    """

    section: ClassVar[str] = "pretrain"
    positive: ClassVar[tuple[str, ...]] = ("knn_k", "knn_chunk", "updates_after_pretraining")
    seed_steps: int | None = None
    unsupervised_steps: int | None = None
    knn_k: int = 5
    knn_chunk: int = 16384
    log_distance: bool | None = None
    updates_after_pretraining: int = 100


@dataclass(frozen=True)
class RewardModelConfig(_Section):
    """The reward ensemble and how each feedback session trains it.

    Attributes:
        ensemble_size: Members of the ensemble.
        hidden_dim: Units per hidden layer.
        hidden_layers: Hidden LeakyReLU layers per member (output: tanh).
        learning_rate: Adam learning rate (shared by warm start and preference training).
        batch_size: Preference pairs per minibatch.
        max_epochs: Most epochs in one session; None: 50 DMControl, 10 Meta-World (the official scripts').
        min_epochs: Fewest epochs in one session; None: 17 DMControl, 7 Meta-World (the official
            ``least_reward_update`` L of 15 and 5: its rule ``epoch > L`` counts epochs from 0), at most
            max_epochs.
        stop_accuracy: A session stops once training accuracy exceeds this (after min_epochs): 0.98
            (train_RIME.py); PEBBLE's variants 0.97 (train_PEBBLE.py).
        warmup_epochs: Epochs of the learning-rate warm-up, linear from 0 and stepped once per epoch over
            the run (every variant; 0: none); None: as train_RIME.py derives it, int(sessions * L / 3 + 0.5)
            with L = min_epochs - 2 (50 on Walker: 10 sessions, L = 15).
        loss: ce (Bradley-Terry cross-entropy), mae, tce or label_smoothing.
        tce_order: The t of the t-CE loss.
        smoothing: The r of label smoothing.
        relabel_chunk: Transitions per forward pass when relabelling the replay buffer.
        reset_dead_members: An opt-in guard, not the reference: after each epoch re-initialise a member
            that is dead (tanh's slope under 0.01 on more than ``dead_saturated_share`` of the labelled
            steps, or two epochs in a row with its loss within 1e-3 of ln 2) with fresh weights and a
            fresh Adam state; the resets are counted per session (``member_resets``).
        dead_saturated_share: The guard's share of saturated labelled steps that makes a member dead.
    """

    section: ClassVar[str] = "reward"
    positive: ClassVar[tuple[str, ...]] = (
        "ensemble_size", "hidden_dim", "hidden_layers", "learning_rate", "batch_size", "max_epochs",
        "tce_order", "relabel_chunk",
    )  # fmt: skip
    unit: ClassVar[tuple[str, ...]] = ("stop_accuracy", "smoothing", "dead_saturated_share")
    ensemble_size: int = 3
    hidden_dim: int = 256
    hidden_layers: int = 3
    learning_rate: float = 3e-4
    batch_size: int = 128
    max_epochs: int | None = None
    min_epochs: int | None = None
    stop_accuracy: float = 0.98
    warmup_epochs: int | None = None
    loss: LossName = "ce"
    tce_order: int = 4
    smoothing: float = 0.1
    relabel_chunk: int = 65536
    reset_dead_members: bool = False
    dead_saturated_share: float = 0.9


@dataclass(frozen=True)
class FeedbackConfig(_Section):
    """When feedback sessions run and which segment pairs they ask about.

    Attributes:
        total: Labels to ask over the run (>= 0); None: the env's whole budget (it may not exceed it).
        per_session: Labels per session; None: the env protocol's.
        every: Env steps between sessions; None: the env protocol's.
        spread_budget: Budget, every and pre-training by Protocol.scaled(run.total_steps): all asked in time.
        sampling: uniform, disagreement (top ensemble std of 10x candidates) or entropy.
        candidate_factor: Candidate pairs per asked pair for disagreement and entropy sampling.
        first_session_uniform: The first session samples uniformly, whatever `sampling` says.
        recent_episodes: Segments are drawn from the agent's last this many episodes.
    """

    section: ClassVar[str] = "feedback"
    positive: ClassVar[tuple[str, ...]] = ("per_session", "every", "candidate_factor", "recent_episodes")
    total: int | None = None
    per_session: int | None = None
    every: int | None = None
    spread_budget: bool = False
    sampling: Sampling = "disagreement"
    candidate_factor: int = 10
    first_session_uniform: bool = True
    recent_episodes: int = 100


@dataclass(frozen=True)
class RunConfig(_Section):
    """Length, evaluation, logging and checkpoints of a run.

    Attributes:
        total_steps: Env steps of the run; None: the env protocol's.
        eval_every: Env steps between evaluations (0: never); None: the env protocol's.
        eval_episodes: Deterministic episodes per evaluation; None: the env protocol's.
        checkpoint_every: Env steps between checkpoints, taken at the next episode end (0: final only).
        log_every: Env steps between rows of training metrics.
        root: Folder that new run directories are made in.
        progress_bar: Show a progress bar (only when stderr is a terminal).
        tensorboard: Also write TensorBoard event files.
        device: Torch device of SAC and the reward model (cpu, cuda, or auto: cuda when there is one).
        threads: Torch CPU threads; None: one on the cpu device (runs share cores), torch's default on cuda.
    """

    section: ClassVar[str] = "run"
    positive: ClassVar[tuple[str, ...]] = ("total_steps", "eval_episodes", "log_every", "threads")
    total_steps: int | None = None
    eval_every: int | None = None
    eval_episodes: int | None = None
    checkpoint_every: int = 10_000
    log_every: int = 1000
    root: str = "runs"
    progress_bar: bool = True
    tensorboard: bool = True
    device: str = "cpu"
    threads: int | None = None
