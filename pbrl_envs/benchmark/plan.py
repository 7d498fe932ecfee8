"""What a sweep's cells are and share: :class:`Cell`, :class:`RunPlan` and its presets, seeds, protocol.

Every algorithm of a sweep meets the same env (id, teacher, budget), the same teacher noise, the same
evaluation env seeds and the same schedule: they are derived here from the cell and the plan
(:func:`teacher_seed`, :func:`eval_seed`, :func:`cell_protocol`), and
:func:`pbrl_envs.benchmark.cell.run_cell` makes the envs with them. The names import from
:mod:`pbrl_envs.benchmark.cell` too.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pbrl_envs.benchmark.heldout import HELDOUT_PAIRS
from pbrl_envs.env import env_protocol
from pbrl_envs.protocol import Protocol

PRESET_SCHEDULES: Mapping[str, tuple[int | None, int | None, int | None]] = {
    "smoke": (2000, 1000, 2),
    "demo": (9000, 3000, 5),
    "cpu": (120_000, None, None),
    "paper": (None, None, None),
}
"""Each preset's (steps, eval_every, eval_episodes); ``None``: the env's protocol value."""


@dataclass(frozen=True)
class Cell:
    """One run of a sweep.

    Attributes:
        algo: A registered algorithm name or ``module:attr``.
        env_id: A ``PbRL/...`` id.
        seed: The run's seed (the algorithm's seed, and the root of the evaluation env's seed).
    """

    algo: str
    env_id: str
    seed: int

    @property
    def key(self) -> str:
        """The cell's folder name: ``{algo}__{env id with / as _}__seed{seed}``."""
        algo = self.algo.replace(":", "-").replace("/", "_")
        return f"{algo}__{self.env_id.replace('/', '_')}__seed{self.seed}"


@dataclass(frozen=True)
class RunPlan:
    """What every cell of a sweep shares.

    Attributes:
        preset: The size preset passed to each algorithm; it also sets steps and evaluation (see
            :data:`PRESET_SCHEDULES`) unless they are given.
        steps: Env steps per run (``None``: the preset's).
        eval_every: Training steps between evaluations (``None``: the preset's, else the env protocol's).
        eval_episodes: Deterministic episodes per evaluation (``None``: likewise).
        overrides: Per-algorithm settings, ``{algo: {key: value}}``, passed as ``AlgorithmConfig.overrides``.
        env_kwargs: Extra ``gym.make`` keyword arguments of every env (e.g. ``segment_length``).
        threads: Torch threads per cell.
        device: Torch device per cell.
        heldout_pairs: Held-out pairs per measurement of a PbRL algorithm's learned reward
            (:mod:`pbrl_envs.benchmark.heldout`); 0: no measurement.
    """

    preset: str = "cpu"
    steps: int | None = None
    eval_every: int | None = None
    eval_episodes: int | None = None
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    threads: int | None = 1
    device: str = "cpu"
    heldout_pairs: int = HELDOUT_PAIRS

    def __post_init__(self) -> None:
        if self.preset not in PRESET_SCHEDULES:
            raise ValueError(f"unknown preset {self.preset!r}; allowed: {', '.join(PRESET_SCHEDULES)}")
        pairs = self.heldout_pairs
        if isinstance(pairs, bool) or not isinstance(pairs, int) or pairs < 0:
            raise ValueError(f"heldout_pairs must be an int >= 0 (0: no held-out measurement), got {pairs!r}")
        for name in ("steps", "eval_every", "eval_episodes", "threads"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool)
                or not isinstance(value, int)
                or value < (0 if name == "eval_every" else 1)
            ):
                raise ValueError(f"{name} must be a positive int or None, got {value!r}")

    def schedule(self, protocol: Any) -> tuple[int, int, int]:
        """``(steps, eval_every, eval_episodes)`` for an env with ``protocol``."""
        steps, every, episodes = PRESET_SCHEDULES[self.preset]
        return (
            self.steps or steps or protocol.total_steps,
            self.eval_every if self.eval_every is not None else every or protocol.eval_every,
            self.eval_episodes or episodes or protocol.eval_episodes,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return json.loads(json.dumps(dataclasses.asdict(self), default=dict))


def eval_seed(seed: int) -> int:
    """The evaluation env's seed for a cell seed: the same for every algorithm, distinct from ``seed``."""
    return int(np.random.SeedSequence([seed, 0x5EED]).generate_state(1)[0])


def teacher_seed(seed: int) -> int:
    """The training env's ``teacher_seed`` for a cell seed: the same for every algorithm, whatever its resets.

    Example:
        >>> teacher_seed(0) == teacher_seed(0) != teacher_seed(1)
        True
    """
    return int(np.random.SeedSequence([seed, 0x7EAC4E]).generate_state(1)[0])


def cell_protocol(env_id: str, plan: RunPlan, env_kwargs: Mapping[str, Any] | None = None) -> Protocol:
    """The protocol of a cell: ``env_id``'s scaled to the plan's steps, with the plan's evaluation.

    Example:
        >>> p = cell_protocol("PbRL/Walker-walk-mistake0.3-v0", RunPlan(preset="cpu"))
        >>> p.total_steps, p.total_feedback, p.feedback_every, p.eval_every
        (120000, 1000, 10000, 10000)
    """
    base = env_protocol(env_id, **(plan.env_kwargs if env_kwargs is None else env_kwargs))
    steps, every, episodes = plan.schedule(base)
    return dataclasses.replace(base.scaled(steps), eval_every=every, eval_episodes=episodes)
