"""Reward learning under noisy labels, without RL: a thin call of the reward track (``pbrl-bench reward``).

The harness this script was (issues 4, 17, 21, 40) is now the reward-learning track,
:mod:`pbrl_envs.reward_track`: fixed pools of segments from a uniform-random policy and three snapshots
of a ground-truth SAC run, the mistake teacher at each ``--eps`` on uniformly drawn training pairs,
every method's reward learning exactly as the agent trains it, held-out agreement (all pairs and
clear-gap pairs), Spearman, corruption detection, gap bins. This script maps its options onto a
:class:`~pbrl_envs.reward_track.sweep.RewardSweep` (:func:`sweep_of`: ``--methods`` by their report names
in :data:`METHODS`, ``--eps`` to ``mistakeEPS`` teachers, the pool, label and epoch options to the plan
and the learners' settings), runs it into ``--out`` (resumable: finished cells are skipped) and writes
the track's report there. The one thing it keeps of its own is training the SAC snapshots a task's
pool needs, when the cache lacks them (:func:`sac_snapshots`).

    python benchmarks/reward_robustness.py --tasks Walker-walk --seeds 0 --eps 0 0.3 --out /tmp/rr  # quick

Retired with the harness: ``--merge`` (a sweep folder resumes and grows instead), ``--gap-bins`` (every
cell records its gap bins), the per-pair ``pairs/*.npz`` and the KL columns. The committed outputs of the
harness (``benchmarks/results/reward_robustness*/``, ``metaworld_reward_epochs/``) stay as they were
made; their commands in ``benchmarks/results/README.md`` ran the harness at the commits they name.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import pbrl_envs

if TYPE_CHECKING:
    from pbrl_envs.reward_track.sweep import RewardSweep

METHODS: dict[str, str] = {
    "CE (PEBBLE)": "pebble",
    "RIME (official)": "rime",
    "RIME (paper)": "rime-paper",
    "RIME (official, no first-session flips)": "rime_agent.reward_learners:RimeNoFirstSessionFlips",
    "ADT": "adt",
    "MAE": "mae",
    "t-CE": "tce",
    "LS": "ls",
    "RIME + warm start (official)": "rime_agent.reward_learners:RimeWarmStart",
    "RIME + warm start (paper)": "rime_agent.reward_learners:RimeWarmStartPaper",
}
"""Report name -> the reward track's learner."""
SNAPSHOT_STEPS = (3000, 8000, 20000)
"""Ground-truth SAC snapshots (env steps); with the random policy, four levels of quality."""
CACHE = Path("benchmarks/results/reward_robustness/cache")
"""The repository's cache: its ``snapshots/`` hold every reference task's."""


