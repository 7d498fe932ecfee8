"""A sweep: the grid algorithms x envs x seeds under one :class:`RunPlan`, run locally or on Ray, resumable.

The output folder holds ``sweep.json`` (the plan, the grid, and the folder relative file algorithms are
found in, which the cells load them from) and ``cells/{key}/`` per cell, with
``record.json`` once the cell finished (written atomically by the cell itself, so a killed sweep loses no
finished cell) or ``error.json`` if it crashed. Running the same sweep again skips finished cells, skips
failed ones unless ``retry_failed``, and runs the rest, including cells whose ``record.json`` is not a good
record (it is kept as ``record.json.invalid``); the grid may grow between runs, the plan may not change.

Example:
    >>> import tempfile
    >>> from pbrl_envs.benchmark.sweep import Sweep, parse_seeds
    >>> from pbrl_envs.benchmark.cell import RunPlan
    >>> sweep = Sweep(["sac"], ["PbRL/Reacher-oracle-v0"], parse_seeds("0-1"),
    ...               RunPlan(preset="smoke", steps=200, eval_every=100, eval_episodes=1))
    >>> out = tempfile.mkdtemp()
    >>> summary = sweep.run(out, workers=1, progress=False)
    >>> summary.finished, summary.failed, sweep.run(out, workers=1, progress=False).skipped
    (2, 0, 2)
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.backends import Progress, Worker, _run_local, _run_ray
from pbrl_envs.benchmark.cell import Cell, RunPlan, write_json
from pbrl_envs.benchmark.sweep_folder import (
    RL_GRID,
    _cell_dir,
    cell_state,
    load_records,
    read_definition,
    read_records,
    refuse_reward_sweep,
)

__all__ = [
    "BACKENDS",
    "LATER_PLAN_FIELDS",
    "RL_GRID",
    "Progress",
    "Sweep",
    "SweepSummary",
    "Worker",
    "_run_local",
    "_run_ray",
    "cell_state",
    "grid",
    "load_records",
    "parse_seeds",
    "read_definition",
    "read_records",
    "recorded_cells",
    "refuse_reward_sweep",
]

BACKENDS = ("local", "ray")

LATER_PLAN_FIELDS: Mapping[str, Any] = {"heldout_pairs": RunPlan.heldout_pairs}
"""Plan fields added after sweep folders were made, at their defaults: a folder whose ``sweep.json`` lacks
one continues under a plan that has its default (its earlier cells' records show what they measured)."""


def parse_seeds(text: str | int | Sequence[int]) -> list[int]:
    """Seeds from ``"0-4"``, ``"0,2,7"``, ``"1-3,9"``, an int or a list of ints.

    Raises:
        ValueError: For anything else, or a negative seed.

    Example:
        >>> parse_seeds("0-2,7")
        [0, 1, 2, 7]
    """
    if isinstance(text, int) and not isinstance(text, bool):
        items: list[int] = [text]
    elif isinstance(text, str):
        items = []
        for part in filter(None, (p.strip() for p in text.split(","))):
            low, dash, high = part.partition("-")
            try:
                items.extend(range(int(low), int(high) + 1) if dash else [int(low)])
            except ValueError:
                raise ValueError(f"bad seeds {text!r}: use e.g. 0-4 or 0,2,7") from None
    elif isinstance(text, Sequence) and all(isinstance(s, int) and not isinstance(s, bool) for s in text):
        items = list(text)
    else:
        raise ValueError(f"bad seeds {text!r}: use e.g. 0-4, 0,2,7 or a list of ints")
    if not items or min(items) < 0:
        raise ValueError(f"bad seeds {text!r}: need at least one, none negative")
    return list(dict.fromkeys(items))


@dataclass
class SweepSummary:
    """What one call of :meth:`Sweep.run` did (counts of cells)."""

    finished: int = 0
    failed: int = 0
    skipped: int = 0
    errors: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Sweep:
    """The grid and the plan.

    Attributes:
        algos: Algorithm names (registered or ``module:attr``).
        envs: ``PbRL/...`` ids.
        seeds: Seeds.
        plan: What every cell shares.
        root: The folder relative ``path/to/algo.py:Attr`` algorithms are found in (default: the current
            folder, made absolute).
    """

    algos: Sequence[str]
    envs: Sequence[str]
    seeds: Sequence[int]
    plan: RunPlan = field(default_factory=RunPlan)
    root: str | None = None

    def __post_init__(self) -> None:
        from gymnasium.envs.registration import registry

        import pbrl_envs  # noqa: F401  (registers the ids)
        from pbrl_envs.benchmark.registry import load_algorithm

        object.__setattr__(self, "root", str(Path(self.root or os.getcwd()).resolve()))
        for name, values in (("algos", self.algos), ("envs", self.envs), ("seeds", self.seeds)):
            if not values:
                raise ValueError(f"a sweep needs at least one of {name}")
        for algo in self.algos:
            load_algorithm(algo, self.root)
        unknown = [e for e in self.envs if e not in registry]
        if unknown:
            raise ValueError(
                f"unknown env id(s) {unknown}; see pbrl_envs.tasks() and the README's id grammar"
            )
        folders: dict[str, Cell] = {}
        for cell in self.cells:
            other = folders.setdefault(cell.key, cell)
            if other is not cell:
                raise ValueError(
                    f"cells {other} and {cell} would share the folder {cell.key!r}: list each algorithm "
                    "and env once, under names that differ by more than ':' versus '-' or '/' versus '_'"
                )

    @property
    def cells(self) -> list[Cell]:
        """Every cell, env-major, then seed, then algorithm (:func:`grid`)."""
        return grid(self.algos, self.envs, self.seeds)

    def run(
        self,
        out: str | Path,
        backend: str = "local",
        workers: int | None = None,
        retry_failed: bool = False,
        ray_address: str | None = None,
        cpus_per_cell: float = 1.0,
        gpus_per_cell: float = 0.0,
        progress: bool = True,
    ) -> SweepSummary:
        """Run every cell not yet finished; returns the counts.

        Args:
            out: The sweep's folder (made if missing).
            backend: ``local`` (a process pool; one fresh process per cell) or ``ray`` (a Ray task per cell).
            workers: Parallel cells of the local backend (default: the CPU count over the cell's threads).
            retry_failed: Also rerun the cells whose last attempt crashed.
            ray_address: The Ray cluster to join (default: start a local Ray instance).
            cpus_per_cell: Ray's ``num_cpus`` of each cell.
            gpus_per_cell: Ray's ``num_gpus`` of each cell.
            progress: Show the progress display (cells done, running, failed, ETA) on stderr.

        Raises:
            ValueError: For an unknown backend, or an ``out`` that holds a sweep with another plan.
        """
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
        out = Path(out)
        self._write_definition(out)
        summary = SweepSummary()
        todo = []
        for cell in self.cells:
            state = cell_state(out, cell)
            if state == "finished" or (state == "failed" and not retry_failed):
                summary.skipped += 1
                if state == "failed":
                    summary.errors[cell.key] = json.loads(
                        _cell_dir(out, cell).joinpath("error.json").read_text()
                    )["error"]
            else:
                if state == "invalid":  # run it again, keeping the bad file beside for a look
                    record = _cell_dir(out, cell) / "record.json"
                    record.replace(record.with_name("record.json.invalid"))
                todo.append(cell)
        if not todo:
            return summary
        display = Progress(len(todo), enabled=progress)
        run = _run_local if backend == "local" else _run_ray
        options = {"workers": workers} if backend == "local" else {
            "address": ray_address, "cpus": cpus_per_cell, "gpus": gpus_per_cell,
        }  # fmt: skip
        for cell, result in run(todo, self.plan, out, self.root, display, **options):
            if result.get("status") == "finished":
                summary.finished += 1
                summary.errors.pop(cell.key, None)
            else:
                summary.failed += 1
                summary.errors[cell.key] = result.get("error", "unknown error")
            display.done(failed=result.get("status") != "finished", key=cell.key)
        display.close()
        return summary

    def _write_definition(self, out: Path) -> None:
        path = out / "sweep.json"
        plan = self.plan.to_dict()
        refuse_reward_sweep(out)
        old = read_definition(out, RL_GRID)
        if old is not None:
            old["plan"] = {**LATER_PLAN_FIELDS, **old["plan"]}
            if old["plan"] != plan:
                changed = sorted(k for k in plan if old["plan"].get(k) != plan[k])
                raise ValueError(
                    f"{out} holds a sweep with another plan (differs in {changed}); use another --out"
                )
            algos = list(dict.fromkeys([*old["algos"], *self.algos]))
            envs = list(dict.fromkeys([*old["envs"], *self.envs]))
            seeds = list(dict.fromkeys([*old["seeds"], *self.seeds]))
        else:
            algos, envs, seeds = list(self.algos), list(self.envs), list(self.seeds)
        (out / "cells").mkdir(parents=True, exist_ok=True)
        write_json(path, {"algos": algos, "envs": envs, "seeds": seeds, "plan": plan, "root": self.root})


def grid(algos: Sequence[str], envs: Sequence[str], seeds: Sequence[int]) -> list[Cell]:
    """Every cell of ``algos`` x ``envs`` x ``seeds``, env-major, then seed, then algorithm.

    The algorithms of one seed come together, so a pool of workers runs them side by side: a sweep stopped
    half-way holds paired seeds, and the cells compared share the machine alike (their wall-clocks too).

    Example:
        >>> [(c.algo, c.seed) for c in grid(["rime", "pebble"], ["PbRL/Walker-walk-mistake0.3-v0"], [0, 1])]
        [('rime', 0), ('pebble', 0), ('rime', 1), ('pebble', 1)]
    """
    return [Cell(a, e, s) for e in envs for s in seeds for a in algos]


def recorded_cells(out: str | Path) -> list[Cell]:
    """The cells of the sweep recorded in ``out/sweep.json``.

    Nothing is imported (no algorithm is loaded), so this works from any folder and after the
    algorithms' files moved.

    Raises:
        FileNotFoundError: If ``out`` holds no sweep.
    """
    refuse_reward_sweep(out)
    definition = read_definition(out, RL_GRID)
    if definition is None:
        raise FileNotFoundError(f"{out} holds no sweep (no sweep.json)")
    return grid(definition["algos"], definition["envs"], definition["seeds"])
