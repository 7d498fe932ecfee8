"""Does a cell's reward ensemble die in tanh saturation? Replays a finished cell's first sessions, measured.

Issue 17's Button-press seed 2 RIME cell trained its reward ensemble at loss ln 2 (= every preference
logit 0) for 85 of its 100 epochs. This rebuilds that cell's agent from its ``config.json`` (same env,
seed, teacher seed and resolved config; run it in the clone pinned at the cell's commit, which makes the
same run), trains it to ``--steps``, and records, for each member on every labelled step:

- the pre-activation ``z`` of the output ``tanh``: mean, std, min, max, and the fraction with ``|z| > 3``
  (``tanh'(z) < 0.01``: the gradient to the network is cut a hundredfold or more);
- the mean gain ``tanh'(z) = 1 - tanh(z)^2``, and the std of the rewards themselves (0: a constant reward,
  so every logit is 0 and the loss is ln 2);
- the norm of the output layer's weights, and the mean L1 norm of its input (the last hidden layer): one
  Adam step, which moves each weight by about the learning rate whatever the gradient's size, can move
  ``z`` by up to the learning rate times that norm;

after the warm start (before session 1), after every epoch, and at each session's end; and of the warm
start, the fraction of its regression targets at exactly +1 or -1 (the clip of ``rime_agent.intrinsic
.normalise``, which in float32 is the closed ``[-1, 1]``). Each epoch's loss is compared with the cell's
own ``epochs.csv``: equal losses show that the replay is the run that collapsed. ``--set`` overrides
config fields for a counterfactual replay (e.g. ``warm_start.delta=0.05``).

    python benchmarks/reward_saturation.py \\
        --cell benchmarks/results/sweep_grid_cpu/cells/rime__PbRL_Button-press-mistake0.3-v0__seed2 \\
        --out benchmarks/results/reward_saturation_button_press_s2.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pbrl_envs.benchmark.cell import Cell, RunPlan, _CellRun, cell_protocol, provenance, write_json
from pbrl_envs.benchmark.registry import load_algorithm
from pbrl_envs.benchmark.runs_table import epoch_losses, epochs_at_ln2
from rime_agent import RIME, RIMEConfig
from rime_agent.preferences import PreferenceDataset
from rime_agent.reward_model import RewardEnsemble

SATURATED = 3.0
"""``|z|`` beyond which tanh's slope is under 0.01."""


def member_stats(model: RewardEnsemble, data: PreferenceDataset) -> list[dict[str, float]]:
    """Per member: the output pre-activation's distribution, tanh's mean slope, the rewards' std, the
    output layer's weight norm and the mean L1 norm of its input, over every step of every labelled
    segment."""
    obs0, act0, obs1, act1 = data.pairs
    obs = np.concatenate([obs0.reshape(-1, obs0.shape[-1]), obs1.reshape(-1, obs1.shape[-1])])
    act = np.concatenate([act0.reshape(-1, act0.shape[-1]), act1.reshape(-1, act1.shape[-1])])
    x = torch.cat([torch.from_numpy(obs), torch.from_numpy(act)], dim=-1).to(model.device)
    rows = []
    with torch.no_grad():
        for member in model.members:
            hidden = member[:-2](x)  # the output layer's input: an Adam step moves z by about lr x |hidden|_1
            z = member[-2](hidden).squeeze(-1)
            reward = torch.tanh(z)
            rows.append({
                "z_mean": float(z.mean()), "z_std": float(z.std()), "z_min": float(z.min()),
                "z_max": float(z.max()), "saturated": float((z.abs() > SATURATED).float().mean()),
                "slope": float((1 - reward.pow(2)).mean()), "reward_std": float(reward.std()),
                "out_weight_norm": float(member[-2].weight.norm()),
                "hidden_l1": float(hidden.abs().sum(dim=-1).mean()),
            })  # fmt: skip
    return rows


