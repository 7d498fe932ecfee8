"""What one cell of the reward track costs: the pool's one-off cost apart from the cell's own.

Makes (or reads) the task's pool first and times it apart (a pool is made once per task, policy set and
seed, and shared by every cell of a sweep), then runs one cell in this process
(:func:`pbrl_envs.reward_track.cells.run_reward_cell`) and records its wall-clock and CPU seconds (the
process's, which two RL cells running beside it inflate much less than the wall clock), the learner's
fit and the held-out scoring, the epochs it trained, its held-out agreement, and the load average around
it. Each run is appended to ``--out`` under ``--label`` (a measurement per label).

With ``--unit-pairs N`` it measures instead what a cell's cost is made of: the CPU seconds of one
*pair-epoch* (one labelled pair trained once by every ensemble member, forward and backward) of the
learner's reward training, float32 and bf16, on ``N`` labelled pairs of the task's pool trained for
``--unit-epochs`` epochs. A cell trains ``sum over sessions of (labels so far x epochs)`` pair-epochs.

With ``--estimate SWEEP.toml ...`` it sizes a grid from those measurements instead (:func:`estimate`): each
cell's pair-epochs at its plan's labels, sessions and most epochs a session, times the mean bf16
pair-epoch of the ``unit`` measurements in ``--out``, plus ``--overhead`` CPU seconds a cell (its
process's start, pool reading, scoring), plus the warm start of the warm-started learners
(``--warm-start`` CPU seconds a cell); written to ``--out`` under ``grid_estimate``.

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/reward_track_cell_cost.py --label after \\
        --task Button-press --learner rime --teacher mistake0.3 --budget-steps 120000 \\
        --out benchmarks/results/reward_track_cell_cost.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pbrl_envs.atomic import atomic_path
from pbrl_envs.benchmark.cli import parse_set
from pbrl_envs.reward_track.cells import RewardCell, RewardPlan, default_cache, run_reward_cell
from pbrl_envs.reward_track.pools import load_pool

SNAPSHOTS = Path(__file__).resolve().parent / "results" / "reward_robustness" / "cache" / "snapshots"


def build_parser() -> argparse.ArgumentParser:
    """The options."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--label", required=True, help="the measurement's name in --out (before, after...)")
    parser.add_argument("--task", required=True)
    parser.add_argument("--learner", required=True)
    parser.add_argument("--teacher", default="mistake0.3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--labels", type=int, default=2000)
    parser.add_argument("--per-session", type=int, default=100)
    parser.add_argument("--budget-steps", type=int, default=None)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a setting of the learner (RIMEConfig field or mixed_precision)")  # fmt: skip
    parser.add_argument("--cache", default=default_cache())
    parser.add_argument("--snapshots", default=str(SNAPSHOTS))
    parser.add_argument("--note", default="", help="a note kept with the measurement")
    parser.add_argument("--unit-pairs", type=int, default=0, help="measure a pair-epoch's cost on N pairs")
    parser.add_argument("--unit-epochs", type=int, default=3)
    parser.add_argument("--estimate", nargs="+", type=Path, default=None, metavar="SWEEP.toml")
    parser.add_argument("--overhead", type=float, default=0.0, help="CPU seconds a cell besides training")
    parser.add_argument("--warm-start", type=float, default=0.0, help="CPU seconds of a cell's warm start")
    parser.add_argument("--out", type=Path, required=True)
    return parser


def unit_cost(args: argparse.Namespace, plan: RewardPlan) -> dict:
    """CPU seconds of a pair-epoch of ``args.learner``'s training, float32 and bf16 (``--unit-pairs``)."""
    from pbrl_envs.reward_track.learner import RewardLearnerConfig, build, load_learner
    from pbrl_envs.reward_track.sessions import training_pairs

    pool = load_pool(plan.pool_spec(args.task), plan.cache, plan.snapshots)
    n, epochs = args.unit_pairs, args.unit_epochs
    pairs = training_pairs(pool, args.teacher, args.seed, n, n)
    a, b, labels = pairs.first, pairs.second, pairs.answer.labels.astype(np.float32)
    found = {}
    for mixed in (False, True):
        fixed = {"reward.max_epochs": epochs, "reward.min_epochs": epochs, "mixed_precision": mixed}
        dims = int(pool.obs.shape[-1]), int(pool.act.shape[-1]), int(pool.obs.shape[1])
        config = RewardLearnerConfig(args.task, *dims, args.seed, n, n, plan.preset, fixed, 1)
        learner = build(load_learner(args.learner), args.learner, config)
        tick = time.process_time()
        learner.fit_session(pool.obs[a], pool.act[a], pool.obs[b], pool.act[b], labels)
        seconds = time.process_time() - tick
        trained = learner.diagnostics()["epochs"]
        found["bf16" if mixed else "float32"] = {"cpu_seconds": seconds, "epochs": trained,
                                                 "pair_epoch_ms": 1000 * seconds / (n * trained)}  # fmt: skip
    return {"pairs": n, "task": args.task, "learner": args.learner, **found,
            "speedup": found["float32"]["pair_epoch_ms"] / found["bf16"]["pair_epoch_ms"]}  # fmt: skip


