"""``PbRLEnv``: a task whose true reward is hidden, with a scripted teacher behind a budgeted query API."""

from __future__ import annotations

import difflib
import math
import warnings
from collections import deque
from collections.abc import Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any, SupportsFloat

import gymnasium as gym
import numpy as np

from pbrl_envs.feedback import Feedback, FeedbackBudgetExceeded, FeedbackLog
from pbrl_envs.history import History, Segment
from pbrl_envs.protocol import Protocol, protocol_for
from pbrl_envs.registration import ENTRY_POINT, env_id
from pbrl_envs.run_state import check_run_state
from pbrl_envs.state import StateFile
from pbrl_envs.suites import TASKS, TaskSpec
from pbrl_envs.suites.simulator import Simulator, make_simulator
from pbrl_envs.teachers import Labels, ScriptedTeacher, TeacherConfig

if TYPE_CHECKING:
    from pbrl_envs.human.teacher import HumanConfig, HumanTeacher

HUMAN_TEACHER = "human"
"""The teacher name of people labelling in ``pbrl-label serve`` instead of a script."""

RECENT_EPISODES = 10
"""Completed episodes whose mean per-step true reward sets the equal and skip thresholds."""

_TEACHER_STREAM = 0x7EAC4E
"""Mixed with a reset seed to derive the teacher's seed, so sim and teacher draws are independent."""


