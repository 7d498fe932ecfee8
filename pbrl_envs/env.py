"""``PbRLEnv``: a task whose true reward is hidden, with a scripted teacher behind a budgeted query API.

This module holds the env's stepping core: its construction, runs and episodes, ``step``, rendering.
The segment and query API is :class:`pbrl_envs.env_queries.QueryMixin`, saving and restoring a run
:class:`pbrl_envs.env_saving.SavingMixin`, and the checks of the constructor's arguments (with
:func:`env_protocol`) live in :mod:`pbrl_envs.env_config`; their public names import from here too.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, SupportsFloat

import gymnasium as gym
import numpy as np

from pbrl_envs.env_config import (
    HUMAN_TEACHER,
    _nonnegative_int,
    _positive_int,
    _protocol,
    _task_spec,
    _teacher_config,
    env_protocol,
)
from pbrl_envs.env_queries import RECENT_EPISODES, QueryMixin
from pbrl_envs.env_saving import SavingMixin
from pbrl_envs.feedback import FeedbackLog
from pbrl_envs.history import History
from pbrl_envs.protocol import Protocol
from pbrl_envs.registration import env_id
from pbrl_envs.suites import TaskSpec
from pbrl_envs.suites.simulator import Simulator, make_simulator
from pbrl_envs.teachers import CrowdConfig, TeacherConfig, make_teacher

if TYPE_CHECKING:
    from pbrl_envs.human.teacher import HumanConfig, HumanTeacher

__all__ = ["HUMAN_TEACHER", "RECENT_EPISODES", "PbRLEnv", "env_protocol"]

_TEACHER_STREAM = 0x7EAC4E
"""Mixed with a reset seed to derive the teacher's seed, so sim and teacher draws are independent."""


