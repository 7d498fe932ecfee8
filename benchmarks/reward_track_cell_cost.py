"""What one cell of the reward track costs: the pool's one-off cost apart from the cell's own.

Makes (or reads) the task's pool first and times it apart (a pool is made once per task, policy set and
seed, and shared by every cell of a sweep), then runs one cell in this process
(:func:`pbrl_envs.reward_track.cells.run_reward_cell`) and records its wall-clock and CPU seconds (the
process's, which two RL cells running beside it inflate much less than the wall clock), the learner's
fit and the held-out scoring, the epochs it trained, its held-out agreement, and the load average around
it. Each run is appended to ``--out`` under ``--label`` (a measurement per label).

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
    parser.add_argument("--out", type=Path, required=True)
    return parser


def main() -> None:
    """Measure one cell and append it to ``--out``."""
    args = build_parser().parse_args()
    overrides = {}
    for item in args.set:
        _, key, value = parse_set(f"{args.learner}:{item}")
        overrides[key] = value
    plan = RewardPlan(labels=args.labels, per_session=args.per_session, budget_steps=args.budget_steps,
                      overrides={args.learner: overrides} if overrides else {}, cache=args.cache,
                      snapshots=args.snapshots)  # fmt: skip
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
    found = json.loads(args.out.read_text()) if args.out.exists() else {}
    found.setdefault(args.label, []).append(entry)
    with atomic_path(args.out) as path:
        path.write_text(json.dumps(found, indent=1, sort_keys=True) + "\n")
    s = record["seconds"]
    name = f"{args.label} {args.task} {args.learner}"
    print(f"{name}: pool {pool_seconds['wall']:.1f} s, cell "
          f"{s['total']:.1f} s wall / {s['cpu']:.1f} s CPU (fit {s['fit']:.1f}, scoring "
          f"{s['scoring']:.1f}), epochs "
          f"{entry['epochs']}, agreement {record['metrics']['agreement']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
