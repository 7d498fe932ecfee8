"""One cell of the reward track: one learner, one task, one teacher, one seed; trained, scored, recorded.

A cell reads its task's pool (:mod:`~pbrl_envs.reward_track.pools`; made first if the cache lacks it),
draws its training pairs and held-out pairs and labels them (:mod:`~pbrl_envs.reward_track.sessions`),
builds the learner from a :class:`~pbrl_envs.reward_track.learner.RewardLearnerConfig`, and calls
``fit_session`` once per session with that session's answered pairs, timing each call. After every
session it scores the learner's reward on the held-out pool (:func:`metrics.heldout_scores`); the last
session's scores are the cell's. Then the optional hooks: ``trusted``/``flipped`` masks give the
corruption detection (:func:`metrics.detection`), ``diagnostics`` is kept as given.

The record (``cell_dir/record.json``, written atomically when the cell ends; checked on read by
:mod:`~pbrl_envs.reward_track.records`)::

    track "reward", format, status "finished", cell {learner, task, teacher, seed},
    teacher (canonical spec), eps_mistake, teacher_seed,
    pool {id, content_hash, spec, segments, train_segments, heldout_segments, segment_length},
    labels {asked, given, skipped, corrupted (share of given), sessions, per_session},
    metrics {agreement, agreement_clear, heldout_pairs, clear_pairs, spearman,
             detect_precision, detect_recall, flagged, flip_precision},
    crowd {redundancy, aggregate, pairs, member_accuracy, label_accuracy} (null unless a crowd teaches),
    gap_bins {edges, heldout [{gap_lo, gap_hi, pairs, agreement}], training [{..., corrupted, flagged,
              precision, recall}]} (:func:`metrics.gap_record`),
    sessions [{session, labels, seconds, agreement, agreement_clear, spearman}, ...],
    seconds {total, fit, per_session (mean over the sessions that trained), scoring, cpu (the process's
             CPU seconds: what a loaded machine does not inflate as it does the wall-clock ones)},
    plan, learner_config, diagnostics, started, finished, environment

A cell is cheap, so a killed one is run again from the start (nothing is continued).

Example:
    >>> import tempfile
    >>> plan = RewardPlan(labels=30, per_session=10, heldout_pairs=50, policies=("random", "linear"),
    ...                   episodes=6, cache=tempfile.mkdtemp())
    >>> cell = RewardCell("pbrl_envs.reward_track.cells:ActionSize", "Reacher", "mistake0.3", 0)
    >>> record = run_reward_cell(cell, plan, tempfile.mkdtemp())
    >>> [s["labels"] for s in record["sessions"]], 0.0 <= record["metrics"]["agreement"] <= 1.0
    ([10, 10, 10], True)
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.benchmark.cell import provenance, teacher_seed, write_json
from pbrl_envs.benchmark.schedule import utc_now
from pbrl_envs.reward_track import metrics
from pbrl_envs.reward_track.crowd import crowd_record, session_batch
from pbrl_envs.reward_track.learner import RewardLearnerConfig, build, load_learner, mask
from pbrl_envs.reward_track.pools import DEFAULT_POLICIES, PoolSpec, load_pool
from pbrl_envs.reward_track.sessions import heldout_pairs, parse_teacher, training_pairs

RECORD_FORMAT = "pbrl_envs.reward_record/1"
"""The record's ``format``."""


def default_cache() -> str:
    """Where pools are cached by default: ``$PBRL_ENVS_CACHE``, else ``~/.cache/pbrl_envs``."""
    return os.environ.get("PBRL_ENVS_CACHE") or str(Path("~/.cache/pbrl_envs").expanduser())