def pair_epochs(labels: int, per_session: int, epochs: int) -> int:
    """Pair-epochs of a cell: every label so far, ``epochs`` times, after each session."""
    sessions = -(-labels // per_session)
    return sum(min(labels, s * per_session) for s in range(1, sessions + 1)) * epochs


def estimate(args: argparse.Namespace) -> dict:
    """The ``--estimate`` mode: the CPU hours of the grids of ``args.estimate``."""
    from pbrl_envs.benchmark.sweep import parse_seeds
    from pbrl_envs.reward_track import cli
    from pbrl_envs.reward_track.sessions import parse_teacher

    units = json.loads(args.out.read_text()).get("unit", [])
    if not units:
        raise SystemExit(f"--estimate: no unit measurement in {args.out}; run --unit-pairs first")
    unit = float(np.mean([u["bf16"]["pair_epoch_ms"] for u in units])) / 1000
    cells, seconds, rows = 0, 0.0, {}
    for sweep in args.estimate:
        s = cli._settings(cli._parser().parse_args(["run", "--sweep", str(sweep)]))
        fields = {k: (tuple(v) if k == "policies" else v) for k, v in s.items() if k in cli._PLAN_KEYS}
        plan = RewardPlan(**fields, overrides=s["overrides"], settings=s.get("settings", {}))
        epochs = int(plan.settings.get("reward.max_epochs", 50))
        seeds = len(parse_seeds(s["seeds"]))
        for task in s["tasks"]:
            for teacher in s["teachers"]:
                labels, per_session = plan.schedule(task, parse_teacher(teacher).eps_mistake)
                work = pair_epochs(labels, per_session, epochs)
                for learner in s["learners"]:
                    cost = work * unit + args.overhead + (args.warm_start if "WarmStart" in learner else 0)
                    cells, seconds = cells + seeds, seconds + seeds * cost
                    row = {"labels": labels, "per_session": per_session, "pair_epochs": work}
                    rows[f"{task} {teacher}"] = {**row, "training_seconds": work * unit}
    return {"sweeps": [str(p) for p in args.estimate], "cells": cells, "cpu_hours": seconds / 3600,
            "seconds_a_cell": seconds / cells, "pair_epoch_ms_bf16": unit * 1000,
            "overhead_seconds_a_cell": args.overhead,
            "warm_start_seconds_a_cell": args.warm_start,
            "by_task_and_teacher": rows,
            "assumes": "every session trains the most epochs (an upper bound: RIME stops earlier)",
            }  # fmt: skip


def main() -> None:
    """Measure one cell (or a pair-epoch) and append it to ``--out``."""
    args = build_parser().parse_args()
    overrides = {}
    for item in args.set:
        _, key, value = parse_set(f"{args.learner}:{item}")
        overrides[key] = value
    plan = RewardPlan(labels=args.labels, per_session=args.per_session, budget_steps=args.budget_steps,
                      overrides={args.learner: overrides} if overrides else {}, cache=args.cache,
                      snapshots=args.snapshots)  # fmt: skip
    if args.estimate:
        found = estimate(args)
        document = json.loads(args.out.read_text())
        document["grid_estimate"] = found
        with atomic_path(args.out) as path:
            path.write_text(json.dumps(document, indent=1, sort_keys=True) + "\n")
        hours, each = found["cpu_hours"], found["seconds_a_cell"]
        print(f"{found['cells']} cells, {hours:.1f} CPU hours, {each:.0f} s a cell")
        return
    if args.unit_pairs:
        torch_threads(1)
        load = [os.getloadavg()[0]]
        entry = {**unit_cost(args, plan), "command": " ".join([Path(sys.executable).name, *sys.argv])}
        entry.update(
            load_average_1min=[*load, os.getloadavg()[0]],
            note=args.note,
            machine={"processor": platform.processor() or platform.machine(), "cpus": os.cpu_count()},
        )
        append(args.out, args.label, entry)
        print(json.dumps(entry))
        return
    load = [os.getloadavg()[0]]
    tick, cpu = time.perf_counter(), time.process_time()
    load_pool(plan.pool_spec(args.task), plan.cache, plan.snapshots)
    pool_seconds = {"wall": time.perf_counter() - tick, "cpu": time.process_time() - cpu}
    cell = RewardCell(args.learner, args.task, args.teacher, args.seed)
    with tempfile.TemporaryDirectory() as folder:
        record = run_reward_cell(cell, plan, folder)
    load.append(os.getloadavg()[0])
    diagnostics = record.get("diagnostics") or {}
    entry = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "cell": record["cell"], "labels": record["labels"],
        "pool": {**record["pool"], "seconds": pool_seconds},
        "seconds": record["seconds"], "epochs": diagnostics.get("epochs"),
        "mixed_precision": diagnostics.get("mixed_precision"), "metrics": record["metrics"],
        "learner_config": record["learner_config"], "load_average_1min": load, "note": args.note,
        "machine": {"node": platform.node(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count()},
        "environment": record["environment"], "finished": record["finished"],
    }  # fmt: skip
    append(args.out, args.label, entry)
    s = record["seconds"]
    name = f"{args.label} {args.task} {args.learner}"
    print(f"{name}: pool {pool_seconds['wall']:.1f} s, cell "
          f"{s['total']:.1f} s wall / {s['cpu']:.1f} s CPU (fit {s['fit']:.1f}, scoring "
          f"{s['scoring']:.1f}), epochs "
          f"{entry['epochs']}, agreement {record['metrics']['agreement']:.3f}")  # fmt: skip


def append(out: Path, label: str, entry: dict) -> None:
    """Add ``entry`` to ``out``'s list under ``label``."""
    found = json.loads(out.read_text()) if out.exists() else {}
    found.setdefault(label, []).append(entry)
    with atomic_path(out) as path:
        path.write_text(json.dumps(found, indent=1, sort_keys=True) + "\n")


def torch_threads(threads: int) -> None:
    """One torch thread, as a cell runs."""
    import torch

    torch.set_num_threads(threads)


if __name__ == "__main__":
    main()
