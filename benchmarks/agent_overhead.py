"""What RIME costs on top of plain SAC: wall-clock ratio of a RIME run to SB3 SAC on the true reward.

Both runs use the same preset's SAC (networks, batch, learning rate, seed steps) and the same number of
steps, one after the other in one process, or with ``--parallel`` at the same time in two processes (one
core each: both see the same machine load, which halves the wall-clock of the full-size measurement);
evaluation and checkpoints are off in both. SAC is trained
with SB3's own ``learn`` on ``gym.make(id, reveal_reward=True)`` (the true reward, not PbRL). RIME's time
is broken down into its parts (k-NN entropy, warm start, reward training, relabelling, queries, SAC).

With ``--before TREE`` a third process at the same time runs RIME from another checkout (e.g. a git
worktree of the parent commit, ``git worktree add --detach /tmp/before HEAD~1``), with that checkout's
own code and schedule, and the result gives both ratios and both breakdowns: a before/after comparison
from one run, under the same load.

With ``--steps`` below the preset's run length the schedule is scaled down in proportion (pre-training
steps and the label budget; sessions stay ``feedback.per_session`` labels), so that every phase still
happens; the ratio of such a short run is an indication only: pre-training weighs more in it.
``--set FIELD=JSON`` overrides fields after the scaling (in the ``--before`` run too), e.g. the whole
pre-training phase alone at its full length: ``--steps 10000 --set pretrain.seed_steps=1000 --set
pretrain.unsupervised_steps=9000``.

    python benchmarks/agent_overhead.py --steps 120000            # the cpu preset's full run (~1.5 h)
    python benchmarks/agent_overhead.py --steps 120000 --parallel --threads 1   # the same, ~50 min, 2 cores
    python benchmarks/agent_overhead.py --steps 4000 --out benchmarks/results/agent_overhead.json
    python benchmarks/agent_overhead.py --steps 20000 --parallel --threads 1 --before /tmp/before
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

import pbrl_envs  # noqa: F401  (registers the ids)
from pbrl_envs import AlgorithmConfig
from pbrl_envs.benchmark.overhead import OVERHEAD_TARGET
from pbrl_envs.benchmark.sac import TrueRewardSAC
from rime_agent import RIME, RIMEConfig
from rime_agent.presets import resolve
from rime_agent.timing import time_parts


def scaled_config(env_id: str, preset: str, algo: str, steps: int) -> RIMEConfig:
    """The preset resolved for ``env_id``, shortened to ``steps`` with its schedule scaled in proportion."""
    pbrl = gym.make(env_id).unwrapped
    full = resolve(RIMEConfig.preset(preset, algo), pbrl.task, pbrl.protocol, pbrl.feedback_left)
    off = {"run.eval_every": 0, "run.checkpoint_every": 0, "run.progress_bar": False}
    off["run.tensorboard"] = False
    if steps >= full.run.total_steps:
        return full.override({**off, "run.total_steps": steps})
    f = steps / full.run.total_steps
    per_session = full.feedback.per_session
    return full.override(
        {
            **off,
            "run.total_steps": steps,
            "pretrain.seed_steps": max(100, round(f * full.pretrain.seed_steps)),
            "pretrain.unsupervised_steps": max(100, round(f * full.pretrain.unsupervised_steps)),
            "feedback.total": max(per_session, round(f * full.feedback.total / per_session) * per_session),
            "feedback.every": full.feedback.every,
            "feedback.spread_budget": True,
        }
    )


def time_rime(env_id: str, config: RIMEConfig, seed: int) -> tuple[float, RIME]:
    """Seconds of ``RIME.learn`` (building the agent excluded; its run directory is thrown away)."""
    with tempfile.TemporaryDirectory(prefix="rime_overhead_") as run_dir:
        agent = RIME(env_id, config, seed=seed, run_dir=run_dir)
        start = time.perf_counter()
        agent.learn()
        return time.perf_counter() - start, agent


def time_sac(env_id: str, config: RIMEConfig, seed: int, threads: int | None = None) -> float:
    """Seconds of SB3 ``SAC.learn`` on the true reward with the RIME config's SAC settings (``sac``)."""
    sac = config.sac
    settings = {
        "net_arch": tuple(sac.net_arch), "learning_rate": sac.learning_rate, "batch_size": sac.batch_size,
        "learning_starts": config.pretrain.seed_steps, "gamma": sac.gamma, "tau": sac.tau,
        "init_temperature": sac.init_temperature,
    }  # fmt: skip
    run = AlgorithmConfig(
        total_steps=config.run.total_steps, preset=config.preset_name, overrides=settings, threads=threads,
        device=config.run.device,
    )  # fmt: skip
    agent = TrueRewardSAC(gym.make(env_id, reveal_reward=True), seed, run)
    start = time.perf_counter()
    agent.learn(config.run.total_steps)
    return time.perf_counter() - start


