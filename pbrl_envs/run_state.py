"""Checking a saved :meth:`pbrl_envs.PbRLEnv.state_dict` completely before any of it is applied.

:func:`check_run_state` turns a state dict (from :meth:`~pbrl_envs.PbRLEnv.state_dict` or a state file)
into a :class:`RunState` whose every field has been checked against the env it is loaded into and
against the other fields: the budget used is what the log holds, the log's segments were taken before
they were asked about, the history holds what ``num_steps`` claims, the simulator's RNG state fits the
simulator. A refused state raises a ``ValueError`` naming the field, and the env was not touched.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from pbrl_envs.feedback import FeedbackLog
from pbrl_envs.history import History
from pbrl_envs.state import saved_array, saved_field, saved_int
from pbrl_envs.teachers import CrowdConfig, CrowdTeacher, ScriptedTeacher, make_teacher

if TYPE_CHECKING:
    from pbrl_envs.env import PbRLEnv

_LABEL_VALUES = (0.0, 0.5, 1.0)
"""Every answered label is one of these (a skip is NaN)."""


@dataclass(frozen=True)
class RunState:
    """A checked saved run, ready to be applied to the env it was checked against.

    Attributes:
        teacher: The run's scripted teacher (or crowd), rebuilt from its saved seed.
        feedback_used: Labels charged (equals ``len(log)``).
        feedback_refused: Labels refused for exceeding the budget (0 in state files older than the count).
        episode: The current episode's index (-1 before the first reset).
        recent: ``(true return, length)`` of the last completed episodes, oldest first.
        history: A fresh history holding the saved transitions.
        log: The feedback log, ``feedback_used`` rows.
        sim_rng: The simulator RNG state, decoded and checked (:meth:`Simulator.checked_rng_state`).
        human_run: The human teacher's run name, or ``""``.
    """

    teacher: ScriptedTeacher | CrowdTeacher
    feedback_used: int
    feedback_refused: int
    episode: int
    recent: tuple[tuple[float, int], ...]
    history: History
    log: FeedbackLog
    sim_rng: Any
    human_run: str


def check_run_state(env: PbRLEnv, state: Any, recent_episodes: int) -> RunState:
    """Check ``state`` (a :meth:`PbRLEnv.state_dict`) against ``env`` without changing ``env``.

    Raises:
        ValueError: A missing field, a field of the wrong type or shape, or a value inconsistent with the
            env (task, teacher, segment length, budget, shapes) or with the other fields; the message names
            the field.
    """
    for key, mine in (
        ("task", env.task.name),
        ("teacher", env.teacher_name),
        ("segment_length", env.segment_length),
        ("total_feedback", env.protocol.total_feedback),
    ):
        saved = saved_field(state, key)
        if (saved.item() if isinstance(saved, np.ndarray) else saved) != mine:
            raise ValueError(f"saved state has {key}={saved!r}, this env has {key}={mine!r}")
    teacher = make_teacher(env.teacher_config, seed=_teacher_seed(saved_field(state, "teacher_seed")))
    history = env._history.empty_like()
    history.load_state_dict(saved_field(state, "history"))
    episode = saved_int(saved_field(state, "episode"), "episode", low=-1)
    if history.num_steps and episode < int(history.episodes[(history.num_steps - 1) % history.capacity]):
        raise ValueError(f"saved state field 'episode' is {episode}, before the history's last episode")
    log = _checked_log(saved_field(state, "log"), history.num_steps, env.segment_length)
    _check_labellers(log, env.teacher_config)
    feedback_used = saved_int(
        saved_field(state, "feedback_used"), "feedback_used", low=0, high=env.protocol.total_feedback
    )
    if feedback_used != len(log):
        raise ValueError(
            f"saved state field 'feedback_used' is {feedback_used}, but the log holds {len(log)} answers "
            "(every answer is charged once)"
        )
    refused = state.get("feedback_refused", 0)  # absent from older state files
    feedback_refused = saved_int(refused, "feedback_refused", low=0)
    recent = _checked_recent(state, recent_episodes)
    sim_rng = env._sim.checked_rng_state(saved_field(state, "sim_rng"))
    human_run = state.get("human_run", "")
    human_run = human_run.item() if isinstance(human_run, np.ndarray) else human_run
    if not isinstance(human_run, str):
        raise ValueError(f"saved state field 'human_run' must be a string, got {human_run!r}")
    return RunState(
        teacher, feedback_used, feedback_refused, episode, recent, history, log, sim_rng, human_run
    )


def _teacher_seed(value: Any) -> int:
    text = str(value.item() if isinstance(value, np.ndarray) else value)
    if not text.isdigit():
        raise ValueError(f"saved state field 'teacher_seed' must be a non-negative int, got {value!r}")
    return int(text)


def _checked_log(state: Any, num_steps: int, segment_length: int) -> FeedbackLog:
    names = [f.name for f in fields(FeedbackLog)]
    kinds = {"starts0": "i", "starts1": "i", "env_step": "i", "labels": "f", "rational": "f"}
    arrays = {}
    for name in names:
        if name == "labeller":  # who answered: absent from older state files (then "")
            arrays[name] = _checked_labeller(state)
            continue
        value = np.asarray(saved_field(state, name, "log/"))
        kind = kinds.get(name, "b")
        if kind == "f":  # labels may be NaN (skipped): check the set of values instead of finiteness
            finite = np.where(np.isnan(value), 0.0, value) if value.dtype.kind == "f" else value
            saved_array(finite, f"log/{name}", "f")
        else:
            saved_array(value, f"log/{name}", kind)
        arrays[name] = value
    if arrays["labeller"] is None:
        arrays["labeller"] = np.full(len(arrays["labels"]), "", dtype=str)
    lengths = {name: len(array) for name, array in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"saved state fields log/* hold different numbers of answers: {lengths}")
    log = FeedbackLog.from_state_dict(arrays)
    env_step = log.env_step
    if len(log) and (env_step.max() > num_steps or (np.diff(env_step) < 0).any()):
        raise ValueError(
            f"saved state field 'log/env_step' must be non-decreasing and at most history/num_steps "
            f"({num_steps})"
        )
    for name in ("starts0", "starts1"):
        starts = getattr(log, name)
        if len(log) and (starts.min() < 0 or (starts > env_step - segment_length).any()):
            raise ValueError(
                f"saved state field 'log/{name}' names segments that were not taken when they were asked "
                f"about (each start must lie in 0..log/env_step - {segment_length})"
            )
    for name in ("labels", "rational"):
        values = getattr(log, name)
        answered = values[~np.isnan(values)]
        if not np.isin(answered, _LABEL_VALUES).all():
            bad = answered[~np.isin(answered, _LABEL_VALUES)][0]
            raise ValueError(
                f"saved state field 'log/{name}' holds {float(bad):g}; allowed: 0, 0.5, 1 or NaN"
            )
    if (np.isnan(log.labels) != log.skipped).any():
        raise ValueError("saved state fields 'log/skipped' and 'log/labels' disagree (a skip is a NaN label)")
    return log


def _checked_labeller(state: Any) -> np.ndarray | None:
    """The log's labeller ids, checked to be strings; ``None`` when the state predates them."""
    if not isinstance(state, Mapping) or "labeller" not in state:
        return None
    value = np.asarray(state["labeller"])
    if value.ndim != 1 or (len(value) and value.dtype.kind != "U"):
        raise ValueError(
            f"saved state field 'log/labeller' must be a 1-D array of strings, got {value.dtype} "
            f"of shape {value.shape}"
        )
    return value.astype(str)


