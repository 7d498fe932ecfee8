"""Where a sweep's cells run: a local process pool or Ray, a cell per task, and the progress display.

:meth:`pbrl_envs.benchmark.sweep.Sweep.run` (and the reward track's sweep) hands the cells to do to
``_run_local`` or ``_run_ray``, which yield each cell with its record or failure as it ends.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.cell import Cell, RunPlan, run_cell_safely, write_json
from pbrl_envs.benchmark.sweep_folder import _cell_dir
from pbrl_envs.extras import require
from pbrl_envs.progress import bar_wanted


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
