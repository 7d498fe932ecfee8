"""Reward training's cost per feedback session as the labelled set grows (issue 17).

Every session trains the ensemble on every label held so far, so its cost should grow linearly with the
labels held; a run's total then grows with the square of its session count, which is what a Meta-World
protocol of many sessions pays. This measures it on the agent's own reward learning
(``build_reward_learner`` and ``RewardTrainer.train_session``, the ``cpu`` preset resolved for ``--task``)
with synthetic segments of the task's shapes, for each ``--labels`` size:

1. ``N`` pairs of random segments, labelled by a hidden linear reward through a mistake-0.3 teacher;
2. one warm-up session of one epoch (the optimiser's state, the discriminator's first statistics);
3. the timed session: exactly ``--epochs`` epochs (``reward.min_epochs = reward.max_epochs``).

It prints seconds per session and per epoch, microseconds per label and epoch, the growth exponent (the
slope of log seconds against log labels; 1 is linear), and what a whole run's reward training would cost
for candidate budgets at the task's session size and the preset's epochs (each session's cost read off the
measured per-label cost). One torch thread, as the runner's cells.

    python benchmarks/session_cost.py --out benchmarks/results/session_cost.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from reward_robustness import reward_config

import pbrl_envs
from pbrl_envs.benchmark.cell import provenance, write_json
from rime_agent.preferences import PreferenceDataset
from rime_agent.reward_model import RewardEnsemble
from rime_agent.reward_training import RewardTrainer, build_reward_learner


def warmed_up_learner(
    task: str, algo: str, labels: int, epochs: int, seed: int
) -> tuple[RewardEnsemble, RewardTrainer, PreferenceDataset]:
    """The agent's reward learning for ``task`` after a 1-epoch warm-up session, and its synthetic data.

    ``labels`` pairs of random segments of the task's shapes, labelled by a hidden linear reward through a
    mistake-0.3 teacher; the ``cpu`` preset of ``algo`` with ``epochs`` epochs a session (set on the
    trainer after the warm-up, which gives the optimiser its state and the discriminator its first
    statistics).
    """
    env = gym.make(pbrl_envs.env_id(task, "oracle")).unwrapped
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    length = env.segment_length  # the labelled segments; the agent stores no margin without SURF
    env.close()
    config = reward_config(
        task, algo, labels, labels, (("reward.max_epochs", epochs), ("reward.min_epochs", epochs))
    )
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(seed)
    obs = rng.normal(size=(2, labels, length, obs_dim)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(2, labels, length, act_dim)).astype(np.float32)
    weights = rng.normal(size=obs_dim).astype(np.float32)
    rewards = obs @ weights  # (2, N, H)
    teacher = pbrl_envs.make_teacher("mistake0.3", seed=seed)
    ids = np.arange(labels)
    answer = teacher.label(rewards[0], rewards[1], ids, ids + labels, float(rewards.mean()))
    data = PreferenceDataset(length, obs_dim, act_dim)
    data.add(obs[0], act[0], obs[1], act[1], answer.labels, ids, ids, ids + labels)
    model, trainer = build_reward_learner(config, obs_dim, act_dim, generator)
    trainer.max_epochs = trainer.min_epochs = 1
    trainer.train_session(data)  # warm-up
    trainer.max_epochs = trainer.min_epochs = epochs
    return model, trainer, data


def timed_session(task: str, algo: str, labels: int, epochs: int, seed: int) -> dict[str, float]:
    """Seconds of one ``epochs``-epoch session on ``labels`` synthetic pairs (after a 1-epoch warm-up)."""
    _, trainer, data = warmed_up_learner(task, algo, labels, epochs, seed)
    start = time.perf_counter()
    stats = trainer.train_session(data)
    seconds = time.perf_counter() - start
    return {"labels": len(data), "epochs": stats.epochs, "seconds": seconds,
            "us_per_label_epoch": 1e6 * seconds / (len(data) * stats.epochs)}  # fmt: skip


def run_cost(us_per_label_epoch: float, budget: int, per_session: int, epochs: int) -> float:
    """Minutes of a run's reward training: sessions of ``per_session`` up to ``budget``, ``epochs`` each."""
    held = np.arange(per_session, budget + 1, per_session)
    return float(us_per_label_epoch * 1e-6 * held.sum() * epochs / 60)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="Button-press")
    parser.add_argument("--algos", nargs="+", default=["rime", "pebble"])
    parser.add_argument("--labels", type=int, nargs="+", default=[250, 500, 1000, 2000, 4000, 8000])
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--budgets", type=int, nargs="+", default=[1000, 2000, 5000, 10000, 20000])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if min(args.labels) < 1 or args.epochs < 1:
        parser.error(f"--labels and --epochs must be >= 1, got {args.labels} and {args.epochs}")
    torch.set_num_threads(args.threads)
    protocol = pbrl_envs.protocol_for(args.task, 0.3)
    preset = reward_config(args.task, "rime", protocol.total_feedback, protocol.feedback_per_session, ())
    result: dict = {"task": args.task, "epochs": args.epochs, "threads": args.threads, "algos": {},
                    "environment": provenance()}  # fmt: skip
    print(f"reward training per session on {args.task}, {args.epochs} epochs, {args.threads} torch thread(s)")
    for algo in args.algos:
        rows = [timed_session(args.task, algo, n, args.epochs, args.seed) for n in args.labels]
        x, y = np.log([r["labels"] for r in rows]), np.log([r["seconds"] for r in rows])
        exponent = float(np.polyfit(x, y, 1)[0])
        largest = rows[-1]["us_per_label_epoch"]
        runs = {
            str(b): [run_cost(largest, b, protocol.feedback_per_session, e)
                     for e in (preset.reward.min_epochs, preset.reward.max_epochs)]
            for b in args.budgets
        }  # fmt: skip
        result["algos"][algo] = {"sessions": rows, "growth_exponent": exponent, "run_minutes": runs}
        print(f"\n{algo}: labels held | s/session | s/epoch | us per label-epoch")
        for r in rows:
            print(f"  {r['labels']:>6} | {r['seconds']:9.2f} | {r['seconds'] / r['epochs']:7.2f} | "
                  f"{r['us_per_label_epoch']:7.1f}")  # fmt: skip
        print(f"  growth exponent (1 = linear): {exponent:.2f}")
        print(f"  a run's reward training, sessions of {protocol.feedback_per_session}, "
              f"{preset.reward.min_epochs}-{preset.reward.max_epochs} epochs each:")  # fmt: skip
        for budget, (low, high) in runs.items():
            print(f"    {int(budget):>6} labels: {low:6.1f} - {high:6.1f} min")
    if args.out is not None:
        result["command"] = "python benchmarks/session_cost.py " + " ".join(
            f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in vars(args).items() if k != "out" and v is not None
        ) + f" --out {args.out}"  # fmt: skip
        write_json(args.out, result)
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
