"""Registers ``PbRL/{Task}-{teacher}-v{N}`` for every task x registered teacher, with string entry points."""

from __future__ import annotations

import gymnasium as gym

from pbrl_envs.suites.table import TASKS
from pbrl_envs.teachers.config import PAPER_TEACHER_GRID
from pbrl_envs.teachers.crowd import CROWD_TEACHERS

REGISTERED_TEACHERS: tuple[str, ...] = (*PAPER_TEACHER_GRID, *CROWD_TEACHERS, "human")
"""Every teacher an id is registered for: the scripted grid, the crowd presets at ``k`` = 1 and 3
(:data:`pbrl_envs.teachers.CROWD_TEACHERS`), and people (``pbrl_envs.human``)."""

NAMESPACE = "PbRL"
ENV_VERSION = 0
"""Bumped whenever label semantics (teachers, thresholds, tie rules) or a task's definition change."""

ENTRY_POINT = "pbrl_envs.env:PbRLEnv"


def env_id(task: str, teacher: str = "oracle") -> str:
    """The registered id of ``task`` with ``teacher``.

    Example:
        >>> from pbrl_envs import env_id
        >>> env_id("Walker-walk", "mistake0.3")
        'PbRL/Walker-walk-mistake0.3-v0'
    """
    return f"{NAMESPACE}/{task}-{teacher}-v{ENV_VERSION}"


def register_envs() -> None:
    """Register every task with every teacher of :data:`REGISTERED_TEACHERS` (scripted, crowds, ``human``).

    Other teachers are reached with ``gym.make(id, teacher="mistake0.17")``. Episode truncation is done by
    :class:`pbrl_envs.PbRLEnv` itself (at the task's native length), so no ``TimeLimit`` is registered.
    """
    for task in TASKS:
        for teacher in REGISTERED_TEACHERS:
            new_id = env_id(task, teacher)
            if new_id not in gym.registry:
                gym.register(id=new_id, entry_point=ENTRY_POINT, kwargs={"task": task, "teacher": teacher})