def replay(cell: Path, steps: int, overrides: dict[str, Any]) -> dict[str, Any]:
    """Train the cell's agent to ``steps`` with the instruments on; returns what they recorded."""
    meta = json.loads((cell / "work" / "config.json").read_text())
    config = RIMEConfig.from_dict(meta["config"]).override(
        {"run.progress_bar": False, "run.tensorboard": False, "run.checkpoint_every": 0, **overrides}
    )
    with tempfile.TemporaryDirectory(prefix="reward_saturation_") as run_dir:
        timeline, targets = _instrumented_run(meta, config, steps, Path(run_dir))
    logged = epoch_losses(cell)
    matched = [abs(r["loss"] - logged[r["epoch"]]) <= 1e-4 * max(1.0, abs(logged[r["epoch"]]))
               for r in timeline if r["when"] == "epoch" and r["epoch"] in logged]  # fmt: skip
    return {
        "cell": str(cell), "env_id": meta["env_id"], "seed": meta["seed"], "steps": steps,
        "overrides": overrides, "warm_start_targets": targets,
        "epochs_matching_cell": f"{sum(matched)}/{len(matched)}", "timeline": timeline,
    }  # fmt: skip


def replay_fresh(env_id: str, algo: str, seed: int, steps: int, overrides: dict[str, Any]) -> dict[str, Any]:
    """The first ``steps`` of the ``cpu`` cell ``pbrl-bench`` would run today (same env, teacher seed,
    protocol and resolved config, built by the runner's own code), measured; with the pass criteria."""
    cell = Cell(algo=algo, env_id=env_id, seed=seed)
    plan = RunPlan(preset="cpu", overrides={algo: overrides} if overrides else {})
    with tempfile.TemporaryDirectory(prefix="reward_saturation_") as cell_dir:
        protocol = cell_protocol(env_id, plan)
        run = _CellRun.build(cell, plan, Path(cell_dir), load_algorithm(algo), protocol, False)
        timeline, targets = _instrument(run.agent, steps)
        run.close()
    result = {
        "env_id": env_id, "algo": algo, "seed": seed, "steps": steps, "overrides": overrides,
        "protocol": {"total_feedback": protocol.total_feedback, "per_session": protocol.feedback_per_session,
                     "every": protocol.feedback_every},
        "resolved_config": run.agent.config_dict(), "warm_start_targets": targets, "timeline": timeline,
    }  # fmt: skip
    return {**result, "criteria": criteria(timeline)}


def criteria(timeline: list[dict[str, Any]]) -> dict[str, Any]:
    """Issue 40's replay criteria: session 1's first epoch flips at most 10%, session 2's first epoch
    loss below 1.5, no epoch at ln 2 (within 0.001), every member's saturated share below 10%."""
    epochs = [row for row in timeline if row["when"] == "epoch"]
    first = {row["session"]: row for row in reversed(epochs)}
    labels = {row["session"]: row["labels"] for row in timeline if row["when"] == "before"}
    flips = first[1]["flipped"] / labels[1] if 1 in first else math.nan
    loss2 = first[2]["loss"] if 2 in first else math.nan
    at_ln2 = epochs_at_ln2(row["loss"] for row in epochs)
    saturated = max((m["saturated"] for row in timeline for m in row["members"]), default=math.nan)
    return {
        "session1_first_epoch_flipped": flips, "session2_first_epoch_loss": loss2, "epochs_at_ln2": at_ln2,
        "epochs": len(epochs), "max_saturated_share": saturated,
        "passes": bool(flips <= 0.10 and loss2 < 1.5 and at_ln2 == 0 and saturated < 0.10),
    }  # fmt: skip


def _instrumented_run(
    meta: dict[str, Any], config: RIMEConfig, steps: int, run_dir: Path
) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """The run with the reward trainer's warm start, sessions and epochs measured: (timeline, targets)."""
    agent = RIME(meta["env_id"], config, seed=meta["seed"], run_dir=run_dir, env_kwargs=meta["env_kwargs"])
    timeline, targets = _instrument(agent, steps)
    agent.env.close()
    return timeline, targets