@dataclass(frozen=True)
class RewardCell:
    """One run of the reward track.

    Attributes:
        learner: A registered learner name, ``module:attr`` or ``file.py:Class``.
        task: A task of :func:`pbrl_envs.tasks`.
        teacher: A teacher spec (canonical: :attr:`pbrl_envs.TeacherConfig.name`).
        seed: The cell's seed: its pairs, the teacher's noise, the learner's draws.
    """

    learner: str
    task: str
    teacher: str
    seed: int

    @property
    def key(self) -> str:
        """The cell's folder name: ``{learner}__{task}__{teacher}__seed{seed}``."""
        learner = self.learner.replace(":", "-").replace("/", "_")
        return f"{learner}__{self.task}__{self.teacher}__seed{self.seed}"


@dataclass(frozen=True)
class RewardPlan:
    """What every cell of a reward sweep shares.

    Attributes:
        labels: Labels per cell (skipped ones count); with ``budget_steps``, the most a cell asks.
        per_session: Labels per feedback session; unused with ``budget_steps``.
        budget_steps: With a value, each cell asks the RL track's labels instead: those of its task's
            protocol at its teacher's mistake rate, scaled to a run of this many env steps
            (:meth:`pbrl_envs.Protocol.scaled`, as ``feedback.spread_budget`` does; the cpu preset's
            runs are 120,000 steps: 1000 labels in sessions of 100 on Walker-walk at mistake 0.3), so
            that a cell's learner meets the labels and sessions of the RL cell it predicts; at most
            ``labels`` of them (its first sessions: what the RL cell's reward had learned by then).
        heldout_pairs: Held-out pairs scored (fewer where the held-out pool has fewer).
        clear_gap: A held-out pair is clear when its true returns are this many held-out return stds apart.
        policies: The pools' policies (:mod:`~pbrl_envs.reward_track.pools`).
        episodes: Episodes per policy in a pool.
        action_noise: The pools' action noise.
        pool_seed: The pools' seed (one pool per task, shared by every cell seed).
        segment_length: Steps per segment (``None``: the task's).
        preset: The size preset handed to the learners (``RewardLearnerConfig.preset``).
        overrides: Per-learner settings, ``{learner: {key: value}}``.
        settings: Settings of every learner, ``{key: value}``, beneath each one's ``overrides`` (so that
            the sweep files of one grid that run different learners share one plan).
        threads: Torch threads per cell.
        cache: The pool cache's folder.
        snapshots: The folder of the ``sac:STEPS`` snapshots (``None``: ``CACHE/snapshots``). Neither
            folder is part of what a continued sweep's plan must keep: a pool's id holds its snapshots'
            hashes, and every record its pool's content hash.
    """

    labels: int = 2000
    per_session: int = 100
    budget_steps: int | None = None
    heldout_pairs: int = 5000
    clear_gap: float = 0.5
    policies: tuple[str, ...] = DEFAULT_POLICIES
    episodes: int = 6
    action_noise: float = 0.3
    pool_seed: int = 0
    segment_length: int | None = None
    preset: str = "cpu"
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    settings: Mapping[str, Any] = field(default_factory=dict)
    threads: int = 1
    cache: str = field(default_factory=default_cache)
    snapshots: str | None = None

    def __post_init__(self) -> None:
        """Refuse a plan that cannot run, in one line naming the field."""
        object.__setattr__(self, "policies", tuple(self.policies))
        object.__setattr__(self, "cache", str(self.cache))
        if self.snapshots is not None:
            object.__setattr__(self, "snapshots", str(self.snapshots))
        for name, low in (("labels", 1), ("per_session", 1), ("heldout_pairs", 1), ("threads", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
        if not isinstance(self.settings, Mapping):
            raise ValueError(f"settings must be a table of KEY = VALUE, got {self.settings!r}")
        steps = self.budget_steps
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise ValueError(f"budget_steps must be an int >= 1 or None, got {steps!r}")
        gap = self.clear_gap
        if isinstance(gap, bool) or not isinstance(gap, int | float) or not gap >= 0:
            raise ValueError(f"clear_gap must be a number >= 0, got {gap!r}")
        if not isinstance(self.preset, str) or not self.preset:
            raise ValueError(f"preset must be a non-empty string, got {self.preset!r}")
        self.pool_spec("Reacher")  # the pool fields' own checks

    def schedule(self, task: str, eps_mistake: float) -> tuple[int, int]:
        """``(labels, per_session)`` of a cell on ``task`` with a teacher of mistake rate ``eps_mistake``."""
        if self.budget_steps is None:
            return self.labels, self.per_session
        from pbrl_envs import protocol_for

        protocol = protocol_for(task, eps_mistake).scaled(self.budget_steps)
        return min(protocol.total_feedback, self.labels), protocol.feedback_per_session

    def pool_spec(self, task: str) -> PoolSpec:
        """The pool of ``task`` under this plan."""
        return PoolSpec(task, self.policies, self.episodes, self.action_noise, self.pool_seed,
                        self.segment_length)  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return json.loads(json.dumps(dataclasses.asdict(self), default=dict))


def run_reward_cell(
    cell: RewardCell, plan: RewardPlan, cell_dir: str | Path, root: str | None = None
) -> dict[str, Any]:  # fmt: skip
    """Train and score ``cell``; write and return its record (``cell_dir/record.json``).

    ``root`` is the folder a relative ``file.py:Class`` learner is found in (default: the current one).

    Raises:
        ValueError: A bad learner, teacher or pool (one line naming it), or a learner whose ``reward``
            or hooks return the wrong shape or NaN.
    """
    started, start, cpu = utc_now(), time.perf_counter(), time.process_time()
    cell_dir = Path(cell_dir)
    cell_dir.mkdir(parents=True, exist_ok=True)
    factory = load_learner(cell.learner, root)
    teacher = parse_teacher(cell.teacher)
    pool = load_pool(plan.pool_spec(cell.task), plan.cache, plan.snapshots)
    labels, per_session = plan.schedule(cell.task, teacher.eps_mistake)
    pairs = training_pairs(pool, cell.teacher, cell.seed, labels, per_session)
    held = heldout_pairs(pool, cell.seed, plan.heldout_pairs, plan.clear_gap)
    config = RewardLearnerConfig(
        cell.task, int(pool.obs.shape[-1]), int(pool.act.shape[-1]), int(pool.obs.shape[1]), cell.seed,
        labels, per_session, plan.preset, {**plan.settings, **plan.overrides.get(cell.learner, {})},
        plan.threads,
    )  # fmt: skip
    _set_threads(plan.threads)  # the learner's module may have imported torch
    learner = build(factory, cell.learner, config)
    _set_threads(plan.threads)  # or its constructor
    name = repr(cell.learner)
    given: list[np.ndarray] = []
    wrong: list[np.ndarray] = []
    sessions, fit, scoring, scores = [], 0.0, 0.0, {}
    for session in range(1, pairs.sessions + 1):
        rows, given_labels, corrupted_now = session_batch(pairs, session, teacher)  # a crowd's: aggregated?
        seconds = 0.0
        if len(rows):  # a session whose every query was skipped gives the learner nothing
            a, b = pairs.first[rows], pairs.second[rows]
            tick = time.perf_counter()
            learner.fit_session(pool.obs[a], pool.act[a], pool.obs[b], pool.act[b], given_labels.copy())
            seconds = time.perf_counter() - tick
            given.append(rows)
            wrong.append(corrupted_now)
        tick = time.perf_counter()
        scores = metrics.heldout_scores(learner, pool, held, name)
        scoring += time.perf_counter() - tick
        fit += seconds
        sessions.append({"session": session, "labels": int(len(rows)), "seconds": seconds,
                         **{k: scores[k] for k in ("agreement", "agreement_clear", "spearman")}})  # fmt: skip
    seen = np.concatenate(given) if given else np.zeros(0, np.int64)
    corrupted = np.concatenate(wrong) if wrong else np.zeros(0, bool)
    trusted, flipped = (mask(learner, hook, len(seen), name) for hook in ("trusted", "flipped"))
    flagged = ~trusted if trusted is not None else flipped
    found = metrics.detection(flagged, corrupted)
    bins = metrics.gap_record(learner, pool, held, name, pairs.first[seen], pairs.second[seen], corrupted,
                              flagged)  # fmt: skip
    found["flip_precision"] = (
        None if flipped is None or not flipped.any() else float(corrupted[flipped].mean())
    )
    trained = [s["seconds"] for s in sessions if s["labels"]]
    record = {
        "track": "reward", "format": RECORD_FORMAT, "cell": dataclasses.asdict(cell), "status": "finished",
        "teacher": teacher.name, "eps_mistake": teacher.eps_mistake, "teacher_seed": teacher_seed(cell.seed),
        "pool": pool.summary(),
        "labels": {"asked": int(len(pairs.first)), "given": int(len(seen)),
                   "skipped": int(pairs.answer.skipped.sum()),
                   "corrupted": float(corrupted.mean()) if len(seen) else None,
                   "sessions": pairs.sessions, "per_session": per_session},
        "metrics": {**scores, **found}, "gap_bins": bins, "crowd": crowd_record(pairs, teacher),
        "sessions": sessions,
        "seconds": {"total": time.perf_counter() - start, "fit": fit, "scoring": scoring,
                    "cpu": time.process_time() - cpu,
                    "per_session": float(np.mean(trained)) if trained else None},
        "plan": plan.to_dict(), "learner_config": dataclasses.asdict(config),
        "diagnostics": _diagnostics(learner, name), "started": started, "finished": utc_now(),
        "environment": provenance(),
    }  # fmt: skip
    write_json(cell_dir / "record.json", record)
    return record


def _diagnostics(learner: Any, name: str) -> Mapping[str, Any] | None:
    from pbrl_envs.benchmark.algorithm import optional_method

    method = optional_method(learner, "diagnostics")
    found = None if method is None else method()
    if found is not None and not isinstance(found, Mapping):
        raise ValueError(f"reward learner {name}: diagnostics() returned {type(found).__name__}, not a dict")
    return found


def run_reward_cell_safely(
    cell: RewardCell, plan: RewardPlan, cell_dir: str | Path, root: str | None = None
) -> dict[str, Any]:  # fmt: skip
    """:func:`run_reward_cell`, but a crash becomes ``cell_dir/error.json`` (returned), not an exception."""
    cell_dir = Path(cell_dir)
    marker = cell_dir / "running.json"
    try:
        cell_dir.mkdir(parents=True, exist_ok=True)
        write_json(marker, {"pid": os.getpid(), "host": platform.node(), "started": utc_now()})
        record = run_reward_cell(cell, plan, cell_dir, root)
        (cell_dir / "error.json").unlink(missing_ok=True)
        return record
    except Exception as error:  # noqa: BLE001  (any crash of third-party code is recorded, not raised)
        failure = {
            "cell": dataclasses.asdict(cell), "status": "failed", "error": f"{type(error).__name__}: {error}",
            "traceback": traceback.format_exc(), "finished": utc_now(), "environment": provenance(),
        }  # fmt: skip
        write_json(cell_dir / "error.json", failure)
        return failure
    finally:
        marker.unlink(missing_ok=True)


def _set_threads(threads: int) -> None:
    """Torch's threads, where torch is imported: a NumPy learner's cell does not import it."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != threads:
        torch.set_num_threads(threads)


class ActionSize:
    """A reward learner that learns nothing: ``-|a|_1`` (the module's example, and a floor)."""

    def __init__(self, config: RewardLearnerConfig) -> None:
        self.config = config

    def fit_session(self, obs_a: Any, act_a: Any, obs_b: Any, act_b: Any, labels: Any) -> None:
        """Ignore the labels."""

    def reward(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """``-|a|_1`` per transition."""
        return -np.abs(act).sum(axis=1)
