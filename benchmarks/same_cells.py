"""Do two commits compute the same cells? The check behind reusing finished cells across pinned commits.

A grid's cells are run once, from one pinned commit. When a later grid (issue 17's four tasks) reuses the
cells of an earlier one (issue 21's Walker-walk cells, pinned at f4c9cab), the commits in between must not
change what those cells compute. For each commit this

1. clones the repository at that commit into a temporary folder;
2. resolves each algorithm's schedule and config for the cell as the runner does at the grid's scale
   (``--grid-preset`` and ``--grid-steps``, the runner's ``AlgorithmConfig``): budget, sessions,
   pre-training, every setting;
3. runs one short cell per algorithm through ``pbrl-bench run`` (``--preset``, default ``smoke``, one torch
   thread), from the clone;

and compares the two commits: the resolved configs, the records (curve, final score, labels, teacher seed,
diagnostics) and the per-session table, with every timing field left out (wall-clock differs run to run).
It exits 1 and names the first differences if anything differs.

    python benchmarks/same_cells.py --commits f4c9cab d13ffeb --algos rime,pebble \\
        --env PbRL/Walker-walk-mistake0.3-v0 --out benchmarks/results/same_cells_walker.json
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.cell import provenance, write_json

ROOT = Path(__file__).resolve().parents[1]
TIMING = ("seconds", "per_second", "started", "finished", "environment", "host")
"""Keys left out of the comparison: wall-clock and where the run ran."""
RESUME = ("checkpoint_every", "resumed", "resume_refused")
"""Keys of the runner's resume bookkeeping (a later commit has them, an earlier may not), also left out:
how often a cell checkpoints changes nothing it computes, which this comparison then shows (the later
commit's short cells checkpoint, the earlier one's may not), and tests/benchmark/test_cell_resume.py shows
a resumed cell's record equal to an uninterrupted one's."""

RESOLVE = """
import dataclasses, json, sys
import gymnasium as gym
import pbrl_envs
from pbrl_envs import AlgorithmConfig
from pbrl_envs.benchmark.algorithm import optional_report
from pbrl_envs.benchmark.registry import load_algorithm
env_id, preset, algos, steps = sys.argv[1], sys.argv[2], sys.argv[3].split(","), int(sys.argv[4])
out = {}
for algo in algos:
    env = gym.make(env_id)
    config = AlgorithmConfig(total_steps=steps, preset=preset)
    agent = load_algorithm(algo)(env, 0, config)
    out[algo] = {"protocol": dataclasses.asdict(config.run_protocol(env.unwrapped)),
                 "config": optional_report(agent, "config_dict")}
    env.close()
print(json.dumps(out, default=str))
"""


def without_timing(value: Any) -> Any:
    """``value`` with every key that names a timing (:data:`TIMING`) or resume bookkeeping left out."""
    if isinstance(value, dict):
        kept = {k: v for k, v in value.items() if not any(t in k for t in TIMING) and k not in RESUME}
        return {k: without_timing(v) for k, v in kept.items()}
    if isinstance(value, list):
        return [without_timing(v) for v in value]
    return value


def differences(a: Any, b: Any, where: str = "") -> list[str]:
    """Where ``a`` and ``b`` differ, as ``path: a != b`` lines (keys present on one side only included)."""
    if isinstance(a, dict) and isinstance(b, dict):
        found = []
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                found.append(f"{where}/{key}: only at {'the second' if key in b else 'the first'} commit")
            else:
                found += differences(a[key], b[key], f"{where}/{key}")
        return found
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (x, y) in pairs for d in differences(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def sessions_table(cell: Path) -> list[dict[str, str]]:
    """The cell's ``work/sessions.csv`` rows (none for an algorithm that writes no work folder)."""
    path = cell / "work" / "sessions.csv"
    if not path.exists():
        return []
    with path.open() as handle:
        return list(csv.DictReader(handle))


def at_commit(commit: str, args: argparse.Namespace, scratch: Path) -> dict[str, Any]:
    """Resolved configs, records and session tables of the cells, computed by the code at ``commit``."""
    clone = scratch / commit
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    subprocess.run(["git", "checkout", "-q", commit], cwd=clone, check=True)
    env = {**os.environ, "PYTHONPATH": str(clone), "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    resolved = subprocess.run(
        [sys.executable, "-c", RESOLVE, args.env, args.grid_preset, args.algos, str(args.grid_steps)],
        cwd=clone, env=env, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    out = scratch / "out"  # one path for both commits: the records name their work folders
    command = [sys.executable, "-m", "pbrl_envs.benchmark.cli", "run", "--algos", args.algos, "--envs",
               args.env, "--seeds", str(args.seed), "--preset", args.preset, "--out", str(out), "--workers",
               "1", "--threads", "1", "--quiet"]  # fmt: skip
    if args.steps:
        command += ["--steps", str(args.steps)]
    subprocess.run(command, cwd=clone, env=env, check=True, stdout=subprocess.DEVNULL)
    cells = {}
    for record_path in sorted(out.glob("cells/*/record.json")):
        record = json.loads(record_path.read_text())
        cells[record["cell"]["algo"]] = {
            "record": without_timing(record), "sessions": without_timing(sessions_table(record_path.parent))
        }
    shutil.rmtree(out)
    commit_id = subprocess.run(["git", "rev-parse", "HEAD"], cwd=clone, capture_output=True, text=True)
    return {"commit": commit_id.stdout.strip(), "resolved": json.loads(resolved), "cells": cells}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commits", nargs=2, required=True, metavar=("FIRST", "SECOND"))
    parser.add_argument("--algos", default="rime,pebble", help="comma-separated, as pbrl-bench takes them")
    parser.add_argument("--env", default="PbRL/Walker-walk-mistake0.3-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="smoke", help="the preset of the short cells that run")
    parser.add_argument("--steps", type=int, help="the short cells' steps (default: the preset's)")
    parser.add_argument("--grid-preset", default="cpu", help="the preset whose resolved configs are compared")
    parser.add_argument("--grid-steps", type=int, default=120_000, help="the grid's steps per cell")
    parser.add_argument("--out", type=Path, help="a JSON file for the result")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        first, second = (at_commit(c, args, Path(scratch)) for c in args.commits)
    found = {
        f"resolved {args.grid_preset}": differences(first["resolved"], second["resolved"]),
        **{
            f"{algo} ({args.preset} cell)": differences(first["cells"].get(algo), second["cells"].get(algo))
            for algo in args.algos.split(",")
        },
    }
    sessions = {algo: len(c["sessions"]) for algo, c in first["cells"].items()}
    result = {
        "command": "python " + " ".join(sys.argv),
        "commits": [first["commit"], second["commit"]],
        "env": args.env, "seed": args.seed, "preset": args.preset, "grid_preset": args.grid_preset,
        "grid_steps": args.grid_steps,
        "sessions_compared": sessions, "same": not any(found.values()),
        "differences": {k: v[:20] for k, v in found.items()}, "provenance": provenance(),
    }  # fmt: skip
    for name, diff in found.items():
        print(f"{name}: {'same' if not diff else f'{len(diff)} difference(s)'}")
        for line in diff[:10]:
            print(f"  {line}")
    if args.out:
        write_json(args.out, result)
    return 0 if result["same"] else 1


if __name__ == "__main__":
    sys.exit(main())
