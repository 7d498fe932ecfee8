"""Registers ``PbRL/{Task}-{teacher}-v{N}`` for every task x registered teacher, with string entry points."""

from __future__ import annotations

import gymnasium as gym

from pbrl_envs.suites.table import TASKS
from pbrl_envs.teachers.config import PAPER_TEACHER_GRID

REGISTERED_TEACHERS: tuple[str, ...] = (*PAPER_TEACHER_GRID, "human")
"""Every teacher an id is registered for: the scripted grid, and people (``pbrl_envs.human``)."""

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
    """Register every task with every teacher of :data:`REGISTERED_TEACHERS` (scripted grid, ``human``).

    Other teachers are reached with ``gym.make(id, teacher="mistake0.17")``. Episode truncation is done by
    :class:`pbrl_envs.PbRLEnv` itself (at the task's native length), so no ``TimeLimit`` is registered.
    """
    for task in TASKS:
        for teacher in REGISTERED_TEACHERS:
            new_id = env_id(task, teacher)
            if new_id not in gym.registry:
                gym.register(id=new_id, entry_point=ENTRY_POINT, kwargs={"task": task, "teacher": teacher})
