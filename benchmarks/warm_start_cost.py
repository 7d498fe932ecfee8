"""What the official warm start costs a cpu cell, against the paper's and against SAC's own update.

Issue 40: the official warm start (``warm_start.target official``) takes 5 Adam steps per env step, each on
a fresh replay batch with its own k-NN against the whole buffer, where the paper's Algorithm 1 takes one
step on SAC's batch. This times, in one process and interleaved, one env step's worth of each target's
work (``rime_agent.warm_start.WarmStart.step``, the agent's own code) and one SB3 SAC gradient step at the
``cpu`` preset's networks, on a buffer of real states (uniform-random actions in the env) at several fill
levels of the pre-training phase, and extrapolates to the phase's 9000 steps (the buffer grows from 1000
to 10000 states, so the mean over evenly spaced fill levels is the phase's mean). The official target is
timed twice: as the agent runs it (the fresh batches' k-NN distances looked up in
``rime_agent.intrinsic_cache.BufferKNN``; its update for the one row an env step appends, about 0.5 ms at
10000 rows, is not in the repeats) and with each batch's own k-NN (the code before issue 42).

    python benchmarks/warm_start_cost.py --out benchmarks/results/warm_start_cost.json
    python benchmarks/warm_start_cost.py --envs PbRL/Walker-walk-mistake0.3-v0 --clock cpu \
        --out benchmarks/results/warm_start_cost_knn.json     # issue 42: on a loaded machine
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import pbrl_envs  # noqa: F401  (registers the envs)
from pbrl_envs.benchmark.cell import provenance, write_json
from rime_agent import RIMEConfig
from rime_agent.buffer import PbRLReplayBuffer
from rime_agent.config import WarmStartConfig
from rime_agent.intrinsic import StateEntropyReward
from rime_agent.reward_training import build_reward_learner
from rime_agent.sac import make_sac
from rime_agent.warm_start import WarmStart

VARIANTS = {
    "paper (1 x SAC batch 256)": WarmStartConfig(target="paper"),
    "official, cpu (5 x 256)": WarmStartConfig(updates=5, batch_size=256),
    "official, cpu (5 x 256), each batch's own k-NN": WarmStartConfig(updates=5, batch_size=256),
    "official, paper batch (5 x 512 MW / 1024 DMC)": None,  # filled per env
}
PER_BATCH_KNN = {"official, cpu (5 x 256), each batch's own k-NN"}
"""Variants timed with ``WarmStart(..., cached_knn=False)``: the code before the k-NN lists (issue 42)."""


def states(env_id: str, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` observations and actions ``(count, dim)`` of uniform-random actions in ``env_id``."""
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    observations, actions = [], []
    for _ in range(count):
        action = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
        observations.append(obs)
        actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return np.asarray(observations, np.float32), np.asarray(actions, np.float32)


def measure(
    env_id: str, fills: list[int], repeats: int, seed: int, clock: Callable[[], float] = time.perf_counter
) -> dict[str, Any]:
    """Seconds per env step of each variant and of one SAC update, at each buffer fill level.

    ``clock``: wall-clock (``time.perf_counter``), or this process's CPU time (``time.process_time``,
    which other processes on a loaded machine do not inflate).
    """
    obs, act = states(env_id, max(fills), seed)
    env = gym.make(env_id)
    metaworld = env.unwrapped.task.source == "metaworld"
    variants = {**VARIANTS}
    variants["official, paper batch (5 x 512 MW / 1024 DMC)"] = WarmStartConfig(
        updates=5, batch_size=512 if metaworld else 1024
    )
    box = env.observation_space
    # one row more than the largest fill: a full buffer may have wrapped, so the warm start would not
    # look its k-NN up (the agent's buffer holds the whole run)
    buffer = PbRLReplayBuffer(max(fills) + 1, box, env.action_space, seed=seed)
    sac = make_sac(box, env.action_space, net_arch=(256, 256), learning_rate=3e-4, batch_size=256,
                   buffer_size=max(fills), learning_starts=0, seed=seed, buffer_seed=seed, gamma=0.99,
                   tau=0.005, init_temperature=0.1, device="cpu")  # fmt: skip
    sac.replay_buffer = buffer
    rows: dict[str, list[float]] = {name: [] for name in [*variants, "SAC update (256x256, batch 256)"]}
    added = 0
    for fill in fills:
        while added < fill:
            buffer.add_step(obs[added], obs[added], act[added], False, False, added, 0)
            added += 1
        stored = torch.as_tensor(buffer.observations[:fill, 0])
        for name, config in variants.items():
            cfg = RIMEConfig(warm_start=config)
            generator = torch.Generator().manual_seed(0)
            _, trainer = build_reward_learner(cfg, obs.shape[1], act.shape[1], generator)
            intrinsic = StateEntropyReward(log_distance=config.target == "paper")
            cached = name not in PER_BATCH_KNN
            warm = WarmStart(config, trainer, intrinsic, buffer, np.random.default_rng(seed), cached)
            sac_rows = np.random.default_rng(seed).integers(0, fill, 256)
            batch_obs, batch_act = stored[sac_rows], torch.as_tensor(buffer.actions[sac_rows, 0])
            reward = intrinsic(batch_obs, stored)
            warm.step(batch_obs, batch_act, reward)  # warm the allocator (and sync the k-NN lists)
            start = clock()
            for _ in range(repeats):
                warm.step(batch_obs, batch_act, reward)  # SAC's own k-NN is SAC's cost under either target
            rows[name].append((clock() - start) / repeats)
        buffer.sample_reward = lambda o, a, s: torch.zeros(len(o))
        sac.train(gradient_steps=1, batch_size=256)
        start = clock()
        sac.train(gradient_steps=repeats, batch_size=256)
        rows["SAC update (256x256, batch 256)"].append((clock() - start) / repeats)
        buffer.sample_reward = None
    env.close()
    sac_mean = float(np.mean(rows["SAC update (256x256, batch 256)"]))
    return {
        "env_id": env_id, "fills": fills,
        "ms_per_env_step": {name: [1e3 * v for v in values] for name, values in rows.items()},
        "minutes_over_9000_steps": {name: 9000 * float(np.mean(v)) / 60 for name, v in rows.items()},
        "ratio_to_sac_update": {name: float(np.mean(v)) / sac_mean for name, v in rows.items()},
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["PbRL/Button-press-mistake0.3-v0",
                                                      "PbRL/Walker-walk-mistake0.3-v0"])  # fmt: skip
    parser.add_argument("--fills", type=int, nargs="+", default=[1000, 4000, 7000, 10000])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                        help="cpu: this process's CPU time, for a loaded machine")  # fmt: skip
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    if args.repeats < 1 or min(args.fills) < 10:
        raise SystemExit(f"--repeats must be >= 1 and every --fills >= 10, got {args.repeats}, {args.fills}")
    torch.set_num_threads(1)
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    results = [measure(env_id, sorted(args.fills), args.repeats, args.seed, clock) for env_id in args.envs]
    for result in results:
        print(result["env_id"])
        for name, minutes in result["minutes_over_9000_steps"].items():
            ratio = result["ratio_to_sac_update"][name]
            print(f"  {name:<48} {minutes:6.1f} min over 9000 steps  ({ratio:.2f}x a SAC update)")
    if args.out is not None:
        write_json(args.out, {"results": results, "clock": args.clock, "command": " ".join(sys.argv),
                              "provenance": provenance()})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
