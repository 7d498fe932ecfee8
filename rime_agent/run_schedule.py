"""What a run of :class:`rime_agent.RIME` writes, and when: its directory, evaluations, logs, checkpoints.

The functions are handed the agent (:class:`rime_agent.RIME`, which imports this module; nothing here
imports the agent): :class:`Scheduled` names the attributes they read and write, beyond those of a
checkpoint (:class:`rime_agent.persistence.Checkpointed`). The files themselves are
:class:`rime_agent.run_dir.RunDir`'s. After every env step (:func:`on_schedule`)::

    every run.eval_every steps: evaluate on the separate eval env -> evaluations.csv (and a report line)
    every run.log_every steps: a row of training metrics -> metrics.csv
    at the first episode end run.checkpoint_every steps after the last checkpoint: a checkpoint

and at the end of :meth:`rime_agent.RIME.learn` (:func:`finish`): a last evaluation unless the last
step had one, a checkpoint, ``model.pt``, ``summary.json`` and the learning curve.
"""

from __future__ import annotations

import datetime
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rime_agent.persistence import Checkpointed, save_checkpoint
from rime_agent.progress import evaluation_line
from rime_agent.run_dir import RunDir
from rime_agent.timing import time_parts


class Scheduled(Checkpointed, Protocol):
    """What of the agent (:class:`rime_agent.RIME`) the schedule and the files read, beyond a checkpoint."""

    seed_steps: int
    pretrain_end: int
    recent: dict[str, list[float]]
    wall: tuple[float, int]
    """When the current :meth:`rime_agent.RIME.learn` call started: (time.time(), its first step)."""
    run_path: Path | None
    run: RunDir | None
    report: Callable[[str], None] | None

    def evaluate(self, episodes: int | None = None) -> float:
        """The protocol's metric over deterministic episodes on the evaluation env."""
        ...

    def save(self, path: str | Path) -> None:
        """Save the trained agent to one file."""
        ...


def open_run(agent: Scheduled) -> RunDir:
    """The agent's run directory, opened (made, with its ``config.json``, unless it is resumed)."""
    if agent.run is not None:
        return agent.run
    if agent.run_path is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        name = agent.env_id.replace("/", "_")
        agent.run_path = Path(agent.config.run.root) / f"{name}__{agent.config.algo}__s{agent.seed}__{stamp}"
    resuming = (agent.run_path / "config.json").exists()
    agent.run = RunDir(
        agent.run_path, agent.config.run.tensorboard, resume_step=agent.step if resuming else None
    )
    if not resuming:
        meta = {"env_id": agent.env_id, "env_kwargs": agent.env_kwargs, "seed": agent.seed}
        agent.run.write_json("config.json", {**meta, "config": agent.config.to_dict()})
    return agent.run


def on_schedule(agent: Scheduled, run: RunDir) -> None:
    """After a step: the evaluation, metrics row and checkpoint that fall due at it."""
    cfg = agent.config.run
    if cfg.eval_every and agent.step % cfg.eval_every == 0:
        evaluate_into(agent, run)
    if agent.step % cfg.log_every == 0:
        log_metrics(agent, run)
    if cfg.checkpoint_every and agent.obs is None and agent.step >= agent.next_checkpoint:
        agent.next_checkpoint = agent.step + cfg.checkpoint_every
        with agent.timers("checkpoint"):
            save_checkpoint(agent, run)


def evaluate_into(agent: Scheduled, run: RunDir) -> None:
    """Evaluate now: a row of ``evaluations.csv``, its scalar, and a line for ``report``."""
    value = agent.evaluate()
    run.evaluations.append({"step": agent.step, "metric": agent.pbrl.protocol.metric, "value": value})
    run.scalars("eval", agent.step, {agent.pbrl.protocol.metric: value})
    if agent.report is not None:
        metric, episodes = agent.pbrl.protocol.metric, agent.config.run.eval_episodes
        agent.report(evaluation_line(agent.step, metric, value, episodes))


def log_metrics(agent: Scheduled, run: RunDir) -> None:
    """A row of ``metrics.csv``: the phase, counters, speed, SAC's losses and the means since the last row."""
    sac = agent.model.logger.name_to_value
    phase = (
        "seed"
        if agent.step <= agent.seed_steps
        else "online"
        if agent.step > agent.pretrain_end
        else "pretrain"
    )
    losses = ("train/actor_loss", "train/critic_loss", "train/ent_coef")
    row: dict[str, Any] = {
        "step": agent.step, "phase": phase, "episodes": agent.episode, "labels": len(agent.data),
        "feedback_used": agent.pbrl.feedback_used,
        "steps_per_second": (agent.step - agent.wall[1]) / max(time.time() - agent.wall[0], 1e-9),
        **{k: float(sac[k]) for k in losses if k in sac},
        **{k: float(np.mean(v)) for k, v in agent.recent.items() if v},
    }  # fmt: skip
    agent.recent = {k: [] for k in agent.recent}
    run.metrics.append(row)
    run.scalars("train", agent.step, row)


def finish(agent: Scheduled, run: RunDir) -> None:
    """End the run: a last evaluation, a checkpoint, ``model.pt``, ``summary.json``, the curve; close."""
    evaluations = run.evaluations.rows()
    if agent.config.run.eval_every and (not evaluations or int(evaluations[-1]["step"]) != agent.step):
        evaluate_into(agent, run)
    save_checkpoint(agent, run)
    agent.save(run.path / "model.pt")
    evaluations = run.evaluations.rows()
    final = float(evaluations[-1]["value"]) if evaluations else None
    run.write_json("summary.json", summary(agent, final))
    run.plot_curve(f"{agent.config.algo} on {agent.env_id} (seed {agent.seed})", agent.pbrl.protocol.metric)
    run.close()


def summary(agent: Scheduled, final: float | None) -> dict[str, Any]:
    """The run's ``summary.json``: what ran, the final evaluation, the counts and where the time went."""
    return {
        "env_id": agent.env_id, "algo": agent.config.algo, "seed": agent.seed, "steps": agent.step,
        "metric": agent.pbrl.protocol.metric, "final_eval": final, "episodes": agent.episode,
        "sessions": agent.sessions, "feedback_used": agent.pbrl.feedback_used, "labels": len(agent.data),
        "seconds": seconds(agent.timers.state_dict()),
    }  # fmt: skip


def diagnostics(agent: Scheduled) -> dict[str, Any]:
    """:meth:`rime_agent.RIME.diagnostics`: the rows of ``sessions.csv`` and where the time went."""
    rows = agent.run.sessions.rows() if agent.run is not None else []
    sessions = [{k: _number(v) for k, v in row.items()} for row in rows]
    return {"sessions": sessions, "seconds": seconds(agent.timers.state_dict())}


def seconds(totals: dict[str, float]) -> dict[str, float]:
    """Seconds per part of a run (:func:`rime_agent.timing.time_parts`), then evaluation and checkpointing."""
    return {**time_parts(totals), **{name: totals.get(name, 0.0) for name in ("eval", "checkpoint")}}


def _number(text: str) -> float | str | None:
    """A CSV cell as a float where it is one (empty: ``None``)."""
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text