class PbRLEnv(gym.Env[np.ndarray, np.ndarray]):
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
        teacher: A teacher spec (``"oracle"``, ``"mistake0.3"``, ``"mistake0.1_skip0.1"``) or config, or
            ``"human"``: people label clips of the segments (:mod:`pbrl_envs.human`); the log's rational
            labels then come from the true reward, so a human's error rate can be measured.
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
        teacher: str | TeacherConfig = "oracle",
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
        """The scripted teacher's config (the oracle, which gives the rational labels, for ``human``)."""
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
        self._teacher = ScriptedTeacher(self.teacher_config, seed=teacher_seed)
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

    # ---------------------------------------------------------------------------------- queries
    @property
    def is_pbrl(self) -> bool:
        """False when made with ``reveal_reward=True``: such a run sees the true reward and is not PbRL."""
        return not self.reveal_reward

    @property
    def feedback_left(self) -> int:
        """Labels the run may still ask for."""
        return self.protocol.total_feedback - self._feedback_used

    @property
    def feedback_used(self) -> int:
        """Labels asked for so far in this run (skipped ones included)."""
        return self._feedback_used

    @property
    def feedback_refused(self) -> int:
        """Pairs :meth:`query` refused in this run because they exceeded the budget (never charged)."""
        return self._feedback_refused

    @property
    def num_steps(self) -> int:
        """Transitions taken in this run; the next step id."""
        return self._history.num_steps

    @property
    def oldest_step_id(self) -> int:
        """The oldest step id that can still be queried."""
        return self._history.oldest_id

    def query(self, starts0: Any, starts1: Any) -> Feedback:
        """Ask the teacher which segment of each pair it prefers.

        Each start is the step id of a segment's first transition; the segment's ``segment_length`` steps
        must all have been taken, still be held, and lie inside one episode. The same pair always gets the
        same answer (mirrored when swapped), because the noise is keyed on (teacher seed, pair). Every pair
        costs one unit of budget, skipped ones too. A query that fails charges nothing.

        Raises:
            ValueError: Starts of different lengths, not integers, negative, not taken yet, evicted, or
                crossing an episode boundary; or a query before any step.
            FeedbackBudgetExceeded: More pairs than :attr:`feedback_left`.
        """
        try:
            s0, s1 = self._checked_pairs(starts0, starts1)
        except FeedbackBudgetExceeded as error:
            self._feedback_refused += error.requested
            raise
        length = self.segment_length
        rewards = self._history.rewards
        answer = self._teacher.label(
            rewards[self._history.slots(s0, length)],
            rewards[self._history.slots(s1, length)],
            s0,
            s1,
            self._mean_step_reward(),
        )
        if self.human is not None:
            answer = self._ask_human(s0, s1, answer)
        rows = {
            "starts0": s0,
            "starts1": s1,
            "labels": answer.labels.copy(),
            "rational": answer.rational.copy(),
            "corrupted": answer.corrupted.copy(),
            "skipped": answer.skipped.copy(),
            "flipped": answer.flipped.copy(),
            "equal": answer.equal.copy(),
            "env_step": np.full(len(s0), self._history.num_steps, dtype=np.int64),
        }
        self._reuse_earlier_answers(rows)

        first_id = self._log_size()
        query_ids = np.arange(first_id, first_id + len(s0), dtype=np.int64)
        for i, key in enumerate(_pair_keys(s0, s1)):
            self._answered.setdefault(key, first_id + i)
        self._log_chunks.append(FeedbackLog(**rows))
        self._log_cache = None
        self._feedback_used += len(s0)
        # The caller's own copies: editing them in place leaves the log (and later answers) alone.
        return Feedback(
            labels=rows["labels"].copy(), starts0=s0.copy(), starts1=s1.copy(), query_ids=query_ids
        )

    def check_query(self, starts0: Any, starts1: Any) -> None:
        """Raise exactly the error :meth:`query` would for these pairs, without asking or charging."""
        self._checked_pairs(starts0, starts1)

    def _checked_pairs(self, starts0: Any, starts1: Any) -> tuple[np.ndarray, np.ndarray]:
        s0 = _starts(starts0, "starts0")
        s1 = _starts(starts1, "starts1")
        if len(s0) != len(s1):
            raise ValueError(f"starts0 has {len(s0)} entries but starts1 has {len(s1)}: they must pair up")
        if self._history.num_steps == 0:
            raise ValueError("no step has been taken in this run yet: there are no segments to compare")
        if len(s0) > self.feedback_left:
            raise FeedbackBudgetExceeded(len(s0), self.feedback_left)
        self._history.check_starts(s0, self.segment_length, "starts0")
        self._history.check_starts(s1, self.segment_length, "starts1")
        return s0, s1

    def _ask_human(self, s0: np.ndarray, s1: np.ndarray, oracle: Labels) -> Labels:
        """People's labels for the pairs not answered before (those are reused), against the oracle's."""
        assert self.human is not None
        fresh = np.array([key not in self._answered for key in _pair_keys(s0, s1)], dtype=bool)
        labels = np.full(len(s0), np.nan, dtype=np.float32)
        if fresh.any():
            labels[fresh] = self.human.label(self, s0[fresh], s1[fresh])
        skipped = np.isnan(labels)
        return Labels(
            labels=labels,
            rational=oracle.rational.copy(),
            flipped=np.zeros(len(s0), dtype=bool),
            skipped=skipped,
            equal=labels == 0.5,
            corrupted=~skipped & (labels != oracle.rational),
        )

    def _reuse_earlier_answers(self, rows: dict[str, np.ndarray]) -> None:
        """Give a pair asked before exactly its first answer, even if the equal/skip threshold moved."""
        if not self._answered:
            return
        keys = _pair_keys(rows["starts0"], rows["starts1"])
        hits = [(i, self._answered.get(key)) for i, key in enumerate(keys)]
        hits = [(i, q) for i, q in hits if q is not None]
        if not hits:
            return
        log = self.feedback_log()
        rows_now, earlier = np.array([i for i, _ in hits]), np.array([q for _, q in hits])
        same_order = log.starts0[earlier] == rows["starts0"][rows_now]
        for name in ("labels", "rational"):
            values = getattr(log, name)[earlier]
            rows[name][rows_now] = np.where(
                same_order, values, np.where(np.isnan(values), values, 1 - values)
            )
        for name in ("corrupted", "skipped", "flipped", "equal"):
            rows[name][rows_now] = getattr(log, name)[earlier]

    def _log_size(self) -> int:
        return sum(len(chunk) for chunk in self._log_chunks)

    def _mean_step_reward(self) -> float:
        """Mean true per-step reward over the last completed episodes (the held steps before any ends)."""
        if self._recent:
            return sum(r for r, _ in self._recent) / sum(n for _, n in self._recent)
        held = np.arange(self._history.oldest_id, self._history.num_steps) % self._history.capacity
        return float(self._history.rewards[held].mean())

    def segment(self, start: int) -> Segment:
        """The observations, actions and step ids of the segment starting at ``start``."""
        return self._history.segment(self._held_start(start), self.segment_length)

    def segments(self, starts: Any) -> tuple[np.ndarray, np.ndarray]:
        """The observations and actions of many segments at once, as arrays.

        Args:
            starts: ``(N,)`` step ids, each the first of a held segment of one episode (as :meth:`query`
                checks them; all are checked before any is read).

        Returns:
            float32 observations ``(N, H, obs_dim)`` (each the one its action was taken in) and float32
            actions ``(N, H, act_dim)``, copies.

        Example:
            >>> import gymnasium as gym, pbrl_envs
            >>> env = gym.make("PbRL/Reacher-oracle-v0")
            >>> _ = env.reset(seed=0)
            >>> for _ in range(100):  # two 50-step episodes
            ...     *_, terminated, truncated, info = env.step(env.action_space.sample())
            ...     if terminated or truncated:
            ...         _ = env.reset()
            >>> starts = env.unwrapped.segment_starts()  # H = 25: steps 0..25 and 50..75 start a segment
            >>> len(starts), starts[[0, 25, 26, -1]].tolist(), info["episode_id"]
            (52, [0, 25, 50, 75], 1)
            >>> observations, actions = env.unwrapped.segments(starts[[0, -1]])
            >>> observations.shape, actions.shape
            ((2, 25, 10), (2, 25, 2))
        """
        array = self._held_starts(starts, "starts")
        slots = self._history.slots(array, self.segment_length)
        return self._history.observations[slots], self._history.actions[slots]

    def segment_starts(self) -> np.ndarray:
        """int64 ``(M,)``, ascending: every step id that :meth:`query` accepts as a start right now.

        Those whose ``segment_length`` steps have all been taken, are still held and lie inside one
        episode. It changes with every step (and the history's eviction); ask it when the pairs are drawn.
        """
        return self._history.segment_starts(self.segment_length)

    def _held_start(self, start: int) -> int:
        """``start`` as an int, if it begins a held segment of one episode; else ``ValueError``."""
        return int(self._held_starts([start], "start")[0])

    def _held_starts(self, starts: Any, name: str) -> np.ndarray:
        """``starts`` as int64 ``(N,)``, if each begins a held segment of one episode; else ``ValueError``."""
        array = _starts(starts, name)
        if array.size and self._history.num_steps == 0:
            raise ValueError("no step has been taken in this run yet: there are no segments")
        self._history.check_starts(array, self.segment_length, name)
        return array

    def segment_physics(self, start: int) -> np.ndarray:
        """float64 ``(H, state_dim)``: the physics state of each step of a segment, for rendering it.

        Raises:
            ValueError: The env does not record physics states (``record_physics=False``), or a bad start.
        """
        if self._history.physics is None:
            raise ValueError("this env does not record physics states: make it with record_physics=True")
        slots = self._history.slots(np.array([self._held_start(start)]), self.segment_length)[0]
        return self._history.physics[slots]

    def feedback_log(self) -> FeedbackLog:
        """Every answered query of this run, with the truth behind it. For evaluation only."""
        if self._log_cache is None:
            self._log_cache = FeedbackLog.concatenate(self._log_chunks)
            self._log_chunks = [self._log_cache]
        return self._log_cache

    # ----------------------------------------------------------------------------- save/restore
    def state_dict(self) -> dict[str, Any]:
        """The run's teacher-side state: history, counters, budget, teacher seed, log and sim RNG.

        Restore it into a fresh env of the same id with :meth:`load_state_dict`, then call ``reset()``
        (unseeded) to continue the run: nothing is charged or drawn twice, and step ids carry on.
        """
        log = self.feedback_log()
        return {
            "task": self.task.name,
            "teacher": self.teacher_name,
            "segment_length": self.segment_length,
            "total_feedback": self.protocol.total_feedback,
            "teacher_seed": str(self.teacher_seed),
            "human_run": "" if self.human is None else self.human.run_name,
            "feedback_used": self._feedback_used,
            "feedback_refused": self._feedback_refused,
            "episode": self._episode,
            "recent_returns": np.array([r for r, _ in self._recent], dtype=np.float64),
            "recent_lengths": np.array([n for _, n in self._recent], dtype=np.int64),
            "sim_rng": self._sim.get_rng_state(),
            "history": self._history.state_dict(),
            "log": log.state_dict(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`; the env must have the same task, teacher, segment length and budget.

        Every field is checked first (:func:`pbrl_envs.run_state.check_run_state`), then applied in one
        step: a refused state leaves the env exactly as it was.

        Raises:
            ValueError: A missing or inconsistent field, or the state of another env; the message names
                the field.
        """
        saved = check_run_state(self, state, RECENT_EPISODES)
        self.teacher_seed = saved.teacher.seed
        self._teacher = saved.teacher
        self._history = saved.history
        self._feedback_used = saved.feedback_used
        self._feedback_refused = saved.feedback_refused
        self._episode = saved.episode
        self._episode_return = 0.0
        self._episode_length = 0
        self._recent = deque(saved.recent, maxlen=RECENT_EPISODES)
        self._log_chunks, self._log_cache = [saved.log], saved.log
        self._answered = {}
        for i, key in enumerate(_pair_keys(saved.log.starts0, saved.log.starts1)):
            self._answered.setdefault(key, i)
        self._needs_reset = True
        self._observation = None
        self._sim.apply_rng_state(saved.sim_rng)
        if self.human is not None and saved.human_run:
            self.human.run_name = saved.human_run

    def export_preferences(self, path: str, **options: Any) -> Any:
        """Write this run's answered queries as a preference dataset (the format every teacher shares).

        ``options`` are those of :func:`pbrl_envs.datasets.export_preferences`: ``include_truth`` (the
        evaluation-only rational labels and corrupted flags, off by default), ``minari_root`` (also the
        transitions behind the pairs, as a Minari dataset there), ``dataset_id``, ``episodes``. Returns
        the path written.
        """
        from pbrl_envs.datasets import export_preferences

        return export_preferences(self, path, **options)

    def save_state(self, path: str) -> None:
        """Write :meth:`state_dict` to an ``.npz`` file (no pickle)."""
        StateFile.write(path, self.state_dict())

    def load_state(self, path: str) -> None:
        """Restore a file written by :meth:`save_state`, checked first as in :meth:`load_state_dict`.

        Raises:
            FileNotFoundError: No file at ``path``.
            ValueError: The file is not a state file, or holds a refused state; the message names the file
                (and the field).
        """
        state = StateFile.read(path)
        try:
            self.load_state_dict(state)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None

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


def _teacher_config(teacher: str | TeacherConfig) -> TeacherConfig:
    """The scripted teacher's config (the oracle, which gives the rational labels, for ``human``)."""
    if teacher == HUMAN_TEACHER:
        return TeacherConfig()
    return teacher if isinstance(teacher, TeacherConfig) else TeacherConfig.parse(teacher)


def _protocol(
    task: TaskSpec,
    teacher: TeacherConfig,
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


def _pair_keys(starts0: np.ndarray, starts1: np.ndarray) -> list[tuple[int, int]]:
    """Each pair as (smaller start, larger start): a pair and its swap share one key."""
    return [(min(a, b), max(a, b)) for a, b in zip(starts0.tolist(), starts1.tolist(), strict=True)]


def _starts(values: Any, name: str) -> np.ndarray:
    """Validate query starts: a 1-D sequence of non-negative integers, as int64."""
    array = np.asarray(values)
    if array.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of step ids, got shape {array.shape}")
    if array.size and (array.dtype == bool or not np.issubdtype(array.dtype, np.integer)):
        raise ValueError(
            f"{name} must hold integer step ids, got {array.tolist()[0]!r} (dtype {array.dtype})"
        )
    if array.size and array.dtype.kind == "u" and array.max() > np.iinfo(np.int64).max:
        raise ValueError(f"{name} contains {int(array.max())}, which is beyond any step id")
    array = array.astype(np.int64)
    negative = array < 0
    if negative.any():
        raise ValueError(f"{name} contains {int(array[negative][0])}: step ids are non-negative")
    return array
