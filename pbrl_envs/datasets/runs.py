"""What a run holds that a dataset is cut from, read from a live env or from a run directory.

A :class:`RunData` is the run's feedback log (every query with its label and, for evaluation, the truth),
its held transitions (the env's history, with how each ended episode ended) and, for pairs whose
transitions the history no longer holds, the agent's own copies of their segments.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.feedback import FeedbackLog
from pbrl_envs.history import History
from pbrl_envs.state import StateFile


@dataclass(frozen=True)
class RunData:
    """One run's queries and transitions.

    Attributes:
        env_id: The env's id.
        teacher: ``"human"`` or the scripted teacher's spec.
        run: The run's name (a run directory's name, a human run's name, or ``teacher-seed-SEED``).
        info: JSON-ready notes of the run (teacher seed, algorithm...).
        segment_length: H.
        log: The feedback log: ``Q`` queries.
        history: The held transitions.
        open_observation: The observation the run's open episode stands at (a live env), which closes
            that episode in a dataset of transitions; ``None`` when unknown (a saved state).
        stored: query id -> ``(obs0, act0, obs1, act1)``, each ``(H, dim)``: segments the agent kept, for
            pairs the history no longer holds.
        labeller: Who answered (a human run's labeller), else ``""``.
    """

    env_id: str
    teacher: str
    run: str
    info: dict[str, Any]
    segment_length: int
    log: FeedbackLog
    history: History
    open_observation: np.ndarray | None = None
    stored: dict[int, tuple[np.ndarray, ...]] = field(default_factory=dict)
    labeller: str = ""

    @property
    def obs_dim(self) -> int:
        """Observation entries."""
        return int(self.history.observations.shape[1])

    @property
    def act_dim(self) -> int:
        """Action entries."""
        return int(self.history.actions.shape[1])

    def held(self, start: int) -> bool:
        """Whether the segment starting at step id ``start`` is still in the history."""
        return self.history.oldest_id <= start <= self.history.num_steps - self.segment_length

    def segment(self, start: int) -> tuple[np.ndarray, np.ndarray]:
        """Observations and actions ``(H, dim)`` of a held segment."""
        found = self.history.segment(start, self.segment_length)
        return found.observations, found.actions


def run_from_env(env: Any, run: str | None = None) -> RunData:
    """The run a live :class:`pbrl_envs.PbRLEnv` (or a wrapper of one) is in.

    Args:
        env: The env.
        run: The run's name in the dataset (default: a human run's name, else ``teacher-seed-SEED``).
    """
    pbrl = env.unwrapped
    human = pbrl.human
    spec_id = env.spec.id if getattr(env, "spec", None) is not None else pbrl.task.name
    return RunData(
        env_id=spec_id,
        teacher=pbrl.teacher_name,
        run=run or (human.run_name if human is not None else f"teacher-seed-{pbrl.teacher_seed}"),
        info={"teacher_seed": str(pbrl.teacher_seed), "segment_length": pbrl.segment_length},
        segment_length=pbrl.segment_length,
        log=pbrl.feedback_log(),
        history=pbrl._history,
        open_observation=None if pbrl._needs_reset else pbrl._observation,
        labeller="" if human is None else (human.config.labeller or ""),
    )


def run_from_dir(run_dir: str | Path) -> RunData:
    """The run a ``rime-train`` run directory (or a ``pbrl-bench`` cell's ``work/``) holds.

    As of its last checkpoint: ``config.json``, ``checkpoint/env.npz`` (the env's saved state) and
    ``checkpoint/preferences.npz`` (the agent's copies of the labelled segments).

    Raises:
        FileNotFoundError: ``run_dir`` is not a run directory with a checkpoint.
        ValueError: The checkpoint does not fit its config.
    """
    run_dir = Path(run_dir)
    config_file, env_file = run_dir / "config.json", run_dir / "checkpoint" / "env.npz"
    for needed in (config_file, env_file):
        if not needed.is_file():
            missing = needed.relative_to(run_dir)
            raise FileNotFoundError(f"{run_dir} is not a run directory with a checkpoint: no {missing}")
    meta = json.loads(config_file.read_text())
    state = StateFile.read(env_file)
    saved = state["history"]
    held, obs_dim = np.asarray(saved["observations"]).shape
    history = History(max(held, 1), obs_dim, np.asarray(saved["actions"]).shape[1])
    history.load_state_dict({k: np.asarray(v) for k, v in saved.items() if k != "physics"})
    segment_length = int(state["segment_length"])
    human = dict((meta.get("env_kwargs") or {}).get("human") or {})
    return RunData(
        env_id=str(meta["env_id"]),
        teacher=str(state["teacher"]),
        run=str(state.get("human_run") or "") or run_dir.name,
        info={
            "teacher_seed": str(state["teacher_seed"]),
            "segment_length": segment_length,
            "algorithm": meta.get("config", {}).get("algo", ""),
            "seed": meta.get("seed"),
        },  # fmt: skip
        segment_length=segment_length,
        log=FeedbackLog.from_state_dict(state["log"]),
        history=history,
        stored=_stored_segments(run_dir / "checkpoint" / "preferences.npz", segment_length),
        labeller=str(human.get("labeller") or ""),
    )


def _stored_segments(path: Path, segment_length: int) -> dict[int, tuple[np.ndarray, ...]]:
    """The agent's labelled pairs by query id, trimmed to the queried ``H`` steps (SURF keeps a margin)."""
    if not path.is_file():
        return {}
    with np.load(path, allow_pickle=False) as data:
        arrays = {key: data[key] for key in ("obs0", "act0", "obs1", "act1", "query_ids")}
    stored_length = arrays["obs0"].shape[1]
    margin = (stored_length - segment_length) // 2
    if stored_length < segment_length or margin * 2 + segment_length != stored_length:
        raise ValueError(
            f"{path}: stored segments of {stored_length} steps do not centre {segment_length}-step ones"
        )
    window = slice(margin, margin + segment_length)
    return {
        int(query): tuple(arrays[name][row, window] for name in ("obs0", "act0", "obs1", "act1"))
        for row, query in enumerate(arrays["query_ids"].tolist())
    }
