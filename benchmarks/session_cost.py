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

With ``--schedule N [N ...]`` it times whole schedules instead: one learner through ``max(N)`` sessions of
the task's session size (its mistake-0.3 protocol's), each adding that many synthetic pairs and training
``--epochs`` epochs on every pair held, as a run's sessions do (no warm-up session: a run's first session
starts cold too). A schedule of ``N`` sessions is the first ``N`` of them, so every schedule is measured in
the same run, and their ratio is read off it; the minutes are scaled to the preset's epochs a session.

    python benchmarks/session_cost.py --out benchmarks/results/session_cost.json
    python benchmarks/session_cost.py --schedule 10 21 \
        --out benchmarks/results/session_cost_metaworld_density.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import pbrl_envs
from pbrl_envs import RewardLearnerConfig
from pbrl_envs.benchmark.cell import provenance, write_json
from rime_agent.config import RIMEConfig
from rime_agent.preferences import PreferenceDataset
from rime_agent.reward_learners import rime_config
from rime_agent.reward_model import RewardEnsemble
from rime_agent.reward_training import RewardTrainer, build_reward_learner


def reward_config(
    task: str, algo: str, labels: int, per_session: int, overrides: tuple[tuple[str, object], ...]
) -> RIMEConfig:
    """The ``cpu`` preset of ``algo`` with ``overrides``, resolved as the reward track resolves a learner's.

    The labels and sessions are the benchmark's, so what depends on them (the learning-rate warm-up) is
    derived as for an agent that asks ``labels`` labels in sessions of ``per_session``.
    """
    env = gym.make(pbrl_envs.env_id(task, "oracle")).unwrapped
    spec = RewardLearnerConfig(
        task=task, obs_dim=env.observation_space.shape[0], act_dim=env.action_space.shape[0],
        segment_length=env.segment_length, labels=labels, per_session=per_session, overrides=dict(overrides),
    )  # fmt: skip
    env.close()
    return rime_config(algo, spec, {})


def warmed_up_learner(
    task: str, algo: str, labels: int, epochs: int, seed: int
) -> tuple[RewardEnsemble, RewardTrainer, PreferenceDataset]:
    """The agent's reward learning for ``task`` after a 1-epoch warm-up session, and its synthetic data.

    ``labels`` pairs of random segments of the task's shapes, labelled by a hidden linear reward through a
    mistake-0.3 teacher; the ``cpu`` preset of ``algo`` with ``epochs`` epochs a session (set on the
    trainer after the warm-up, which gives the optimiser its state and the discriminator its first
    statistics).
    """
    config = reward_config(
        task, algo, labels, labels, (("reward.max_epochs", epochs), ("reward.min_epochs", epochs))
    )
    obs, act, answer = synthetic_pairs(task, labels, seed)
    _, length, obs_dim = obs.shape[1:]
    ids = np.arange(labels)
    data = PreferenceDataset(length, obs_dim, act_dim := act.shape[-1])
    data.add(obs[0], act[0], obs[1], act[1], answer, ids, ids, ids + labels)
    model, trainer = build_reward_learner(config, obs_dim, act_dim, torch.Generator().manual_seed(seed))
    trainer.max_epochs = trainer.min_epochs = 1
    trainer.train_session(data)  # warm-up
    trainer.max_epochs = trainer.min_epochs = epochs
    return model, trainer, data


