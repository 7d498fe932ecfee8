"""Configuration of a RIME / PEBBLE run: one frozen dataclass per part, validated on construction.

A field left at ``None`` takes its value from the env when the agent is built (the env's
:class:`pbrl_envs.Protocol`, or the paper's per-domain tables, see :mod:`rime_agent.presets`); the
resolved config is what ``config.json`` records. The command line is generated from these classes
(:mod:`rime_agent.cli`), so every field here is a ``--section.field`` option.

Example:
    >>> from rime_agent import RIMEConfig
    >>> cfg = RIMEConfig.preset("cpu").with_algo("pebble").override({"denoise.alpha": 0.4})
    >>> cfg.algo, cfg.warm_start.enabled, cfg.denoise.alpha, cfg.sac.net_arch
    ('pebble', False, 0.4, (256, 256))
"""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, Literal

from rime_agent.variants import ALGORITHMS, PRESETS

Sampling = Literal["uniform", "disagreement", "entropy"]
LossName = Literal["ce", "mae", "tce", "label_smoothing"]
Semantics = Literal["official", "paper"]
"""The discriminator's semantics (:mod:`rime_agent.denoise`)."""
WarmStartTarget = Literal["official", "paper"]
"""What the warm start regresses, and how (:mod:`rime_agent.warm_start`)."""
OFFICIAL_RHO_EMA = 0.9
"""The official KL statistics' EMA (``RunningMeanStd(mode='fixed', lr=0.1)``): the old value's weight."""


def default_rho_ema(semantics: Semantics) -> float:
    """``denoise.rho_ema`` when left ``None``: 0.9 official, 0 paper (the last epoch's maximum)."""
    return OFFICIAL_RHO_EMA if semantics == "official" else 0.0

TAU_UPPER = 3.0 * math.log(10.0)
"""The paper's upper bound on the KL divergence, above which a label is flipped."""


class _Section:
    """Type and range checks shared by the config sections (a mixin, not a base with behaviour)."""

    section: ClassVar[str] = ""
    positive: ClassVar[tuple[str, ...]] = ()
    unit: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        """Check every field's type and range; store ints given for floats as floats.

        Raises:
            ValueError: Naming the field, the bad value and what is allowed.
        """
        hints = typing.get_type_hints(type(self))
        for f in fields(self):  # type: ignore[arg-type]
            value = _checked(f"{self.section}.{f.name}", getattr(self, f.name), hints[f.name])
            object.__setattr__(self, f.name, value)
            if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            name = f"{self.section}.{f.name}"
            alternative = " (or None for the default)" if "None" in str(hints[f.name]) else ""
            if f.name in self.positive and not value > 0:
                raise ValueError(f"{name} must be positive{alternative}, got {value!r}")
            if f.name in self.unit and not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
            if not value >= 0:
                raise ValueError(f"{name} must be non-negative{alternative}, got {value!r}")


def _checked(name: str, value: Any, hint: Any) -> Any:
    """``value`` if it matches the type ``hint`` (ints widened to float, lists to tuples), else raise."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if value is None:
        if type(None) in options:
            return None
        raise ValueError(f"{name} may not be None")
    for option in (o for o in options if o is not type(None)):
        if typing.get_origin(option) is Literal:
            if value in typing.get_args(option):
                return value
            raise ValueError(
                f"{name}={value!r} is not allowed; allowed: {', '.join(typing.get_args(option))}"
            )
        if option is bool and isinstance(value, bool):
            return value
        if option is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if option is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            return float(value)
        if option is str and isinstance(value, str):
            return value
        if typing.get_origin(option) is tuple and isinstance(value, (tuple, list)):
            if not value or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value):
                raise ValueError(f"{name} must be a non-empty list of positive ints, got {value!r}")
            return tuple(value)
    allowed = " or ".join(getattr(o, "__name__", str(o)) for o in options)
    raise ValueError(f"{name} must be {allowed}, got {value!r} ({type(value).__name__})")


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


SECTIONS: dict[str, type] = {
    "sac": SACConfig,
    "pretrain": PretrainConfig,
    "reward": RewardModelConfig,
    "feedback": FeedbackConfig,
    "denoise": DenoiseConfig,
    "warm_start": WarmStartConfig,
    "surf": SURFConfig,
    "rune": RUNEConfig,
    "mrn": MRNConfig,
    "run": RunConfig,
}
"""Each config section's class by its field name in :class:`RIMEConfig` (and ``--section.`` prefix)."""