def sac_snapshots(task: str, snapshots: Path, seed: int = 0) -> list[Path]:
    """The cached actor weights of a ground-truth SAC run on ``task`` (trained here when missing)."""
    paths = [snapshots / f"{task}_sac_{steps}.npz" for steps in SNAPSHOT_STEPS]
    if all(p.exists() for p in paths):
        return paths
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    snapshots.mkdir(parents=True, exist_ok=True)
    env = gym.make(pbrl_envs.env_id(task, "oracle"), reveal_reward=True)
    model = SAC("MlpPolicy", env, learning_rate=1e-3, batch_size=128, learning_starts=1000, seed=seed,
                policy_kwargs={"net_arch": [128, 128]}, device="cpu")  # fmt: skip

    class Save(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in SNAPSHOT_STEPS:
                weights = {k: v.cpu().numpy() for k, v in model.actor.state_dict().items()}
                np.savez_compressed(paths[SNAPSHOT_STEPS.index(self.num_timesteps)], **weights)
            return True

    model.learn(max(SNAPSHOT_STEPS), callback=Save())
    return paths


def invalid_options(args: argparse.Namespace) -> str | None:
    """What is wrong with the parsed options: one line naming the value and what is allowed, or None."""
    unknown = [t for t in args.tasks if t not in pbrl_envs.TASKS]
    if unknown:
        return f"--tasks: unknown {', '.join(unknown)}; allowed: the tasks of pbrl_envs.TASKS, e.g. Hammer"
    if any(not 0.0 <= e <= 1.0 for e in args.eps):
        return f"--eps: {', '.join(str(e) for e in args.eps if not 0.0 <= e <= 1.0)} outside [0, 1]"
    least = {"labels": 1, "per_session": 1, "hidden": 1, "held_out_pairs": 1, "threads": 1, "episodes": 3,
             "max_epochs": 1, "min_epochs": 1, "seeds": 0, "warm_steps": 1}  # fmt: skip
    for name, minimum in least.items():
        values = getattr(args, name)
        for value in values if isinstance(values, list) else [values]:
            if value is not None and value < minimum:
                why = " (every third episode is held out)" if name == "episodes" else ""
                return f"--{name.replace('_', '-')} {value}: at least {minimum}{why}"
    if args.per_session > args.labels:
        return f"--per-session {args.per_session} exceeds --labels {args.labels}"
    if args.noise < 0 or args.clear_gap < 0:
        return f"--noise {args.noise} and --clear-gap {args.clear_gap}: both must be >= 0"
    if None not in (args.max_epochs, args.min_epochs) and args.min_epochs > args.max_epochs:
        return f"--min-epochs {args.min_epochs} exceeds --max-epochs {args.max_epochs}"
    return None


def build_parser() -> argparse.ArgumentParser:
    """The script's options."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(pbrl_envs.PAPER_TASKS))
    parser.add_argument("--eps", nargs="+", type=float, default=[0.0, 0.1, 0.2, 0.3, 0.4])
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--labels", type=int, default=2000, help="labels per model")
    parser.add_argument("--per-session", type=int, default=100, help="labels per feedback session")
    parser.add_argument("--episodes", type=int, default=6, help="episodes per policy in the pool")
    parser.add_argument("--noise", type=float, default=0.3, help="std of the snapshot policies' action noise")
    parser.add_argument("--held-out-pairs", type=int, default=5000)
    parser.add_argument(
        "--clear-gap",
        type=float,
        default=0.5,
        help="a clear pair's true returns differ by this many held-out return stds",
    )
    parser.add_argument("--hidden", type=int, default=256, help="reward network width (the agent's: 256)")
    parser.add_argument(
        "--max-epochs",
        type=int,
        default=None,
        help="epochs per session at most (default: the preset's, the official 50 / 10)",
    )
    parser.add_argument(
        "--min-epochs",
        type=int,
        default=None,
        help="epochs per session at least (default: the preset's, the official 17 / 7)",
    )
    parser.add_argument(
        "--warm-steps",
        type=int,
        default=None,
        help="warm-start calls of the warm-started methods (default: the track's, 1000)",
    )
    parser.add_argument("--cache", type=Path, default=CACHE, help="pools and snapshots (CACHE/snapshots)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--workers", type=int, default=None, help="cells side by side (default: the CPUs)")
    return parser


def sweep_of(args: argparse.Namespace) -> RewardSweep:
    """The reward sweep the options describe (the track is imported here: ``--help`` stays fast)."""
    from pbrl_envs.reward_track.cells import RewardPlan
    from pbrl_envs.reward_track.sweep import RewardSweep

    settings: dict[str, object] = {"reward.hidden_dim": args.hidden}
    for key, value in (("reward.max_epochs", args.max_epochs), ("reward.min_epochs", args.min_epochs)):
        if value is not None:
            settings[key] = value
    learners = [METHODS[m] for m in args.methods]
    overrides = {learner: dict(settings) for learner in learners}
    if args.warm_steps is not None:
        for learner in learners:
            if "WarmStart" in learner:
                overrides[learner]["warm_start_calls"] = args.warm_steps
    plan = RewardPlan(labels=args.labels, per_session=args.per_session, heldout_pairs=args.held_out_pairs,
                      clear_gap=args.clear_gap, episodes=args.episodes, action_noise=args.noise,
                      threads=args.threads, overrides=overrides, cache=str(args.cache),
                      snapshots=str(args.cache / "snapshots"))  # fmt: skip
    teachers = [f"mistake{e:g}" for e in args.eps]
    return RewardSweep(learners, args.tasks, teachers, args.seeds, plan)


def main() -> None:
    """Parse the options, train missing snapshots, run the sweep, write its report."""
    args = build_parser().parse_args()
    problem = invalid_options(args)
    if problem:
        raise SystemExit(f"reward_robustness.py: error: {problem}")
    sweep = sweep_of(args)
    for task in args.tasks:
        sac_snapshots(task, args.cache / "snapshots")
    from pbrl_envs.reward_track.report import write_report

    summary = sweep.run(args.out, workers=args.workers)
    print(f"{args.out}: {summary.finished} finished, {summary.failed} failed, {summary.skipped} skipped")
    for key, error in summary.errors.items():
        print(f"  failed: {key}: {error}")
    print(f"wrote {write_report(args.out)}")


if __name__ == "__main__":
    main()
