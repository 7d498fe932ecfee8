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

import dataclasses
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.cell import Cell, RunPlan, run_cell_safely, write_json
from pbrl_envs.benchmark.records import read_record
from pbrl_envs.extras import require
from pbrl_envs.progress import bar_wanted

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


def refuse_reward_sweep(out: str | Path) -> None:
    """A one-line ``ValueError`` if ``out`` holds a reward-track sweep (:mod:`pbrl_envs.reward_track`)."""
    definition = read_definition(out)
    if definition is not None and definition.get("track") == "reward":
        raise ValueError(f"{out} holds a reward-track sweep: see pbrl-bench reward status|report {out}")


RL_GRID = ("algos", "envs", "seeds", "plan")
"""The keys of an RL-track ``sweep.json`` (the reward track's: :data:`pbrl_envs.reward_track.sweep.GRID`)."""


def read_definition(out: str | Path, keys: Sequence[str] = ()) -> dict[str, Any] | None:
    """``out/sweep.json`` as a dict, or ``None`` where ``out`` holds none.

    Args:
        out: The sweep's folder.
        keys: Keys the definition must have (``plan`` a JSON object, the others lists).

    Raises:
        ValueError: The file is not a sweep definition (not JSON, not an object, a key missing or of the
            wrong type); one line naming the file.
    """
    path = Path(out) / "sweep.json"
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a sweep definition (not UTF-8 text)") from None
    try:
        definition = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not a sweep definition (not JSON: {error})") from None
    if not isinstance(definition, dict):
        raise ValueError(f"{path} is not a sweep definition ({_json_kind(definition)}, not a JSON object)")
    for key in keys:
        expected = {} if key == "plan" else []
        if not isinstance(definition.get(key), type(expected)):
            found = _json_kind(definition[key]) if key in definition else "missing"
            wanted = _json_kind(expected)
            raise ValueError(f"{path} is not a sweep definition (key {key!r} is {found}, expected {wanted})")
    return definition


def _json_kind(value: Any) -> str:
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", int: "a number",
             float: "a number"}  # fmt: skip
    return names.get(type(value), "null")


def cell_state(out: Path, cell: Cell) -> str:
    """``finished``, ``invalid``, ``failed`` or ``pending``, from the files in the cell's folder.

    ``invalid``: a ``record.json`` that is not a good record of this cell (empty, cut, edited:
    :func:`pbrl_envs.benchmark.records.record_problem`); such a cell is run again.
    """
    folder = _cell_dir(out, cell)
    if (folder / "record.json").exists():
        problem = read_record(folder / "record.json", dataclasses.asdict(cell))[1]
        return "finished" if problem is None else "invalid"
    return "failed" if (folder / "error.json").exists() else "pending"


def read_records(out: str | Path) -> tuple[list[dict[str, Any]], dict[Path, str]]:
    """The good records of a sweep folder in folder-name order, and what is wrong with each other one.

    A record found in two folders (a copy) counts once, from its own cell's folder.
    """
    found, invalid = {}, {}
    for path in sorted(Path(out).glob("cells/*/record.json")):
        record, problem = read_record(path)
        if record is None:
            invalid[path] = str(problem)
        else:
            found[path] = record
    keys = {path: Cell(**record["cell"]).key for path, record in found.items()}
    for path, key in keys.items():
        if list(keys.values()).count(key) > 1 and path.parent.name != key:
            invalid[path] = f"it is a copy of the record of another cell ({key})"
            del found[path]
    return list(found.values()), dict(sorted(invalid.items()))


def load_records(out: str | Path) -> list[dict[str, Any]]:
    """Every finished cell's good record in a sweep folder, in folder-name order (:func:`read_records`)."""
    return read_records(out)[0]


def _cell_dir(out: Path, cell: Cell) -> Path:
    return out / "cells" / cell.key