class PbRLEnv(QueryMixin, SavingMixin, gym.Env[np.ndarray, np.ndarray]):
    """A preference-based RL env: the reward is hidden, preferences come from a budgeted teacher.

    Made by ``gym.make("PbRL/{Task}-{teacher}-v0", **overrides)``; ``env.unwrapped`` is this class.
    ``step`` returns reward ``0.0`` (unless ``reveal_reward=True``), ``info["step_id"]`` names each
    transition, ``info["episode_id"]`` counts the run's episodes from 0 (a segment lies inside one), and
    ``info["true_episode"] = {"r": true return, "l": length}`` closes each episode (for logging and
    evaluation only; not ``"episode"``, which Gymnasium's ``RecordEpisodeStatistics`` and SB3's ``Monitor``
    write themselves). Segments of ``segment_length`` steps inside one episode, named by their
    first step id, are compared by :meth:`query`, which charges the feedback budget.

    Runs and seeds: ``reset(seed=s)`` starts a *new run*: step ids restart at 0, the history and the
    feedback log are cleared, the budget is refilled and the teacher is reseeded from ``s`` (unless
    ``teacher_seed`` was given). That is what makes two runs with one seed identical, and what Gymnasium's
    checker expects. ``reset()`` without a seed starts the next episode of the same run. Seed once, at the
    start; a seeded reset that throws away answered queries warns.

    Args:
        task: A task name from :func:`pbrl_envs.tasks`, e.g. ``"Walker-walk"``.
        teacher: A teacher spec (``"oracle"``, ``"mistake0.3"``, ``"mistake0.1_skip0.1"``) or config, a
            crowd (``"crowdmixed_k3"``, a :class:`pbrl_envs.CrowdConfig`: each pair labelled by ``k``
            members, each label charged), or ``"human"``: people label clips of the segments
            (:mod:`pbrl_envs.human`); the log's rational labels then come from the true reward, so a
            human's error rate can be measured.
        segment_length: Steps per queried segment (default: the task's, 50 for the paper's tasks).
        episode_length: Truncate episodes earlier than the task's native length. Use this rather than
            ``gym.make(max_episode_steps=...)``, whose ``TimeLimit`` would end episodes behind the env's back.
        feedback_budget: Labels the run may ask for (default: the protocol's total feedback).
        history_capacity: Transitions kept for queries; older step ids are refused.
        teacher_seed: Fixes the teacher's noise regardless of the reset seed.
        reveal_reward: Return the true reward from ``step``: only for the SAC upper bound, which is not PbRL.
        render_mode: ``"rgb_array"`` or ``None``.
        sim_kwargs: Keyword arguments for the suite's own constructor.
        human: The human teacher's settings (:class:`pbrl_envs.human.HumanConfig` or a mapping of its
            fields, e.g. ``{"label_dir": "labels", "labeller": "alice"}``); only with ``teacher="human"``.
        record_physics: Record every step's physics state, so that segments can be rendered later
            (:meth:`segment_physics`); on by default with the human teacher.

    Example:
        >>> import gymnasium as gym, pbrl_envs
        >>> env = gym.make("PbRL/Walker-walk-mistake0.3-v0")
        >>> obs, info = env.reset(seed=0)
        >>> for _ in range(1000):
        ...     obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> reward, truncated, info["step_id"], sorted(info["true_episode"])
        (0.0, True, 999, ['l', 'r'])
        >>> pbrl = env.unwrapped
        >>> feedback = pbrl.query([0, 100, 200], [500, 600, 700])
        >>> pbrl.feedback_left
        997
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        task: str,
        teacher: str | TeacherConfig | CrowdConfig = "oracle",
        *,
        segment_length: int | None = None,
        episode_length: int | None = None,
        feedback_budget: int | None = None,
        history_capacity: int = 100_000,
        teacher_seed: int | None = None,
        reveal_reward: bool = False,
        render_mode: str | None = None,
        protocol: Protocol | Mapping[str, Any] | None = None,
        sim_kwargs: Mapping[str, Any] | None = None,
        human: HumanConfig | Mapping[str, Any] | None = None,
        record_physics: bool | None = None,
    ) -> None:
        self.task: TaskSpec = _task_spec(task)
        is_human = teacher == HUMAN_TEACHER
        if human is not None and not is_human:
            raise ValueError(f"human= settings need teacher='human', not teacher={teacher!r}")
        self.teacher_config = _teacher_config(teacher)
        """The scripted teacher's or crowd's config (the oracle, which gives the rational labels, for
        ``human``)."""
        self.episode_length = _positive_int(
            self.task.episode_length if episode_length is None else episode_length, "episode_length"
        )
        """Steps after which an episode is truncated."""
        if self.episode_length > self.task.episode_length:
            raise ValueError(
                f"episode_length={self.episode_length} exceeds {self.task.name}'s native length "
                f"({self.task.episode_length}); only shorter episodes are possible"
            )
        self.segment_length = _positive_int(
            self.task.segment_length if segment_length is None else segment_length, "segment_length"
        )
        if self.segment_length > self.episode_length:
            raise ValueError(
                f"segment_length={self.segment_length} is longer than {self.task.name}'s episodes "
                f"({self.episode_length} steps)"
            )
        if not isinstance(history_capacity, bool) and isinstance(history_capacity, (int, np.integer)):
            if 0 < history_capacity < self.segment_length:
                raise ValueError(
                    f"history_capacity={history_capacity} cannot hold one segment of {self.segment_length} "
                    "steps: every query would fail"
                )
        self.protocol = _protocol(self.task, self.teacher_config, protocol, feedback_budget)
        if teacher_seed is not None:
            _nonnegative_int(teacher_seed, "teacher_seed")
        self._fixed_teacher_seed = teacher_seed
        self.reveal_reward = bool(reveal_reward)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not one of {self.metadata['render_modes']}")
        self.render_mode = render_mode

        self._sim: Simulator = make_simulator(self.task, render_mode=render_mode, **dict(sim_kwargs or {}))
        self.observation_space = self._sim.observation_space
        self.action_space = self._sim.action_space
        self._action_shape = self.action_space.shape
        self._record_physics = is_human if record_physics is None else bool(record_physics)
        physics_dim = len(self._sim.physics_state()) if self._record_physics else 0
        self._history = History(
            history_capacity, self.observation_space.shape[0], self.action_space.shape[0], physics_dim
        )
        self.human: HumanTeacher | None = None
        """The human teacher, when ``teacher="human"``."""
        if is_human:
            from pbrl_envs.human.teacher import HumanConfig, HumanTeacher

            self.human = HumanTeacher(HumanConfig.coerce(human), env_id(self.task.name, HUMAN_TEACHER))
        self.pending_call: tuple[str, tuple[Any, ...]] | None = None
        """A method call queued by :func:`pbrl_envs.call_each` for vector envs."""
        self._start_run(teacher_seed_from=None)

    # ----------------------------------------------------------------------------------------- runs
    def _start_run(self, teacher_seed_from: int | None) -> None:
        if self._fixed_teacher_seed is not None:
            teacher_seed = self._fixed_teacher_seed
        elif teacher_seed_from is not None:
            teacher_seed = int(
                np.random.SeedSequence([teacher_seed_from, _TEACHER_STREAM]).generate_state(1)[0]
            )
        else:
            teacher_seed = int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
        self._teacher = make_teacher(self.teacher_config, seed=teacher_seed)
        self.teacher_seed = teacher_seed
        """The seed the teacher's noise is keyed on in this run."""
        self._history.restart()
        self._episode = -1
        self._episode_return = 0.0
        self._episode_length = 0
        self._recent = deque(maxlen=RECENT_EPISODES)
        self._feedback_used = 0
        self._feedback_refused = 0
        self._log_chunks: list[FeedbackLog] = []
        self._log_cache: FeedbackLog | None = FeedbackLog.empty()
        self._answered: dict[tuple[int, int], int] = {}
        self._needs_reset = True
        self._observation: np.ndarray | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; with a seed, start a new run (see the class docstring)."""
        super().reset(seed=seed)
        observation = self._sim.reset(seed)  # first: if the simulator refuses the seed, the run is kept
        if seed is not None:
            if self._feedback_used:
                warnings.warn(
                    f"reset(seed={seed}) starts a new run: {self._feedback_used} answered queries, the "
                    "history and the budget are discarded. Seed only the first reset of a run.",
                    stacklevel=2,
                )
            self._start_run(teacher_seed_from=seed)
        self._observation = observation
        self._episode += 1
        self._episode_return = 0.0
        self._episode_length = 0
        self._needs_reset = False
        return self._observation, {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Take one step; the reward is 0.0 unless ``reveal_reward=True``."""
        if self._needs_reset:
            raise RuntimeError("the episode has ended (or never started): call reset() before step()")
        if type(action) is not np.ndarray or action.dtype != np.float32:
            action = np.asarray(action, dtype=np.float32)
        if action.shape != self._action_shape:
            raise ValueError(f"action has shape {action.shape}, the action space needs {self._action_shape}")
        # A float64 sum of float32 values cannot overflow, so it is finite exactly when every entry is.
        if not math.isfinite(action.sum(dtype=np.float64)):
            raise ValueError(f"action must be finite, got {action.tolist()}")
        physics = self._sim.physics_state() if self._record_physics else None
        observation, reward, terminated, success = self._sim.step(action)
        step_id = self._history.append(self._observation, action, reward, self._episode, physics)
        self._observation = observation
        self._episode_return += reward
        self._episode_length += 1
        truncated = not terminated and self._episode_length >= self.episode_length
        info: dict[str, Any] = {"step_id": step_id, "episode_id": self._episode}
        if self._sim.reports_success:
            info["is_success"] = success
        if terminated or truncated:
            info["true_episode"] = {"r": self._episode_return, "l": self._episode_length}
            self._recent.append((self._episode_return, self._episode_length))
            self._history.end_episode(self._episode, observation, terminated)
            self._needs_reset = True
        return observation, (reward if self.reveal_reward else 0.0), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The current frame as an RGB array, when made with ``render_mode="rgb_array"``."""
        return self._sim.render()

    def close(self) -> None:
        """Release the simulator (and the human teacher's renderer)."""
        if self.human is not None:
            self.human.close()
        self._sim.close()

    @property
    def simulator(self) -> Simulator:
        """The suite adapter behind this env (its MuJoCo model and camera; for rendering clips)."""
        return self._sim

    @property
    def teacher_name(self) -> str:
        """``"human"``, or the scripted teacher's canonical spec (e.g. ``"mistake0.3"``)."""
        return HUMAN_TEACHER if self.human is not None else self.teacher_config.name

    @property
    def is_pbrl(self) -> bool:
        """False when made with ``reveal_reward=True``: such a run sees the true reward and is not PbRL."""
        return not self.reveal_reward

    def run_pending_call(self) -> Any:
        """Run and clear the call queued in :attr:`pending_call` (the vector-env helpers use this)."""
        if self.pending_call is None:
            return None
        name, args = self.pending_call
        self.pending_call = None
        if name not in _VECTOR_CALLABLE:
            raise ValueError(
                f"{name!r} cannot be called through call_each; allowed: {sorted(_VECTOR_CALLABLE)}"
            )
        return getattr(self, name)(*args)


_VECTOR_CALLABLE = frozenset(
    {
        "query",
        "check_query",
        "segment",
        "segments",
        "segment_starts",
        "feedback_log",
        "state_dict",
        "load_state_dict",
        "save_state",
        "load_state",
    }
)
