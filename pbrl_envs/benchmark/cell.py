"""One cell of a sweep: one algorithm on one env with one seed, trained, evaluated and recorded.

Every algorithm of a sweep meets the same env (id, teacher, budget), the same teacher noise, the same
evaluation env seeds and the same schedule: the env is made here, with the env's protocol scaled to the
run (:meth:`pbrl_envs.Protocol.scaled`, also ``AlgorithmConfig.protocol``), that protocol's budget and a
teacher seed derived from the cell's seed; the evaluation runs here (see
:mod:`pbrl_envs.benchmark.schedule`), and the result record is written here, atomically, the moment the
cell ends. What cells are and share (:class:`Cell`, :class:`RunPlan`, the seeds and protocol derived)
lives in :mod:`pbrl_envs.benchmark.plan`, a record's provenance in :mod:`pbrl_envs.benchmark.provenance`;
their names import from here too.

Example:
    >>> import tempfile
    >>> from pbrl_envs.benchmark.cell import Cell, RunPlan, run_cell
    >>> plan = RunPlan(preset="smoke", steps=300, eval_every=150, eval_episodes=1)
    >>> record = run_cell(Cell("sac", "PbRL/Reacher-oracle-v0", 0), plan, tempfile.mkdtemp())
    >>> record["pbrl"], [point["step"] for point in record["curve"]], record["labels"]["charged"]
    (False, [0, 150, 300], 0)
    >>> record["steps"] == record["total_steps"] == 300, record["labels"]["budget"]
    (True, 200)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import shutil
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_envs.atomic import atomic_path
from pbrl_envs.benchmark.algorithm import AlgorithmConfig, optional_report, resumable, reveals_reward
from pbrl_envs.benchmark.heldout import HeldOutMeter
from pbrl_envs.benchmark.plan import PRESET_SCHEDULES, Cell, RunPlan, cell_protocol, eval_seed, teacher_seed
from pbrl_envs.benchmark.provenance import PACKAGES, git_state, provenance
from pbrl_envs.benchmark.registry import load_algorithm
from pbrl_envs.benchmark.schedule import EvaluationSchedule, utc_now
from pbrl_envs.env import PbRLEnv
from pbrl_envs.evaluation import Evaluator
from pbrl_envs.protocol import Protocol

__all__ = [
    "EARLIER_ATTEMPT",
    "PACKAGES",
    "PRESET_SCHEDULES",
    "RESUMES_KILLED_CELLS",
    "Cell",
    "RunPlan",
    "cell_protocol",
    "eval_seed",
    "git_state",
    "labels_used",
    "provenance",
    "run_cell",
    "run_cell_safely",
    "set_aside_earlier_attempt",
    "teacher_seed",
    "write_json",
]

RESUMES_KILLED_CELLS = True
"""This runner continues a killed cell of a resumable algorithm from its checkpoint (:func:`run_cell`);
``benchmarks/pinned_queue.sh`` asks a pin's clone for it before it decides to keep unfinished cells."""


