"""The description of one task: where it comes from and how long its episodes are."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

Source = Literal["dm_control", "metaworld", "gymnasium_mujoco", "gymnasium_robotics"]
"""The simulator suite a task comes from."""

SOURCES: tuple[Source, ...] = ("dm_control", "metaworld", "gymnasium_mujoco", "gymnasium_robotics")


@dataclass(frozen=True)
class TaskSpec:
    """One task of the suite, as listed by :func:`pbrl_envs.tasks`.

    Example:
        >>> from pbrl_envs import tasks
        >>> spec = tasks()["Walker-walk"]
        >>> spec.source, spec.native_id, spec.episode_length
        ('dm_control', 'walker/walk', 1000)
    """

    name: str
    """The task part of the env id, e.g. ``"Walker-walk"`` in ``PbRL/Walker-walk-mistake0.3-v0``."""
    source: Source
    """The suite that simulates it."""
    native_id: str
    """The task's name in its own suite: ``domain/task`` for dm_control, ``hammer-v3`` for Meta-World,
    the Gymnasium id (``HalfCheetah-v5``, ``FetchPushDense-v4``) otherwise."""
    episode_length: int
    """Steps after which an episode is truncated: the suite's own limit (1000 for dm_control, 500 for
    Meta-World, the registered ``max_episode_steps`` for Gymnasium). Episodes may terminate earlier where
    the suite terminates them (e.g. an unhealthy Gymnasium ``Hopper``)."""
    segment_length: int = 50
    """Default number of steps in a queried segment (the paper's H = 50; 25 for 50-step Fetch episodes)."""
    in_paper: bool = False
    """Whether the RIME paper benchmarks this task (its protocol then comes from the paper's tables)."""
    native_kwargs: tuple[tuple[str, Any], ...] = ()
    """Keyword arguments of the suite's constructor that define the task (e.g. no unhealthy termination)."""
    reward: str | None = None
    """``"module:function"`` of a reward ``f(observation, action) -> float`` that replaces the suite's, or
    ``None`` for the suite's own; ``observation`` is the one the action was taken in."""
    description: str = ""
    """One line on what the task is, for tasks that are not simply the suite's."""