class Progress:
    """The progress display on stderr: cells done, running and failed of this call.

    On a terminal a tqdm bar with an ETA; elsewhere (a log file, a pipe) a line per ended cell instead,
    since the bar's carriage returns would pile up there (:func:`pbrl_envs.progress.bar_wanted`, the test
    ``rime-train`` makes too). Nothing when not ``enabled`` (``--quiet``).
    """

    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = None
        if bar_wanted(enabled):
            require("bench", ("tqdm",), "pbrl-bench's progress display")
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, desc="cells", unit="cell", dynamic_ncols=True)
        self.lines = enabled and self.bar is None
        self.total = total
        self.ended = 0
        self.failed = 0
        self.running = 0

    def show(self, running: int) -> None:
        """Refresh with the number of cells running now."""
        self.running = running
        if self.bar is not None:
            self.bar.set_postfix_str(f"running {running}, failed {self.failed}", refresh=True)

    def done(self, failed: bool, key: str = "") -> None:
        """One more cell ended (``key``: which, for the line in a log)."""
        self.failed += failed
        self.ended += 1
        if self.bar is not None:
            self.bar.update(1)
            self.show(self.running)
        elif self.lines:
            what = f" {key}" if key else ""
            print(
                f"pbrl-bench: cell{what} {'failed' if failed else 'finished'} ({self.ended}/{self.total} "
                f"ended, {self.failed} failed)", file=sys.stderr, flush=True,
            )  # fmt: skip

    def close(self) -> None:
        """Close the display."""
        if self.bar is not None:
            self.bar.close()


def _running(out: Path, cells: Iterable[Cell], since: float) -> int:
    """Cells among ``cells`` whose worker has marked them running since ``since`` (a shared filesystem)."""
    count = 0
    for cell in cells:
        marker = _cell_dir(out, cell) / "running.json"
        try:
            count += marker.stat().st_mtime >= since - 1
        except FileNotFoundError:
            pass
    return count


Worker = Callable[[Any, Any, str, str], Mapping[str, Any]]
"""What a backend runs per cell: ``worker(cell, plan, cell_dir, root)`` returns the record or the failure
(and writes it); :func:`~pbrl_envs.benchmark.cell.run_cell_safely` for this track, the reward-learning
track's own (:mod:`pbrl_envs.reward_track.cells`). A cell needs ``key`` (its folder), a plan ``threads``."""


def _run_local(
    todo: list[Cell], plan: RunPlan, out: Path, root: str, display: Progress, workers: int | None,
    worker: Worker = run_cell_safely,
) -> Iterable[tuple[Cell, Mapping[str, Any]]]:  # fmt: skip
    threads = plan.threads or 1
    workers = workers or max(1, (os.cpu_count() or 1) // threads)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    since = time.time()
    context = multiprocessing.get_context("spawn")
    fresh = {"max_tasks_per_child": 1} if sys.version_info >= (3, 11) else {}  # a new process per cell
    with ProcessPoolExecutor(min(workers, len(todo)), mp_context=context, **fresh) as pool:
        futures: dict[Future, Cell] = {
            pool.submit(worker, cell, plan, str(_cell_dir(out, cell)), root): cell for cell in todo
        }
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=2.0, return_when=FIRST_COMPLETED)
            display.show(_running(out, (futures[f] for f in pending), since))
            for future in finished:
                cell = futures[future]
                try:
                    yield cell, future.result()
                except Exception as error:  # noqa: BLE001  (a worker process that died, e.g. out of memory)
                    failure = {"cell": cell.__dict__, "status": "failed", "error": f"worker died: {error!r}"}
                    write_json(_cell_dir(out, cell) / "error.json", failure)
                    yield cell, failure


def _run_ray(
    todo: list[Cell],
    plan: RunPlan,
    out: Path,
    root: str,
    display: Progress,
    address: str | None,
    cpus: float,
    gpus: float,
    worker: Worker = run_cell_safely,
) -> Iterable[tuple[Cell, Mapping[str, Any]]]:
    require("ray", None, "pbrl-bench run --backend ray")
    import ray
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=cpus, num_gpus=gpus, max_retries=0)(worker)
    since = time.time()
    refs = {remote.remote(cell, plan, str(_cell_dir(out, cell)), root): cell for cell in todo}
    try:
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=2.0)
            display.show(_running(out, (c for r, c in refs.items() if r not in ready), since))
            for ref in ready:
                cell = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as error:  # noqa: BLE001  (the task's worker died)
                    result = {
                        "cell": cell.__dict__,
                        "status": "failed",
                        "error": f"ray task failed: {error!r}",
                    }
                # A cluster node without the shared filesystem wrote its files elsewhere: write them here.
                name = "record.json" if result.get("status") == "finished" else "error.json"
                if not (_cell_dir(out, cell) / name).exists():
                    _cell_dir(out, cell).mkdir(parents=True, exist_ok=True)
                    write_json(_cell_dir(out, cell) / name, result)
                yield cell, result
    finally:
        if started_here:
            ray.shutdown()