def _instrument(agent: RIME, steps: int) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """Train ``agent`` to ``steps`` with its warm start, sessions and epochs measured: (timeline, targets)."""
    trainer = agent.trainer
    targets = {"count": 0, "at_plus_one": 0, "at_minus_one": 0}
    timeline: list[dict[str, Any]] = []
    current: dict[str, Any] = {}
    warm_start_step, train_session, run_epoch = trainer.warm_start_step, trainer.train_session, trainer._epoch

    def counted_warm_start(
        obs: torch.Tensor, act: torch.Tensor, target: torch.Tensor, scale: float = 0.5
    ) -> float:
        targets["count"] += target.numel()
        targets["at_plus_one"] += int((target >= 1.0).sum())
        targets["at_minus_one"] += int((target <= -1.0).sum())
        return warm_start_step(obs, act, target, scale)

    def measured_session(data: PreferenceDataset) -> Any:
        current["data"] = data
        timeline.append({"when": "before", "session": trainer.sessions + 1, "epoch": None,
                         "labels": len(data), "step": agent.step,
                         "members": member_stats(agent.reward_model, data)})  # fmt: skip
        first = len(timeline)
        stats = train_session(data)
        for row, epoch in zip(timeline[first:], stats.trajectory, strict=True):
            row.update(loss=epoch.loss, accuracy=epoch.accuracy, trusted=epoch.trusted, flipped=epoch.flipped)
        return stats

    def measured_epoch(*args: Any, **kwargs: Any) -> Any:
        result = run_epoch(*args, **kwargs)
        timeline.append({"when": "epoch", "session": trainer.sessions + 1, "epoch": trainer.epochs,
                         "members": member_stats(agent.reward_model, current["data"])})  # fmt: skip
        return result

    trainer.warm_start_step, trainer.train_session, trainer._epoch = (
        counted_warm_start, measured_session, measured_epoch
    )
    agent.learn(steps)
    return timeline, targets


def summary_lines(result: dict[str, Any]) -> list[str]:
    """One line per measurement: epoch, loss (cell's match), each member's saturated fraction and slope."""
    t = result["warm_start_targets"]
    lines = [
        f"warm-start targets: {t['count']} ({t['at_plus_one'] / max(t['count'], 1):.3%} at +1, "
        f"{t['at_minus_one'] / max(t['count'], 1):.3%} at -1); epochs matching the cell's losses: "
        f"{result.get('epochs_matching_cell', '-')}"
    ]
    for row in result["timeline"]:
        where = f"s{row['session']} " + ("before" if row["when"] == "before" else f"epoch {row['epoch']}")
        loss = f" loss {row['loss']:.4f}" if "loss" in row else ""
        members = "  ".join(
            f"sat {m['saturated']:.2f} slope {m['slope']:.3f} z {m['z_mean']:+.1f}±{m['z_std']:.1f} "
            f"|h| {m['hidden_l1']:.0f}"
            for m in row["members"]
        )
        lines.append(f"{where:>16}{loss:>14}  {members}")
    return lines


