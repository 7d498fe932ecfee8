"""The ``make demo`` run's speed with torch's default threads and with one, alone and beside a busy process.

Each configuration trains the ``demo`` preset (RIME on Walker-walk, mistake 0.3) in a fresh process for
``--budget-s`` seconds of wall time and samples its step counter; the rate is steps/s over the samples
past the seed steps (where SAC updates, and torch's threads, start), and the projected demo time is its
seed phase plus the remaining steps at that rate. ``threads`` is the ``run.threads`` the run gets:
``torch default`` is what an unset ``run.threads`` gave before issue 19 (a thread per core,
``torch.get_num_threads()``), ``1`` is the default now. "busy" runs ``python -c 'while True: pass'``
beside the run on the same cores. Run:

    .venv/bin/python benchmarks/demo_contention.py --budget-s 90 --out benchmarks/results/demo_contention.json

The whole demo each time, instead (about 5-10 min a configuration alone, far longer contended):

    .venv/bin/python benchmarks/demo_contention.py --budget-s 100000 --out demo_contention_full.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

CHILD = r"""
import json, os, sys, tempfile, threading, time
import torch
from rime_agent import RIME, RIMEConfig

threads, budget = (None if sys.argv[1] == "default" else int(sys.argv[1])), float(sys.argv[2])
if threads is None:
    threads = torch.get_num_threads()  # what an unset run.threads left torch with before issue 19
config = RIMEConfig.preset("demo").override({"run.progress_bar": False, "run.tensorboard": False,
                                             "run.threads": threads})
agent = RIME("PbRL/Walker-walk-mistake0.3-v0", config, seed=0, run_dir=tempfile.mkdtemp())
samples, started = [], time.perf_counter()

def report(finished):
    samples.append((time.perf_counter() - started, agent.step))
    print(json.dumps({"threads": threads, "torch_threads": torch.get_num_threads(), "finished": finished,
                      "seed_steps": agent.seed_steps, "total_steps": config.run.total_steps,
                      "samples": samples}), flush=True)
    os._exit(0)

def sample():
    while True:
        samples.append((time.perf_counter() - started, agent.step))
        if samples[-1][0] > budget:
            report(False)
        time.sleep(0.5)

threading.Thread(target=sample, daemon=True).start()
agent.learn()
report(True)
"""


def run(threads: str, busy: bool, budget_s: float) -> dict:
    """One configuration in a fresh process (and a busy process beside it, if asked)."""
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
    try:
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        out = subprocess.run(
            [sys.executable, "-c", CHILD, threads, str(budget_s)],
            capture_output=True, text=True, env=env, check=True,
        ).stdout  # fmt: skip
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()
    result = json.loads(out.strip().splitlines()[-1])
    samples = result["samples"]
    seed_steps, total = result["seed_steps"], result["total_steps"]
    past_seed = [(t, s) for t, s in samples if s > seed_steps]
    if len(past_seed) >= 2:
        (t0, s0), (t1, s1) = past_seed[0], past_seed[-1]
        rate = (s1 - s0) / (t1 - t0)
        seed_time = next(t for t, s in samples if s > seed_steps)
    else:
        rate, seed_time = float("nan"), float("nan")
    finished = result["finished"]
    projected = samples[-1][0] if finished else seed_time + (total - seed_steps) / rate
    return {
        "threads": threads, "torch_threads": result["torch_threads"], "busy": busy,
        "steps_done": samples[-1][1], "seconds": samples[-1][0], "finished": finished,
        "steps_per_second_after_seed": rate, "demo_seconds_projected": projected,
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget-s", type=float, default=90.0, help="seconds of training per configuration")
    parser.add_argument("--out", type=Path, help="write the results here as JSON")
    args = parser.parse_args()
    load_before = os.getloadavg()
    rows = []
    for threads in ("default", "1"):
        for busy in (False, True):
            row = run(threads, busy, args.budget_s)
            rows.append(row)
            print(
                f"threads={row['threads']:>7} ({row['torch_threads']}) busy={str(busy):5}: "
                f"{row['steps_per_second_after_seed']:6.1f} steps/s past the seed steps, demo "
                f"{row['demo_seconds_projected'] / 60:6.1f} min{'' if row['finished'] else ' (projected)'}",
                flush=True,
            )
    by = {(r["threads"], r["busy"]): r["steps_per_second_after_seed"] for r in rows}
    ratios = {
        "busy_over_alone_torch_default": by[("default", True)] / by[("default", False)],
        "busy_over_alone_one_thread": by[("1", True)] / by[("1", False)],
        "one_thread_over_default_when_busy": by[("1", True)] / by[("default", True)],
    }
    print(json.dumps(ratios, indent=2))
    if args.out:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
        result = {
            "command": "python " + " ".join(sys.argv),
            "git_commit": head,
            "date": time.strftime("%Y-%m-%d %H:%M"), "platform": platform.platform(), "cpus": os.cpu_count(),
            "load_average_before": load_before, "load_average_after": os.getloadavg(),
            "rows": rows, "ratios": ratios,
        }  # fmt: skip
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
