"""What SURF, RUNE and MRN cost next to PEBBLE: wall-clock ratios measured in one run (target <= 1.5).

Every algorithm gets the same preset, env, seed and number of steps (with ``--steps`` below the preset's
run length the schedule is scaled down in proportion, as in ``agent_overhead.py``); evaluation and
checkpoints are off. The runs go through a process pool, ``--workers`` at a time with ``--threads``
torch threads each, PEBBLE among the first, so that the runs being compared share the machine's load;
each run's time is broken into its parts (reward training, MRN's bi-level updates, relabelling, ...).

    python benchmarks/baseline_overhead.py --steps 120000 --workers 2 --threads 1 \\
        --out benchmarks/results/baseline_overhead.json     # the cpu preset's full runs (~1.5 h, 2 cores)
    python benchmarks/baseline_overhead.py --steps 20000 --algos pebble,surf    # a quick indication
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import torch
from agent_overhead import scaled_config, time_rime

from rime_agent import ALGORITHMS
from rime_agent.timing import time_parts

TARGET = 1.5


def timed_run(env_id: str, preset: str, algo: str, steps: int, seed: int, threads: int) -> dict[str, Any]:
    """One run's seconds, where they went, and what it asked (in a worker process)."""
    torch.set_num_threads(threads)
    seconds, agent = time_rime(env_id, scaled_config(env_id, preset, algo, steps), seed)
    parts = time_parts(agent.timers.state_dict())
    parts["loop_and_other"] = seconds - sum(parts.values())
    return {"seconds": seconds, "parts_seconds": parts, "sessions": agent.sessions,
            "labels": agent.pbrl.feedback_used, "reward_epochs": agent.trainer.epochs}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="PbRL/Walker-walk-mistake0.3-v0")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--algos", default="pebble,surf,rune,mrn", help="comma-separated, the base first")
    parser.add_argument("--steps", type=int, default=120_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2, help="runs at the same time")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--out", type=Path, default=None, help="also write the results as JSON")
    args = parser.parse_args()
    algos = [a for a in args.algos.split(",") if a]
    unknown = [a for a in algos if a not in ALGORITHMS]
    if unknown or len(algos) < 2:
        parser.error(f"--algos needs a base and at least one other of {', '.join(ALGORITHMS)}; got {algos}")

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(args.workers, mp_context=context) as pool:
        futures = {
            a: pool.submit(timed_run, args.env, args.preset, a, args.steps, args.seed, args.threads)
            for a in algos
        }
        runs = {a: f.result() for a, f in futures.items()}

    base = runs[algos[0]]["seconds"]
    print(f"wall-clock against {algos[0]}: {args.env}, preset {args.preset}, {args.steps} steps, "
          f"seed {args.seed}, {args.workers} at a time, {args.threads} thread(s) each")  # fmt: skip
    parts = list(runs[algos[0]]["parts_seconds"])
    print(f"  {'algo':<10} {'seconds':>8} {'ratio':>6}  " + " ".join(f"{p[:12]:>12}" for p in parts))
    for algo, run in runs.items():
        run["ratio"] = run["seconds"] / base
        flag = "" if run["ratio"] <= TARGET else f"  over the {TARGET}x target"
        cells = " ".join(f"{run['parts_seconds'][p]:12.1f}" for p in parts)
        print(f"  {algo:<10} {run['seconds']:8.1f} {run['ratio']:6.3f}  {cells}{flag}")
    if args.out is not None:
        result = {
            "command": "python benchmarks/baseline_overhead.py " + " ".join(sys.argv[1:]),
            "env": args.env, "preset": args.preset, "steps": args.steps, "seed": args.seed,
            "workers": args.workers, "threads": args.threads, "base": algos[0], "target_ratio": TARGET,
            "runs": runs,
        }  # fmt: skip
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