@dataclass(frozen=True)
class RIMEConfig:
    """Everything a run is configured by.

    Attributes:
        algo: The variant's name (a key of :data:`rime_agent.ALGORITHMS`); set by :meth:`with_algo`.
        preset_name: The preset it started from.
        sac: The SAC backbone.
        pretrain: Seed steps and unsupervised pre-training.
        reward: The reward ensemble and its training.
        feedback: Feedback sessions and query selection.
        denoise: The denoising discriminator (and ADT).
        warm_start: The reward-model warm start.
        surf: SURF's semi-supervised learning and cropping (off unless the variant is SURF).
        rune: RUNE's exploration bonus (off unless the variant is RUNE).
        mrn: MRN's bi-level update (off unless the variant is MRN).
        run: Length, evaluation, logging and checkpoints.

    Example:
        >>> from rime_agent import RIMEConfig
        >>> RIMEConfig.preset("smoke").run.total_steps
        2000
    """

    algo: str = "rime"
    preset_name: str = "paper"
    sac: SACConfig = field(default_factory=SACConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    reward: RewardModelConfig = field(default_factory=RewardModelConfig)
    feedback: FeedbackConfig = field(default_factory=FeedbackConfig)
    denoise: DenoiseConfig = field(default_factory=DenoiseConfig)
    warm_start: WarmStartConfig = field(default_factory=WarmStartConfig)
    surf: SURFConfig = field(default_factory=SURFConfig)
    rune: RUNEConfig = field(default_factory=RUNEConfig)
    mrn: MRNConfig = field(default_factory=MRNConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self) -> None:
        """Check the algorithm name and that each section has its class.

        Raises:
            ValueError: For an unknown algorithm.
        """
        if self.algo not in ALGORITHMS:
            raise ValueError(f"unknown algo {self.algo!r}; allowed: {', '.join(ALGORITHMS)}")
        for name, cls in SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")

    @classmethod
    def preset(cls, name: str, algo: str = "rime") -> RIMEConfig:
        """The named preset (``paper``, ``cpu``, ``demo``, ``smoke``) for ``algo``.

        Raises:
            ValueError: For an unknown preset or algorithm, naming what is allowed.
        """
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
        return cls(preset_name=name).override(PRESETS[name]).with_algo(algo)

    def with_algo(self, algo: str) -> RIMEConfig:
        """This config with the switches of the named variant (see :mod:`rime_agent.variants`)."""
        if algo not in ALGORITHMS:
            raise ValueError(f"unknown algo {algo!r}; allowed: {', '.join(ALGORITHMS)}")
        return replace(self.override(ALGORITHMS[algo].overrides), algo=algo)

    def override(self, updates: Mapping[str, Any]) -> RIMEConfig:
        """This config with ``{"section.field": value}`` replaced (values are validated).

        Raises:
            ValueError: For an unknown section or field, listing the allowed ones.
        """
        grouped: dict[str, dict[str, Any]] = {}
        for key, value in updates.items():
            section, _, name = key.partition(".")
            if section not in SECTIONS:
                raise ValueError(f"unknown config section in {key!r}; allowed: {', '.join(SECTIONS)}")
            allowed = [f.name for f in fields(SECTIONS[section])]
            if name not in allowed:
                raise ValueError(f"unknown field {key!r}; {section} has: {', '.join(allowed)}")
            grouped.setdefault(section, {})[name] = value
        return replace(self, **{s: replace(getattr(self, s), **kw) for s, kw in grouped.items()})

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists)."""
        out: dict[str, Any] = {"algo": self.algo, "preset_name": self.preset_name}
        for name in SECTIONS:
            section = getattr(self, name)
            out[name] = {
                f.name: list(v) if isinstance(v := getattr(section, f.name), tuple) else v
                for f in fields(section)
            }
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RIMEConfig:
        """Rebuild a config from :meth:`to_dict` (e.g. a run's ``config.json``)."""
        sections = {name: SECTIONS[name](**data.get(name, {})) for name in SECTIONS}
        return cls(algo=data.get("algo", "rime"), preset_name=data.get("preset_name", "paper"), **sections)
