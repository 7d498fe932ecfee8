"""``PbRLEnv``'s arguments: the task looked up, the teacher parsed, the protocol resolved, ints checked.

:func:`env_protocol` gives an id's protocol without making the env (it also imports from
:mod:`pbrl_envs.env`).
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_envs.protocol import Protocol, protocol_for
from pbrl_envs.registration import ENTRY_POINT
from pbrl_envs.suites import TASKS, TaskSpec
from pbrl_envs.teachers import CrowdConfig, TeacherConfig, parse_spec

HUMAN_TEACHER = "human"
"""The teacher name of people labelling in ``pbrl-label serve`` instead of a script."""


def _task_spec(task: str) -> TaskSpec:
    if task not in TASKS:
        close = difflib.get_close_matches(str(task), TASKS, n=3)
        hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
        raise ValueError(f"unknown task {task!r}.{hint} pbrl_envs.tasks() lists all {len(TASKS)} tasks.")
    return TASKS[task]


def env_protocol(env_id: str, **make_kwargs: Any) -> Protocol:
    """The protocol ``gym.make(env_id, **make_kwargs).unwrapped.protocol`` has, without making the env.

    Example:
        >>> from pbrl_envs.env import env_protocol
        >>> env_protocol("PbRL/Walker-walk-mistake0.3-v0", feedback_budget=42).total_feedback
        42

    Raises:
        ValueError: If ``env_id`` is not a ``PbRL/...`` id, or for bad keyword arguments.
    """
    spec = gym.spec(env_id)
    if spec.entry_point != ENTRY_POINT:
        raise ValueError(f"{env_id!r} is not a PbRL/... env (its entry point is {spec.entry_point!r})")
    kwargs = {**spec.kwargs, **make_kwargs}
    return _protocol(
        _task_spec(kwargs["task"]),
        _teacher_config(kwargs.get("teacher", "oracle")),
        kwargs.get("protocol"),
        kwargs.get("feedback_budget"),
    )


def _teacher_config(teacher: str | TeacherConfig | CrowdConfig) -> TeacherConfig | CrowdConfig:
    """The scripted teacher's or crowd's config; for ``human`` the oracle, which gives the rational labels."""
    if teacher == HUMAN_TEACHER:
        return TeacherConfig()
    return parse_spec(teacher)


def _protocol(
    task: TaskSpec,
    teacher: TeacherConfig | CrowdConfig,
    protocol: Protocol | Mapping[str, Any] | None,
    feedback_budget: int | None,
) -> Protocol:
    base = protocol_for(task, teacher.eps_mistake)
    if isinstance(protocol, Protocol):
        base = protocol
    elif protocol is not None:
        unknown = set(protocol) - set(base.__dataclass_fields__)
        if unknown:
            raise ValueError(
                f"unknown protocol fields {sorted(unknown)}; allowed: {sorted(base.__dataclass_fields__)}"
            )
        base = replace(base, **protocol)
    if feedback_budget is not None:
        base = replace(base, total_feedback=_nonnegative_int(feedback_budget, "feedback_budget"))
    _nonnegative_int(base.total_feedback, "total_feedback")
    return base


def _nonnegative_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative int, got {value!r}")
    return int(value)


def _positive_int(value: Any, name: str) -> int:
    if _nonnegative_int(value, name) == 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return int(value)