def _check_labellers(log: FeedbackLog, teacher: Any) -> None:
    """A crowd's log names only its members; a pair's labels are ``k`` side by side."""
    if not isinstance(teacher, CrowdConfig):
        return
    unknown = sorted(set(log.labeller.tolist()) - set(teacher.labellers))
    if unknown:
        raise ValueError(
            f"saved state field 'log/labeller' names {unknown[0]!r}, not a member of crowd {teacher.name} "
            f"({', '.join(teacher.labellers)})"
        )
    if len(log) % teacher.redundancy:
        raise ValueError(
            f"saved state field 'log/labels' holds {len(log)} labels, not a multiple of the crowd's "
            f"k={teacher.redundancy}"
        )


def _checked_recent(state: Mapping[str, Any], most: int) -> tuple[tuple[float, int], ...]:
    returns = saved_array(saved_field(state, "recent_returns"), "recent_returns", "f")
    lengths = saved_array(saved_field(state, "recent_lengths"), "recent_lengths", "i")
    if len(returns) != len(lengths) or len(returns) > most:
        raise ValueError(
            f"saved state fields 'recent_returns' and 'recent_lengths' hold {len(returns)} and "
            f"{len(lengths)} episodes; they must pair up, at most {most}"
        )
    if len(lengths) and lengths.min() < 1:
        raise ValueError("saved state field 'recent_lengths' holds an episode of no steps")
    return tuple(zip(returns.astype(float).tolist(), lengths.astype(int).tolist(), strict=True))