def run_cell(cell: Cell, plan: RunPlan, cell_dir: str | Path, root: str | None = None) -> dict[str, Any]:
    """Train and evaluate ``cell``; write and return its result record (``cell_dir/record.json``).

    ``root`` is the folder a relative file algorithm is found in (default: the current folder).

    The training env is made with the cell's protocol (:func:`cell_protocol`), so its budget is that
    protocol's ``total_feedback``, and with ``teacher_seed`` (:func:`teacher_seed`) unless the plan's
    ``env_kwargs`` set one. The evaluation runs at step 0, every ``eval_every`` training steps and at the
    end (if the last step is not already a multiple), each time ``eval_episodes`` deterministic episodes
    on a separate env made with ``feedback_budget=0``. A PbRL algorithm with a learned ``reward`` is
    measured on ``heldout_pairs`` held-out pairs at each feedback session and at the end (the record's
    ``heldout``: :mod:`pbrl_envs.benchmark.heldout`; ``None`` for an algorithm without one).

    The algorithm's ``work_dir`` is ``cell_dir/work``. A resumable algorithm
    (:func:`~pbrl_envs.benchmark.algorithm.resumable`) checkpoints there every ``eval_every`` steps, and a
    ``work`` folder that an earlier, killed attempt left with a checkpoint of the same run is continued
    from it: the record is the one an uninterrupted run writes, with ``resumed`` listing the steps
    continued from. Otherwise (no checkpoint, another run's, or an algorithm that cannot resume) the
    folder is first moved to ``cell_dir/earlier-attempt`` (replacing an older one) and the cell runs from
    the start, its logs and diagnostics this attempt's only.
    """
    cell_dir = Path(cell_dir)
    cell_dir.mkdir(parents=True, exist_ok=True)
    factory = load_algorithm(cell.algo, root)
    true_reward, protocol = reveals_reward(factory), cell_protocol(cell.env_id, plan)
    earlier, resumes = (cell_dir / "work").exists(), resumable(factory)
    if earlier and not resumes:
        set_aside_earlier_attempt(cell_dir)
    run, refused = _CellRun.build(cell, plan, cell_dir, factory, protocol, true_reward), None
    if earlier and resumes:
        refused = run.resume()
        if refused is not None:
            run.close()
            set_aside_earlier_attempt(cell_dir)
            run = _CellRun.build(cell, plan, cell_dir, factory, protocol, true_reward)
    env, agent, config = run.env, run.agent, run.config
    pbrl, steps = env.unwrapped, protocol.total_steps
    if not env.resumes:
        env.evaluate_now()
    agent.learn(steps)
    if env.curve[-1][0] != env.steps:
        env.evaluate_now()
    if env.heldout is not None:
        env.heldout.at_end(env.steps)
    measured = 0.0 if env.heldout is None else env.heldout.seconds
    record = {
        "cell": dataclasses.asdict(cell),
        "status": "finished",
        "pbrl": not true_reward,
        "metric": protocol.metric,
        "final": env.curve[-1][1],
        "curve": [{"step": s, "value": v} for s, v in env.curve],
        "steps": env.steps,
        "total_steps": steps,
        "feedback_used": int(pbrl.feedback_used),
        "feedback_budget": int(pbrl.feedback_used + pbrl.feedback_left),
        "labels": labels_used(pbrl),
        "teacher_seed": int(pbrl.teacher_seed),
        "task": pbrl.task.name,
        "suite": pbrl.task.source,
        "episode_length": int(pbrl.episode_length),
        "teacher": pbrl.teacher_name,
        "eps_mistake": float(pbrl.teacher_config.eps_mistake),
        "plan": plan.to_dict(),
        "algorithm_config": dataclasses.asdict(config),
        "resolved_config": optional_report(agent, "config_dict"),
        "protocol": dataclasses.asdict(protocol),
        "diagnostics": optional_report(agent, "diagnostics"),
        "heldout": None if env.heldout is None else env.heldout.records(),
        "seconds": {"total": env.elapsed(), "eval": env.eval_seconds, "heldout": measured},
        "resumed": env.resumes,
        "resume_refused": refused,
        "started": env.started,
        "finished": utc_now(),
        "environment": provenance(),
    }
    run.close()
    write_json(cell_dir / "record.json", record)
    return record


@dataclass
class _CellRun:
    """A cell's envs, evaluation schedule and agent, built the same way for a first and a resumed attempt."""

    agent: Any
    env: EvaluationSchedule
    config: AlgorithmConfig

    @classmethod
    def build(
        cls, cell: Cell, plan: RunPlan, cell_dir: Path, factory: Any, protocol: Protocol, true_reward: bool
    ) -> _CellRun:
        train_kwargs = {
            "teacher_seed": teacher_seed(cell.seed),
            **{k: v for k, v in plan.env_kwargs.items() if k not in ("protocol", "feedback_budget")},
            "protocol": protocol, **({"reveal_reward": True} if true_reward else {}),
        }  # fmt: skip
        train_env = gym.make(cell.env_id, **train_kwargs)
        eval_env = gym.make(cell.env_id, **{**plan.env_kwargs, "feedback_budget": 0})
        evaluator = Evaluator(eval_env, protocol.metric, eval_seed(cell.seed))
        heldout = None if true_reward or not plan.heldout_pairs else HeldOutMeter(
            train_env.unwrapped, cell.seed, plan.heldout_pairs, protocol.session_steps
        )  # fmt: skip
        env = EvaluationSchedule(train_env, evaluator, protocol.eval_every, protocol.eval_episodes, heldout)
        config = AlgorithmConfig(
            total_steps=protocol.total_steps, preset=plan.preset,
            overrides=dict(plan.overrides.get(cell.algo, {})), work_dir=str(cell_dir / "work"),
            threads=plan.threads, device=plan.device, protocol=protocol,
            checkpoint_every=protocol.eval_every if resumable(factory) else 0,
        )  # fmt: skip
        agent = factory(env, cell.seed, config)
        env.attach(lambda obs: agent.predict(obs, deterministic=True))
        if heldout is not None:
            heldout.attach(agent)
        return cls(agent, env, config)

    def resume(self) -> str | None:
        """Continue from the agent's checkpoint in ``work``; why not (``None``: continued)."""
        try:
            step = self.agent.resume_from_checkpoint()
        except ValueError as error:
            return str(error)
        return "no complete checkpoint in the earlier attempt's work folder" if step is None else None

    def close(self) -> None:
        self.env.close()
        self.env.evaluator.env.close()


