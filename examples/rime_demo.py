"""RIME beside PEBBLE in a few minutes: the same noisy teacher, and what RIME's denoiser made of it.

Trains the reference RIME agent and PEBBLE side by side (one process and one torch thread each) on
Walker-walk with a teacher that flips 30% of its answers, with the ``demo`` preset (9k steps, 1000 labels
in 5 sessions). Both get the same seed, so they meet the same teacher, whose noise is keyed to the pair.
Each run's lines (a feedback session, an evaluation) are printed as they happen. Then, per session, what
RIME's discriminator did, read against the env's evaluation-only feedback log: how much it trusted and
flipped, how clean its trusted set was (precision) next to the teacher's own label accuracy, and how often
a flip undid a real mistake; how well each reward model agrees with the noise-free labels; the evaluation
returns of both, and where the time went. Each run's learning curve is written to ``RUN_DIR/ALGO/curve.png``.

    python examples/rime_demo.py [--env PbRL/Walker-walk-mistake0.3-v0] [--algos rime,pebble] [--seed 0]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing
import queue
import tempfile
import time
from pathlib import Path
from typing import Any

import pbrl_envs  # noqa: F401  (registers the ids)
from rime_agent import ALGORITHMS, RIME, RIMEConfig

SESSION_HEADER = "session  step  labels  label acc  tau_lower  trusted  flipped  precision  recall  flip acc"


def percent(value: str | float | None, width: int = 5) -> str:
    """A 0..1 fraction (a CSV cell or a number) as a right-aligned percentage; ``-`` when empty."""
    if value is None or value == "":
        return f"{'-':>{width + 1}}"
    return f"{100 * float(value):{width}.1f}%"


def train(algo: str, env_id: str, preset: str, seed: int, run_dir: Path, lines: Any) -> None:
    """Train one algorithm; send ``(algo, line)`` per session and evaluation, then ``(algo, None)``."""
    import torch

    torch.set_num_threads(1)  # two runs share the machine's cores; torch's default threads would fight
    try:
        config = RIMEConfig.preset(preset, algo=algo).override({"run.progress_bar": False})
        agent = RIME(env_id, config, seed=seed, run_dir=run_dir)
        run, feedback = agent.config.run, agent.config.feedback
        lines.put((algo, (
            f"{run.total_steps} steps, pre-training until step {agent.pretrain_end}, {feedback.total} labels "
            f"({feedback.per_session} every {feedback.every} steps), SAC {list(agent.config.sac.net_arch)}"
        )))  # fmt: skip
        agent.report = lambda line: lines.put((algo, line))
        agent.learn()
    except Exception as error:  # one line, printed by the parent, which then stops
        lines.put((algo, f"failed: {type(error).__name__}: {error}"))
        raise SystemExit(1) from None
    finally:
        lines.put((algo, None))


def run_all(algos: list[str], env_id: str, preset: str, seed: int, run_dir: Path) -> float:
    """Train ``algos`` side by side, printing their lines as they come; returns the wall-clock seconds."""
    context = multiprocessing.get_context("spawn")
    lines = context.Queue()
    workers = {
        algo: context.Process(target=train, args=(algo, env_id, preset, seed, run_dir / algo, lines))
        for algo in algos
    }
    start = time.perf_counter()
    for worker in workers.values():
        worker.start()
    width = max(map(len, algos))
    running = set(algos)
    while running:
        try:
            algo, line = lines.get(timeout=5)
        except queue.Empty:
            dead = [a for a in running if not workers[a].is_alive() and workers[a].exitcode != 0]
            if dead:
                status = workers[dead[0]].exitcode
                raise SystemExit(f"rime_demo: the {dead[0]} run stopped (exit status {status})") from None
            continue
        if line is None:
            running.discard(algo)
        else:
            print(f"[{time.perf_counter() - start:4.0f}s] {algo:<{width}}  {line}", flush=True)
    for algo, worker in workers.items():
        worker.join()
        if worker.exitcode != 0:
            raise SystemExit(f"rime_demo: the {algo} run failed (exit status {worker.exitcode}); see above")
    return time.perf_counter() - start


def read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a run directory's CSV file."""
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def print_tables(algos: list[str], run_dir: Path, wall: float) -> None:
    """The sessions of the first algorithm, every algorithm's agreement and evaluations, and the time."""
    sessions = {algo: read_csv(run_dir / algo / "sessions.csv") for algo in algos}
    first = algos[0]
    print(f"\n{first}'s sessions (label acc: the share of the teacher's labels so far that are right;")
    print("precision: the right share of what it trusted; recall: the share of right labels it trusted; flip")
    print("acc: flips that undid a mistake; then each reward model's agreement with the noise-free labels)")
    print(SESSION_HEADER + "".join(f"  {algo[:9]:>9}" for algo in algos))
    for i, s in enumerate(sessions[first]):
        tau = f"{float(s['tau_lower']):9.3f}" if s["tau_lower"] else f"{'-':>9}"
        accuracy = 1 - float(s["label_noise"]) if s["label_noise"] else None
        row = (
            f"{s['session']:>7} {s['step']:>5} {s['labels']:>7}     {percent(accuracy)}  {tau}   "
            f"{percent(s['trusted_frac'])}  {percent(s['flipped_frac'])}     "
            f"{percent(s['trust_precision'])}  {percent(s['trust_recall'])}    {percent(s['flip_accuracy'])}"
        )
        agreements = [sessions[a][i]["rational_agreement"] if i < len(sessions[a]) else "" for a in algos]
        print(row + "".join(f"     {percent(value)}" for value in agreements))

    summaries = {algo: json.loads((run_dir / algo / "summary.json").read_text()) for algo in algos}
    evaluations = {algo: read_csv(run_dir / algo / "evaluations.csv") for algo in algos}
    metric = summaries[first]["metric"]
    print(f"\nevaluation ({metric}, deterministic episodes on a separate env)")
    print("  step" + "".join(f"  {algo[:9]:>9}" for algo in algos))
    for i, e in enumerate(evaluations[first]):
        values = [float(evaluations[a][i]["value"]) if i < len(evaluations[a]) else math.nan for a in algos]
        print(f"{int(e['step']):>6}" + "".join(f"  {value:9.1f}" for value in values))

    print()
    for algo in algos:
        seconds = summaries[algo]["seconds"]
        parts = ", ".join(f"{k} {v:.0f}s" for k, v in seconds.items() if v >= 0.5)
        print(f"time {algo}: {parts} (total {sum(seconds.values()):.0f}s)")
    print(f"wall clock: {wall:.0f}s side by side\nrun directory: {run_dir} (curve.png in each run's folder)")


def main() -> None:
    """Train side by side, then print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="PbRL/Walker-walk-mistake0.3-v0")
    parser.add_argument("--algos", default="rime,pebble", help="comma-separated; the first one's sessions")
    parser.add_argument("--preset", default="demo")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run-dir", type=Path, default=None)
    args = parser.parse_args()
    algos = [a for a in args.algos.split(",") if a]
    unknown = [a for a in algos if a not in ALGORITHMS]
    if not algos or unknown or len(set(algos)) < len(algos):
        parser.error(f"--algos {args.algos!r}: give distinct names from {', '.join(ALGORITHMS)}")
    run_dir = args.run_dir or Path(tempfile.mkdtemp(prefix="rime_demo_"))
    print(f"{' and '.join(algos)} side by side on {args.env}, preset {args.preset}, seed {args.seed}")
    wall = run_all(algos, args.env, args.preset, args.seed, run_dir)
    print_tables(algos, run_dir, wall)


if __name__ == "__main__":
    main()