def synthetic_pairs(task: str, labels: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``labels`` pairs of random segments of ``task``'s shapes and their mistake-0.3 labels.

    Returns ``obs (2, labels, H, obs_dim)``, ``act (2, labels, H, act_dim)`` and the labels, given by a
    hidden linear reward of the observations through a mistake-0.3 teacher seeded with ``seed``.
    """
    env = gym.make(pbrl_envs.env_id(task, "oracle")).unwrapped
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    length = env.segment_length  # the labelled segments; the agent stores no margin without SURF
    env.close()
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(2, labels, length, obs_dim)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(2, labels, length, act_dim)).astype(np.float32)
    weights = rng.normal(size=obs_dim).astype(np.float32)
    rewards = obs @ weights  # (2, N, H)
    teacher = pbrl_envs.make_teacher("mistake0.3", seed=seed)
    ids = np.arange(labels)
    return obs, act, teacher.label(rewards[0], rewards[1], ids, ids + labels, float(rewards.mean())).labels


def timed_schedule(
    task: str, algo: str, sessions: int, per_session: int, epochs: int, seed: int
) -> list[dict[str, float]]:
    """Seconds of each of ``sessions`` sessions of one learner, each adding ``per_session`` pairs.

    Every session trains exactly ``epochs`` epochs on every pair held so far, as a run's sessions train on
    every label asked; the config is the ``cpu`` preset of ``algo`` resolved for a budget of
    ``sessions * per_session`` labels in sessions of ``per_session``.
    """
    labels = sessions * per_session
    config = reward_config(
        task, algo, labels, per_session, (("reward.max_epochs", epochs), ("reward.min_epochs", epochs))
    )
    obs, act, answer = synthetic_pairs(task, labels, seed)
    _, length, obs_dim = obs.shape[1:]
    data = PreferenceDataset(length, obs_dim, act_dim := act.shape[-1])
    _, trainer = build_reward_learner(config, obs_dim, act_dim, torch.Generator().manual_seed(seed))
    rows = []
    for k in range(sessions):
        new = slice(k * per_session, (k + 1) * per_session)
        ids = np.arange(new.start, new.stop)
        data.add(obs[0, new], act[0, new], obs[1, new], act[1, new], answer[new], ids, ids, ids + labels)
        start = time.perf_counter()
        stats = trainer.train_session(data)
        rows.append({"session": k + 1, "labels": len(data), "epochs": stats.epochs,
                     "seconds": time.perf_counter() - start})  # fmt: skip
    return rows


def schedule_minutes(rows: list[dict[str, float]], sessions: int, epochs: tuple[int, ...]) -> list[float]:
    """Minutes of the first ``sessions`` of ``rows``, each scaled from its measured to ``epochs`` epochs."""
    seconds = sum(r["seconds"] / r["epochs"] for r in rows[:sessions])
    return [seconds * e / 60 for e in epochs]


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
    parser.add_argument(
        "--schedule",
        type=int,
        nargs="+",
        default=None,
        help="time whole schedules of these many sessions (the first is the baseline)",
    )
    parser.add_argument(
        "--per-session",
        type=int,
        default=None,
        help="labels a session with --schedule (default: the task's mistake-0.3 protocol)",
    )
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if min(args.labels) < 1 or args.epochs < 1:
        parser.error(f"--labels and --epochs must be >= 1, got {args.labels} and {args.epochs}")
    if min(args.schedule or [1]) < 1 or (args.per_session is not None and args.per_session < 1):
        parser.error(f"--schedule and --per-session must be >= 1, got {args.schedule} and {args.per_session}")
    torch.set_num_threads(args.threads)
    protocol = pbrl_envs.protocol_for(args.task, 0.3)
    preset = reward_config(args.task, "rime", protocol.total_feedback, protocol.feedback_per_session, ())
    result: dict = {"task": args.task, "epochs": args.epochs, "threads": args.threads, "algos": {},
                    "environment": provenance()}  # fmt: skip
    epochs = (preset.reward.min_epochs, preset.reward.max_epochs)
    if args.schedule is not None:
        run_schedules(args, result, args.per_session or protocol.feedback_per_session, epochs)
    else:
        run_sizes(args, result, protocol.feedback_per_session, epochs)
    if args.out is not None:
        unused = {"out"} | ({"labels", "budgets"} if args.schedule is not None else set())
        result["command"] = "python benchmarks/session_cost.py " + " ".join(
            f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in vars(args).items() if k not in unused and v is not None
        ) + f" --out {args.out}"  # fmt: skip
        write_json(args.out, result)
        print(f"\nwrote {args.out}")


def run_schedules(args: argparse.Namespace, result: dict, per_session: int, epochs: tuple[int, int]) -> None:
    """``--schedule``: every schedule's reward training, timed in one learner's sessions per algorithm."""
    result.update(per_session=per_session, preset_epochs=list(epochs))
    print(f"reward training of whole schedules on {args.task}: sessions of {per_session} labels, "
          f"{args.epochs} epochs timed a session, {args.threads} torch thread(s)")  # fmt: skip
    for algo in args.algos:
        rows = timed_schedule(args.task, algo, max(args.schedule), per_session, args.epochs, args.seed)
        minutes = {str(n): schedule_minutes(rows, n, epochs) for n in args.schedule}
        base = str(args.schedule[0])
        ratios = {n: m[0] / minutes[base][0] for n, m in minutes.items()}
        result["algos"][algo] = {"sessions": rows, "schedule_minutes": minutes, "ratio_to_first": ratios}
        print(f"\n{algo}: session | labels held | s/session")
        for r in rows:
            print(f"  {r['session']:>3} | {r['labels']:>6} | {r['seconds']:7.2f}")
        for n, (low, high) in minutes.items():
            print(f"  {n:>3} sessions ({int(n) * per_session} labels), {epochs[0]}-{epochs[1]} epochs each: "
                  f"{low:6.1f} - {high:6.1f} min, {ratios[n]:.2f}x {base} sessions")  # fmt: skip


def run_sizes(args: argparse.Namespace, result: dict, per_session: int, epochs: tuple[int, int]) -> None:
    """The default: one timed session per ``--labels`` size, and candidate budgets' run costs from it."""
    low, high = epochs
    print(f"reward training per session on {args.task}, {args.epochs} epochs, {args.threads} torch thread(s)")
    for algo in args.algos:
        rows = [timed_session(args.task, algo, n, args.epochs, args.seed) for n in args.labels]
        x, y = np.log([r["labels"] for r in rows]), np.log([r["seconds"] for r in rows])
        exponent = float(np.polyfit(x, y, 1)[0])
        largest = rows[-1]["us_per_label_epoch"]
        runs = {str(b): [run_cost(largest, b, per_session, e) for e in (low, high)] for b in args.budgets}
        result["algos"][algo] = {"sessions": rows, "growth_exponent": exponent, "run_minutes": runs}
        print(f"\n{algo}: labels held | s/session | s/epoch | us per label-epoch")
        for r in rows:
            print(f"  {r['labels']:>6} | {r['seconds']:9.2f} | {r['seconds'] / r['epochs']:7.2f} | "
                  f"{r['us_per_label_epoch']:7.1f}")  # fmt: skip
        print(f"  growth exponent (1 = linear): {exponent:.2f}")
        print(f"  a run's reward training, sessions of {per_session}, {low}-{high} epochs each:")
        for budget, (a, b) in runs.items():
            print(f"    {int(budget):>6} labels: {a:6.1f} - {b:6.1f} min")


if __name__ == "__main__":
    main()
