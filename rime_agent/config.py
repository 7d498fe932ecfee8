"""Configuration of a RIME / PEBBLE run: one frozen dataclass per part, validated on construction.

A field left at ``None`` takes its value from the env when the agent is built (the env's
:class:`pbrl_envs.Protocol`, or the paper's per-domain tables, see :mod:`rime_agent.presets`); the
resolved config is what ``config.json`` records. The command line is generated from these classes
(:mod:`rime_agent.cli`), so every field here is a ``--section.field`` option.

This module holds :class:`RIMEConfig` and :data:`SECTIONS`; the sections are grouped by what they
configure: the PEBBLE pipeline in :mod:`rime_agent.config_pebble` (sac, pretrain, reward, feedback, run),
RIME's method in :mod:`rime_agent.config_rime` (denoise, warm_start), the baselines in
:mod:`rime_agent.config_baselines` (surf, rune, mrn), and the checks they share in
:mod:`rime_agent.config_checks`. Every one of their names imports from here too.

Example:
    >>> from rime_agent import RIMEConfig
    >>> cfg = RIMEConfig.preset("cpu").with_algo("pebble").override({"denoise.alpha": 0.4})
    >>> cfg.algo, cfg.warm_start.enabled, cfg.denoise.alpha, cfg.sac.net_arch
    ('pebble', False, 0.4, (256, 256))
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, Literal

from rime_agent.config_baselines import MRNConfig, RUNEConfig, SURFConfig
from rime_agent.config_checks import _checked, _Section
from rime_agent.config_pebble import (
    FeedbackConfig,
    LossName,
    PretrainConfig,
    RewardModelConfig,
    RunConfig,
    SACConfig,
    Sampling,
)
from rime_agent.config_rime import (
    OFFICIAL_RHO_EMA,
    TAU_UPPER,
    DenoiseConfig,
    Semantics,
    WarmStartConfig,
    WarmStartTarget,
    default_rho_ema,
)
from rime_agent.variants import ALGORITHMS, PRESETS

__all__ = [
    "ALGORITHMS",
    "Aggregation",
    "CrowdLabelsConfig",
    "OFFICIAL_RHO_EMA",
    "PRESETS",
    "SECTIONS",
    "TAU_UPPER",
    "DenoiseConfig",
    "FeedbackConfig",
    "LossName",
    "MRNConfig",
    "PretrainConfig",
    "RIMEConfig",
    "RUNEConfig",
    "RewardModelConfig",
    "RunConfig",
    "SACConfig",
    "SURFConfig",
    "Sampling",
    "Semantics",
    "WarmStartConfig",
    "WarmStartTarget",
    "_Section",
    "_checked",
    "default_rho_ema",
]


Aggregation = Literal["none", "majority", "dawid-skene"]
"""How a crowd's several labels of one pair become training labels (:class:`CrowdLabelsConfig`)."""


@dataclass(frozen=True)
class CrowdLabelsConfig(_Section):
    """A crowd teacher's labels (issue 44): several labellers' answers to one pair, and what is trained on.

    Attributes:
        aggregate: k >= 2 labels of a pair: none, majority or dawid-skene (one label a pair, [crowd] extra).
            With a crowd teacher asked with redundancy k >= 2: none trains on each member's label as a
            pair of its own; majority (crowd-kit's majority vote, a tie is 0.5) and dawid-skene
            (crowd-kit's Dawid-Skene, fit on each session's labels) give one label per pair before reward
            training. With one label per pair (k = 1, any single teacher) it changes nothing.
    """

    section: ClassVar[str] = "crowd"
    aggregate: Aggregation = "none"

    def __post_init__(self) -> None:
        """Check the field, and that crowd-kit is installed when an aggregator is asked for.

        Raises:
            ValueError: An aggregator not allowed.
            pbrl_envs.MissingExtra: An aggregator without the ``[crowd]`` extra (one line naming it).
        """
        super().__post_init__()
        if self.aggregate != "none":
            from pbrl_envs import require_extra

            require_extra("crowd", None, f"crowd.aggregate={self.aggregate!r}")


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
    "crowd": CrowdLabelsConfig,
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
        crowd: How a crowd's several labels of one pair are trained on.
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
    crowd: CrowdLabelsConfig = field(default_factory=CrowdLabelsConfig)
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
