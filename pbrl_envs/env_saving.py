"""``PbRLEnv``'s save and restore: the run's state dict, its ``.npz`` state files, the preference export.

:class:`SavingMixin` holds :meth:`~SavingMixin.state_dict` and :meth:`~SavingMixin.load_state_dict` (checked
completely first, by :func:`pbrl_envs.run_state.check_run_state`), the state files of
:class:`pbrl_envs.state.StateFile` and :meth:`~SavingMixin.export_preferences`; :class:`pbrl_envs.env.PbRLEnv`
mixes it in. A whole env stack (the wrappers' own state too) is saved by :mod:`pbrl_envs.env_state`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from pbrl_envs.env_queries import RECENT_EPISODES, _pair_keys
from pbrl_envs.run_state import check_run_state
from pbrl_envs.state import StateFile

if TYPE_CHECKING:
    from pbrl_envs.feedback import FeedbackLog
    from pbrl_envs.history import History
    from pbrl_envs.human.teacher import HumanTeacher
    from pbrl_envs.protocol import Protocol
    from pbrl_envs.suites import TaskSpec
    from pbrl_envs.suites.simulator import Simulator
    from pbrl_envs.teachers import ScriptedTeacher


class SavingMixin:
    """The run's save and restore methods of :class:`pbrl_envs.env.PbRLEnv`."""

    # Set by PbRLEnv (its __init__ and its run start) and by QueryMixin, and read or restored here.
    task: TaskSpec
    teacher_name: str
    segment_length: int
    protocol: Protocol
    human: HumanTeacher | None
    teacher_seed: int
    feedback_log: Callable[[], FeedbackLog]
    _sim: Simulator
    _history: History
    _teacher: ScriptedTeacher
    _episode: int
    _episode_return: float
    _episode_length: int
    _recent: deque[tuple[float, int]]
    _feedback_used: int
    _feedback_refused: int
    _log_chunks: list[FeedbackLog]
    _log_cache: FeedbackLog | None
    _answered: dict[tuple[int, int], int]
    _needs_reset: bool
    _observation: np.ndarray | None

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
