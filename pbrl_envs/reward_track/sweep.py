"""A reward sweep: learners x tasks x teachers x seeds under one :class:`RewardPlan`, resumable, local or Ray.

The RL track's conventions and backends (:mod:`pbrl_envs.benchmark.sweep`, whose process pool and Ray
tasks run this track's cells too): the output folder holds ``sweep.json`` (``track = "reward"``, the
grid, the plan and the folder relative ``file.py:Class`` learners are found in) and ``cells/{key}/`` per
cell, with ``record.json`` once the cell finished or ``error.json`` if it crashed. Running the same sweep
again skips finished cells, skips failed ones unless ``retry_failed``, and runs the rest from the start,
including cells whose ``record.json`` is not a good record (kept as ``record.json.invalid``). The grid may
grow between runs; the plan may not change, except for ``cache`` and ``snapshots`` (where pools and
snapshots are kept, not what they are: a pool's id holds its snapshots' hashes, a record its pool's
content hash).

Every task's pool is made (or read and checked) here, before any cell runs, so cells never race to make
one and a damaged cache stops the sweep with one line before it starts.

Example:
    >>> import tempfile
    >>> plan = RewardPlan(labels=20, per_session=10, heldout_pairs=20, policies=("random", "linear"),
    ...                   episodes=3, cache=tempfile.mkdtemp())
    >>> sweep = RewardSweep(["pbrl_envs.reward_track.cells:ActionSize"], ["Reacher"], ["mistake0.30"], [0],
    ...                     plan)
    >>> [cell.key for cell in sweep.cells]
    ['pbrl_envs.reward_track.cells-ActionSize__Reacher__mistake0.3__seed0']
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pbrl_envs.benchmark.cell import write_json
from pbrl_envs.benchmark.sweep import BACKENDS, Progress, SweepSummary, _run_local, _run_ray, read_definition
from pbrl_envs.reward_track.cells import RewardCell, RewardPlan, run_reward_cell_safely
from pbrl_envs.reward_track.learner import load_learner
from pbrl_envs.reward_track.pools import load_pool
from pbrl_envs.reward_track.records import cell_state
from pbrl_envs.reward_track.sessions import parse_teacher

UNCHECKED_PLAN_FIELDS = ("cache", "snapshots")
"""Plan fields a continued sweep may change."""
GRID = ("learners", "tasks", "teachers", "seeds", "plan")
"""The keys of a reward-track ``sweep.json`` besides ``track`` and ``root``."""


@dataclass(frozen=True)
class RewardSweep:
    """The grid and the plan.

    Attributes:
        learners: Learner names (registered, ``module:attr`` or ``file.py:Class``).
        tasks: Task names of :func:`pbrl_envs.tasks`.
        teachers: Teacher specs; each is kept by its canonical name (``mistake0.30`` is ``mistake0.3``).
        seeds: Seeds.
        plan: What every cell shares.
        root: The folder relative ``file.py:Class`` learners are found in (default: the current one).
    """

    learners: Sequence[str]
    tasks: Sequence[str]
    teachers: Sequence[str]
    seeds: Sequence[int]
    plan: RewardPlan = field(default_factory=RewardPlan)
    root: str | None = None

    def __post_init__(self) -> None:
        """Refuse an unknown learner, task or teacher before anything runs (one line naming it)."""
        from pbrl_envs.suites import TASKS

        object.__setattr__(self, "root", str(Path(self.root or os.getcwd()).resolve()))
        for name in ("learners", "tasks", "teachers", "seeds"):
            if not getattr(self, name):
                raise ValueError(f"a reward sweep needs at least one of {name}")
        for learner in self.learners:
            load_learner(learner, self.root)
        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown:
            raise ValueError(f"unknown task(s) {unknown}; see pbrl_envs.tasks() (e.g. Walker-walk, Hammer)")
        canonical = [parse_teacher(t).name for t in self.teachers]
        object.__setattr__(self, "teachers", list(dict.fromkeys(canonical)))
        unknown = sorted(set(self.plan.overrides) - set(self.learners))
        if unknown:
            raise ValueError(
                f"settings for {unknown[0]!r}, which is not among the learners {list(self.learners)}"
            )

    @property
    def cells(self) -> list[RewardCell]:
        """Every cell: task-major, then teacher, then seed, then learner (a seed's learners side by side)."""
        return grid(self.learners, self.tasks, self.teachers, self.seeds)

    def run(
        self, out: str | Path, backend: str = "local", workers: int | None = None, retry_failed: bool = False,
        ray_address: str | None = None, cpus_per_cell: float = 1.0, progress: bool = True,
    ) -> SweepSummary:  # fmt: skip
        """Make the pools, then run every cell not yet finished; returns the counts.

        Args:
            out: The sweep's folder (made if missing).
            backend: ``local`` (a fresh process per cell) or ``ray`` (a Ray task per cell).
            workers: Parallel cells of the local backend (default: the CPU count over the cell's threads).
            retry_failed: Also rerun the cells whose last attempt crashed.
            ray_address: The Ray cluster to join (default: start a local Ray instance).
            cpus_per_cell: Ray's ``num_cpus`` of each cell.
            progress: Show the progress display on stderr.

        Raises:
            ValueError: An unknown backend, an ``out`` that holds another plan or an RL sweep, or a
                damaged pool cache.
        """
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
        out = Path(out)
        self._write_definition(out)
        for task in self.tasks:
            load_pool(self.plan.pool_spec(task), self.plan.cache, self.plan.snapshots)
        summary, todo = SweepSummary(), []
        for cell in self.cells:
            state = cell_state(out, cell)
            if state == "finished" or (state == "failed" and not retry_failed):
                summary.skipped += 1
                if state == "failed":
                    error = json.loads((out / "cells" / cell.key / "error.json").read_text())["error"]
                    summary.errors[cell.key] = error
                continue
            if state == "invalid":
                record = out / "cells" / cell.key / "record.json"
                record.replace(record.with_name("record.json.invalid"))
            todo.append(cell)
        if not todo:
            return summary
        display = Progress(len(todo), enabled=progress)
        if backend == "local":
            results = _run_local(
                todo, self.plan, out, self.root, display, workers, worker=run_reward_cell_safely
            )
        else:
            results = _run_ray(todo, self.plan, out, self.root, display, ray_address, cpus_per_cell, 0.0,
                               worker=run_reward_cell_safely)  # fmt: skip
        for cell, result in results:
            finished = result.get("status") == "finished"
            if finished:
                summary.finished += 1
                summary.errors.pop(cell.key, None)
            else:
                summary.failed += 1
                summary.errors[cell.key] = result.get("error", "unknown error")
            display.done(failed=not finished, key=cell.key)
        display.close()
        return summary

    def _write_definition(self, out: Path) -> None:
        path = out / "sweep.json"
        plan = self.plan.to_dict()
        grid_now = {"learners": list(self.learners), "tasks": list(self.tasks),
                    "teachers": list(self.teachers), "seeds": list(self.seeds)}  # fmt: skip
        old = read_definition(out)
        if old is not None:
            if old.get("track") != "reward":
                raise ValueError(f"{out} holds an RL-track sweep (pbrl-bench run); use another --out")
            read_definition(out, GRID)
            changed = sorted(
                k for k in plan if k not in UNCHECKED_PLAN_FIELDS and old["plan"].get(k) != plan[k]
            )
            if changed:
                raise ValueError(
                    f"{out} holds a reward sweep with another plan (differs in {changed}); use another --out"
                )
            grid_now = {k: list(dict.fromkeys([*old[k], *v])) for k, v in grid_now.items()}
        (out / "cells").mkdir(parents=True, exist_ok=True)
        write_json(path, {"track": "reward", **grid_now, "plan": plan, "root": self.root})


def grid(
    learners: Sequence[str], tasks: Sequence[str], teachers: Sequence[str], seeds: Sequence[int]
) -> list[RewardCell]:
    """Every cell of the grid, task-major, then teacher, then seed, then learner."""
    return [RewardCell(lr, task, t, s) for task in tasks for t in teachers for s in seeds for lr in learners]


def recorded_cells(out: str | Path) -> list[RewardCell]:
    """The cells of the reward sweep in ``out/sweep.json``; nothing is imported, no learner loaded.

    Raises:
        FileNotFoundError: ``out`` holds no sweep.
        ValueError: ``out`` holds an RL-track sweep.
    """
    definition = read_definition(out)
    if definition is None:
        raise FileNotFoundError(f"{out} holds no sweep (no sweep.json)")
    if definition.get("track") != "reward":
        raise ValueError(f"{out} holds an RL-track sweep: see pbrl-bench status {out}")
    definition = read_definition(out, GRID)
    return grid(definition["learners"], definition["tasks"], definition["teachers"], definition["seeds"])