def labels_used(pbrl: PbRLEnv) -> dict[str, int]:
    """The labels of ``pbrl``'s run, as the record keeps them.

    ``budget``; ``charged``: every answered pair, skipped ones too; ``skipped``: of those, no label
    given; ``refused``: asked beyond the budget, never charged; ``asked``: charged + refused.
    """
    used, refused = int(pbrl.feedback_used), int(pbrl.feedback_refused)
    return {
        "budget": used + int(pbrl.feedback_left), "asked": used + refused, "charged": used,
        "skipped": int(pbrl.feedback_log().skipped.sum()), "refused": refused,
    }  # fmt: skip


EARLIER_ATTEMPT = "earlier-attempt"
"""Where :func:`run_cell` moves the ``work`` folder an unfinished earlier attempt of the cell left."""


def set_aside_earlier_attempt(cell_dir: Path) -> Path | None:
    """Move ``cell_dir/work`` (if any) to ``cell_dir/earlier-attempt``, replacing an older one; returns it.

    Example:
        >>> import tempfile
        >>> cell = Path(tempfile.mkdtemp())
        >>> (cell / "work").mkdir(); _ = (cell / "work" / "metrics.csv").write_text("step")
        >>> set_aside_earlier_attempt(cell).name, (cell / "work").exists()
        ('earlier-attempt', False)
        >>> set_aside_earlier_attempt(cell) is None  # nothing left to move
        True
    """
    work = cell_dir / "work"
    if not work.exists():
        return None
    earlier = cell_dir / EARLIER_ATTEMPT
    if earlier.exists():
        shutil.rmtree(earlier)
    work.replace(earlier)
    return earlier


def run_cell_safely(
    cell: Cell, plan: RunPlan, cell_dir: str | Path, root: str | None = None
) -> dict[str, Any]:
    """:func:`run_cell`, but a crash becomes ``cell_dir/error.json`` (returned) instead of an exception."""
    cell_dir = Path(cell_dir)
    marker = cell_dir / "running.json"
    try:
        cell_dir.mkdir(parents=True, exist_ok=True)
        write_json(marker, {"pid": os.getpid(), "host": platform.node(), "started": utc_now()})
        if plan.threads:
            import torch

            torch.set_num_threads(plan.threads)
        record = run_cell(cell, plan, cell_dir, root)
        (cell_dir / "error.json").unlink(missing_ok=True)
        return record
    except Exception as error:  # noqa: BLE001  (any crash of third-party code is recorded, not raised)
        failure = {
            "cell": dataclasses.asdict(cell), "status": "failed", "error": f"{type(error).__name__}: {error}",
            "traceback": traceback.format_exc(), "finished": utc_now(), "environment": provenance(),
        }  # fmt: skip
        write_json(cell_dir / "error.json", failure)
        return failure
    finally:
        marker.unlink(missing_ok=True)


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` to ``path`` atomically and durably; NaN becomes null.

    After a crash or power loss ``path`` holds either the old or the whole new content
    (:func:`pbrl_envs.atomic.atomic_path`).
    """
    with atomic_path(path) as temporary:
        temporary.write_text(json.dumps(_finite(data), indent=2, default=_json_default) + "\n")


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return _finite(value.item())
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if dataclasses.is_dataclass(value):
        return dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return dict(value)
    return str(value)