_BEFORE = """
import importlib.util, json, sys
import torch
tree, env, preset, algo, steps, seed, threads = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], *map(
    int, sys.argv[5:8])
sys.path.insert(0, tree)
spec = importlib.util.spec_from_file_location("overhead_before", tree + "/benchmarks/agent_overhead.py")
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
import rime_agent
assert rime_agent.__file__.startswith(tree), rime_agent.__file__
if threads:
    torch.set_num_threads(threads)
overrides = json.loads(sys.argv[8])
config = module.scaled_config(env, preset, algo, steps)
seconds, agent = module.time_rime(env, config.override(overrides) if overrides else config, seed)
parts = module.time_parts(agent.timers.state_dict())
parts["loop_and_other"] = seconds - sum(parts.values())
print(json.dumps({"rime_seconds": seconds, "parts_seconds": parts, "sessions": agent.sessions,
                  "labels": agent.pbrl.feedback_used}))
"""
"""Runs in a subprocess in ``--before``'s checkout: its RIME, timed by its own benchmark functions."""


def start_before(
    tree: Path,
    env_id: str,
    preset: str,
    algo: str,
    steps: int,
    seed: int,
    threads: int | None,
    overrides: dict[str, Any],
) -> subprocess.Popen[str]:
    """Start the ``--before`` checkout's RIME run in a subprocess (``_BEFORE``); returns the process."""
    tree = tree.resolve()
    argv = [str(tree), env_id, preset, algo, str(steps), str(seed), str(threads or 0), json.dumps(overrides)]
    environment = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.Popen([sys.executable, "-c", _BEFORE, *argv], cwd=tree, env=environment,
                            stdout=subprocess.PIPE, text=True)  # fmt: skip


def print_parts(name: str, seconds: float, sac_seconds: float, parts: dict[str, float]) -> None:
    """A run's seconds, ratio to SAC and where its time went."""
    ratio = seconds / sac_seconds
    print(f"  {name:<9} {seconds:8.1f} s   ratio {ratio:.3f} (target <= {OVERHEAD_TARGET})")
    print(f"  where the {name} run's time went:")
    for part, part_seconds in parts.items():
        print(f"    {part:<26} {part_seconds:8.2f} s  {100 * part_seconds / seconds:5.1f} %")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="PbRL/Walker-walk-mistake0.3-v0")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--algo", default="rime")
    parser.add_argument("--steps", type=int, default=120_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--parallel", action="store_true", help="run SAC in a second process meanwhile")
    parser.add_argument(
        "--before",
        type=Path,
        default=None,
        help="a checkout whose RIME runs in a third process at the same time (before/after)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=JSON",
        help="override a field after the scaling (repeatable), e.g. pretrain.seed_steps=1000",
    )
    parser.add_argument("--out", type=Path, default=None, help="also write the results as JSON")
    args = parser.parse_args()
    overrides = {key: json.loads(value) for key, _, value in (item.partition("=") for item in args.set)}
    if args.threads:
        torch.set_num_threads(args.threads)

    config = scaled_config(args.env, args.preset, args.algo, args.steps)
    if overrides:
        config = config.override(overrides)
    before = None
    if args.before is not None:
        before = start_before(
            args.before, args.env, args.preset, args.algo, args.steps, args.seed, args.threads, overrides
        )
    if args.parallel:
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            sac_future = pool.submit(time_sac, args.env, config, args.seed, args.threads)
            rime_seconds, agent = time_rime(args.env, config, args.seed)
            sac_seconds = sac_future.result()
    else:
        rime_seconds, agent = time_rime(args.env, config, args.seed)
        sac_seconds = time_sac(args.env, agent.config, args.seed, args.threads)
    parts = time_parts(agent.timers.state_dict())
    parts["loop_and_other"] = rime_seconds - sum(parts.values())
    before_result = None
    if before is not None:
        out, _ = before.communicate()
        if before.returncode:
            raise SystemExit(f"the --before run failed (exit {before.returncode})")
        before_result = json.loads(out.strip().splitlines()[-1])

    print(f"{args.algo} vs SB3 SAC on the true reward: {args.env}, preset {args.preset}, {args.steps} steps")
    print(
        f"  schedule: seed {config.pretrain.seed_steps} + pre-training {config.pretrain.unsupervised_steps} "
        f"steps, {agent.sessions} sessions, {agent.pbrl.feedback_used} labels, torch threads "
        f"{torch.get_num_threads()}, {'in parallel' if args.parallel else 'one after the other'}"
    )
    print(f"  SB3 SAC   {sac_seconds:8.1f} s")
    print_parts(args.algo, rime_seconds, sac_seconds, parts)
    if before_result is not None:
        print(f"  --before {args.before} at the same time:")
        print_parts("before", before_result["rime_seconds"], sac_seconds, before_result["parts_seconds"])
    if args.out is not None:
        result = {
            "command": "python benchmarks/agent_overhead.py " + " ".join(sys.argv[1:]),
            "env": args.env, "preset": args.preset, "algo": args.algo, "steps": args.steps, "seed": args.seed,
            "threads": torch.get_num_threads(), "parallel": args.parallel, "overrides": overrides,
            "sac_seconds": sac_seconds,
            "rime_seconds": rime_seconds, "ratio": rime_seconds / sac_seconds, "parts_seconds": parts,
            "sessions": agent.sessions, "labels": agent.pbrl.feedback_used,
        }  # fmt: skip
        if before_result is not None:
            before_result["ratio"] = before_result["rime_seconds"] / sac_seconds
            result["before"] = {"tree": str(args.before), **before_result}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