def final_stats(cell: Path) -> dict[str, Any]:
    """The finished cell's last reward ensemble (``work/checkpoint``), measured on its labelled steps, with
    its final metric (``record.json``) and how many of its epochs trained at loss ln 2 (within 0.001)."""
    work = cell / "work"
    meta = json.loads((work / "config.json").read_text())
    reward = RIMEConfig.from_dict(meta["config"]).reward
    prefs = dict(np.load(work / "checkpoint" / "preferences.npz"))
    obs_dim, act_dim = prefs["obs0"].shape[-1], prefs["act0"].shape[-1]
    data = PreferenceDataset(prefs["obs0"].shape[1], obs_dim, act_dim)
    data.load_state_dict(prefs)
    model = RewardEnsemble(obs_dim, act_dim, reward.ensemble_size, reward.hidden_dim, reward.hidden_layers)
    model.load_state_dict(torch.load(work / "checkpoint" / "state.pt", weights_only=True)["trainer"]["model"])
    losses = list(epoch_losses(cell).values())
    record = json.loads((cell / "record.json").read_text())
    return {
        "sweep": cell.parent.parent.name, "cell": cell.name, "algo": meta["config"]["algo"],
        "env_id": meta["env_id"], "seed": meta["seed"],
        "final": record["final"], "epochs": len(losses),
        "epochs_at_ln2": epochs_at_ln2(losses),
        "members": member_stats(model, data),
    }  # fmt: skip


def final_lines(rows: list[dict[str, Any]]) -> list[str]:
    """One line per finished cell: final metric, epochs at ln 2, each member's saturated fraction."""
    lines = []
    for row in rows:
        members = "  ".join(
            f"sat {m['saturated']:.2f} slope {m['slope']:.3f} |h| {m['hidden_l1']:.0f}"
            for m in row["members"]
        )
        lines.append(
            f"{row['algo']:>12} {row['env_id']:<34} s{row['seed']}  final {row['final']:7.1f}  "
            f"ln2 {row['epochs_at_ln2']:3d}/{row['epochs']:<3d}  {members}"
        )
    return lines


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``key=value`` pairs, values read as JSON where they parse (numbers, booleans) and as text otherwise."""
    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set takes key=value (e.g. warm_start.delta=0.05), got {item!r}")
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            overrides[key] = value
    return overrides


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--cell", type=Path, nargs="+", help="finished cells' folders (work/)")
    source.add_argument("--fresh", nargs=3, metavar=("ENV_ID", "ALGO", "SEED"),
                        help="replay the cpu cell pbrl-bench would run today (no finished cell needed)")
    parser.add_argument("--final", action="store_true",
                        help="measure each cell's last reward ensemble from its checkpoint (no replay)")
    parser.add_argument("--steps", type=int, default=20000, help="env steps to replay (default 20000)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    parser.add_argument("--out", type=Path, help="JSON file to write")
    args = parser.parse_args(argv)
    if args.fresh is not None:
        env_id, algo, seed = args.fresh
        if not seed.isdigit():
            raise SystemExit(f"--fresh takes ENV_ID ALGO SEED with SEED a non-negative int, got {seed!r}")
        torch.set_num_threads(1)
        result = replay_fresh(env_id, algo, int(seed), args.steps, parse_overrides(args.set))
        print("\n".join(summary_lines(result)))
        print(json.dumps(result["criteria"]))
        if args.out is not None:
            write_json(args.out, {**result, "command": " ".join(sys.argv), "provenance": provenance()})
        return 0
    needed = ("work/config.json", "work/epochs.csv")
    if args.final:
        needed += ("record.json", "work/checkpoint/state.pt", "work/checkpoint/preferences.npz")
    for cell in args.cell:
        for name in needed:
            if not (cell / name).is_file():
                raise SystemExit(f"--cell {cell} has no {name} (a finished cell's folder is needed)")
    if not args.final and len(args.cell) != 1:
        raise SystemExit(f"a replay takes one --cell, got {len(args.cell)} (--final measures several)")
    if args.steps < 1:
        raise SystemExit(f"--steps must be a positive number of env steps, got {args.steps}")
    torch.set_num_threads(1)
    if args.final:
        rows = [final_stats(cell) for cell in args.cell]
        print("\n".join(final_lines(rows)))
        result: dict[str, Any] = {"cells": rows}
    else:
        result = replay(args.cell[0], args.steps, parse_overrides(args.set))
        print("\n".join(summary_lines(result)))
    if args.out is not None:
        write_json(args.out, {**result, "command": " ".join(sys.argv), "provenance": provenance()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
