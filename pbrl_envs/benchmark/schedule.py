"""Evaluating an algorithm on schedule without its knowing: a wrapper that watches the training env's steps.

Example:
    >>> import gymnasium as gym, numpy as np, pbrl_envs
    >>> from pbrl_envs import Evaluator
    >>> from pbrl_envs.benchmark.schedule import EvaluationSchedule
    >>> evaluator = Evaluator(gym.make("PbRL/Reacher-oracle-v0", feedback_budget=0), "return", seed=1)
    >>> env = EvaluationSchedule(gym.make("PbRL/Reacher-oracle-v0"), evaluator, every=50, episodes=1)
    >>> env.attach(lambda obs: np.zeros(2, np.float32))
    >>> _ = env.reset(seed=0)
    >>> for _ in range(100):  # two Reacher episodes of 50 steps
    ...     *_, terminated, truncated, _ = env.step(env.action_space.sample())
    ...     if terminated or truncated:
    ...         _ = env.reset()
    >>> env.steps, [step for step, _ in env.curve]
    (100, [50, 100])

Given a :class:`~pbrl_envs.benchmark.heldout.HeldOutMeter`, it also measures the algorithm's learned
reward on held-out pairs after the first step of each feedback session
(:mod:`pbrl_envs.benchmark.heldout`).

Its state (the curve so far, the step count, the evaluation env's run, the run's seconds so far, the
held-out measurements so far) is saved with the algorithm's checkpoints (:func:`pbrl_envs.save_env_state`
finds it in the wrapper chain), so a killed cell continues where its algorithm's last checkpoint stopped.
"""

from __future__ import annotations

import datetime
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_envs.atomic import atomic_path
from pbrl_envs.benchmark.heldout import HeldOutMeter, checked_state
from pbrl_envs.evaluation import Evaluator

STATE_FILE, EVAL_ENV_FILE = "evaluation.json", "evaluation_env.npz"
"""The files of :meth:`EvaluationSchedule.save_wrapper_state` in a checkpoint folder."""

Policy = Callable[[np.ndarray], np.ndarray]


class EvaluationSchedule(gym.Wrapper):
    """Counts the training env's steps and evaluates the attached policy every ``every`` of them.

    The evaluation runs right after the step that completes a multiple of ``every``, on the evaluator's
    own env; the algorithm sees an ordinary env (``unwrapped`` is still the ``PbRLEnv``).

    Args:
        env: The training env.
        evaluator: Runs the deterministic episodes on a separate env instance.
        every: Training steps between evaluations (0: never on schedule).
        episodes: Episodes per evaluation.
        heldout: Measures the learned reward on held-out pairs after each step (``None``: never).
    """

    def __init__(
        self,
        env: gym.Env,
        evaluator: Evaluator,
        every: int,
        episodes: int,
        heldout: HeldOutMeter | None = None,
    ) -> None:
        super().__init__(env)
        self.evaluator, self.every, self.episodes, self.heldout = evaluator, every, episodes, heldout
        self.policy: Policy | None = None
        self.steps = 0
        self.curve: list[tuple[int, float]] = []
        self.eval_seconds = 0.0
        self.seconds_before = 0.0
        """Wall-clock seconds of earlier attempts, up to the checkpoint this one continues."""
        self.resumes: list[dict[str, Any]] = []
        """One ``{"step", "at"}`` per restore from a checkpoint (the step continued from, when)."""
        self.started = utc_now()
        """When the run's first attempt started (ISO 8601, UTC)."""
        self._clock = time.perf_counter()

    def elapsed(self) -> float:
        """Wall-clock seconds of the run: this attempt's, plus the earlier ones' up to their checkpoint."""
        return self.seconds_before + time.perf_counter() - self._clock

    def attach(self, policy: Policy) -> None:
        """The policy to evaluate (the agent's ``predict``); steps before this are not counted."""
        self.policy = policy

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """The env's step; then a held-out measurement and an evaluation, where due."""
        result = self.env.step(action)
        if self.policy is not None:
            self.steps += 1
            if self.heldout is not None:
                self.heldout.after_step(self.steps)
            if self.every and self.steps % self.every == 0:
                self.evaluate_now()
        return result

    def evaluate_now(self) -> float:
        """Evaluate the attached policy at the current step count and append it to :attr:`curve`."""
        if self.policy is None:
            raise RuntimeError("no policy attached; call attach(agent.predict) first")
        start = time.perf_counter()
        value = self.evaluator.evaluate(self.policy, self.episodes)
        self.eval_seconds += time.perf_counter() - start
        self.curve.append((self.steps, value))
        return value

    # ------------------------------------------------------------------------------ checkpoints
    def save_wrapper_state(self, folder: Path) -> None:
        """Write the curve, counters and seconds (``evaluation.json``) and the evaluation env's run."""
        self.evaluator.env.unwrapped.save_state(str(Path(folder) / EVAL_ENV_FILE))
        state = {
            "steps": self.steps, "curve": [[s, v] for s, v in self.curve], "eval_seconds": self.eval_seconds,
            "seconds": self.elapsed(), "resumes": self.resumes, "evaluator_started": self.evaluator.started,
            "started": self.started,
            **({} if self.heldout is None else {"heldout": self.heldout.state_dict()}),
        }  # fmt: skip
        with atomic_path(Path(folder) / STATE_FILE) as temporary:
            temporary.write_text(json.dumps(state) + "\n")

    def load_wrapper_state(self, folder: Path) -> None:
        """Restore :meth:`save_wrapper_state`'s files: all checked first, then applied.

        A checkpoint written before the runner measured held-out pairs has no ``heldout`` state: the
        measurements go on from the restored env's labels, those before it are not in the record.

        Raises:
            ValueError: A file is missing or refused, or a field is missing or of the wrong type; the
                message names the file (and the field).
        """
        path, env_path = Path(folder) / STATE_FILE, Path(folder) / EVAL_ENV_FILE
        state = _read_state(path)
        if self.heldout is not None and "heldout" in state:
            checked_state(state["heldout"], str(path))
        if not env_path.is_file():
            raise ValueError(f"{env_path} is missing: the checkpoint has no evaluation env")
        self.evaluator.env.unwrapped.load_state(str(env_path))  # checks every field before it applies any
        self.steps, self.eval_seconds = state["steps"], state["eval_seconds"]
        self.curve = [(int(s), float(v)) for s, v in state["curve"]]
        self.evaluator.started = state["evaluator_started"]
        self.seconds_before, self.started = state["seconds"], state["started"]
        self._clock = time.perf_counter()
        self.resumes = [*state["resumes"], {"step": self.steps, "at": utc_now()}]
        if self.heldout is not None:
            saved = state.get("heldout") or {"rows": [], "session": None, "seconds": 0.0,
                                             "seen": self.env.unwrapped.feedback_used}  # fmt: skip
            self.heldout.load_state_dict(saved, str(path))


_FIELDS: dict[str, tuple[type, ...]] = {
    "steps": (int,), "curve": (list,), "eval_seconds": (int, float), "seconds": (int, float),
    "resumes": (list,), "evaluator_started": (bool,), "started": (str,),
}  # fmt: skip


def utc_now() -> str:
    """The time now, ISO 8601 in UTC to the second (what records and checkpoints write)."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _read_state(path: Path) -> dict[str, Any]:
    """``evaluation.json``, every field checked (one-line ``ValueError`` naming the file and field)."""
    try:
        state = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path} is missing: the checkpoint has no evaluation state") from None
    except (OSError, ValueError) as error:
        raise ValueError(f"{path} is not a JSON file ({type(error).__name__})") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path} must hold a JSON object, got {type(state).__name__}")
    for name, types in _FIELDS.items():
        value = state.get(name)
        if not isinstance(value, types) or (bool in types) != isinstance(value, bool):
            allowed = " or ".join(t.__name__ for t in types)
            raise ValueError(f"{path}: field {name!r} must be {allowed}, got {value!r}")
    if state["steps"] < 0 or not all(
        isinstance(p, list) and len(p) == 2 and isinstance(p[0], int) and 0 <= p[0] <= state["steps"]
        and isinstance(p[1], (int, float)) and not math.isinf(p[1])
        for p in state["curve"]
    ):  # fmt: skip
        raise ValueError(f"{path}: field 'curve' must be [step, value] pairs with 0 <= step <= steps")
    return state
