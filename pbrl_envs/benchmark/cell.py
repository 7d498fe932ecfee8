"""One cell of a sweep: one algorithm on one env with one seed, trained, evaluated and recorded.

Every algorithm of a sweep meets the same env (id, teacher, budget), the same teacher noise, the same
evaluation env seeds and the same schedule: the env is made here, with the env's protocol scaled to the
run (:meth:`pbrl_envs.Protocol.scaled`, also ``AlgorithmConfig.protocol``), that protocol's budget and a
teacher seed derived from the cell's seed; the evaluation runs here (see
:mod:`pbrl_envs.benchmark.schedule`), and the result record is written here, atomically, the moment the
cell ends.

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
import subprocess
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_envs.atomic import atomic_path
from pbrl_envs.benchmark.algorithm import AlgorithmConfig, optional_report, resumable, reveals_reward
from pbrl_envs.benchmark.heldout import HELDOUT_PAIRS, HeldOutMeter
from pbrl_envs.benchmark.registry import load_algorithm
from pbrl_envs.benchmark.schedule import EvaluationSchedule, utc_now
from pbrl_envs.env import PbRLEnv, env_protocol
from pbrl_envs.evaluation import Evaluator
from pbrl_envs.protocol import Protocol

RESUMES_KILLED_CELLS = True
"""This runner continues a killed cell of a resumable algorithm from its checkpoint (:func:`run_cell`);
``benchmarks/pinned_queue.sh`` asks a pin's clone for it before it decides to keep unfinished cells."""

PRESET_SCHEDULES: Mapping[str, tuple[int | None, int | None, int | None]] = {
    "smoke": (2000, 1000, 2),
    "demo": (15_000, 5000, 5),
    "cpu": (120_000, None, None),
    "paper": (None, None, None),
}
"""Each preset's (steps, eval_every, eval_episodes); ``None``: the env's protocol value."""

PACKAGES = (
    "pbrl-envs", "gymnasium", "mujoco", "dm-control", "metaworld", "shimmy", "gymnasium-robotics",
    "stable-baselines3", "torch", "numpy",
)  # fmt: skip
"""Packages whose versions every record holds."""


@dataclass(frozen=True)
class Cell:
    """One run of a sweep.

    Attributes:
        algo: A registered algorithm name or ``module:attr``.
        env_id: A ``PbRL/...`` id.
        seed: The run's seed (the algorithm's seed, and the root of the evaluation env's seed).
    """

    algo: str
    env_id: str
    seed: int

    @property
    def key(self) -> str:
        """The cell's folder name: ``{algo}__{env id with / as _}__seed{seed}``."""
        algo = self.algo.replace(":", "-").replace("/", "_")
        return f"{algo}__{self.env_id.replace('/', '_')}__seed{self.seed}"


@dataclass(frozen=True)
class RunPlan:
    """What every cell of a sweep shares.

    Attributes:
        preset: The size preset passed to each algorithm; it also sets steps and evaluation (see
            :data:`PRESET_SCHEDULES`) unless they are given.
        steps: Env steps per run (``None``: the preset's).
        eval_every: Training steps between evaluations (``None``: the preset's, else the env protocol's).
        eval_episodes: Deterministic episodes per evaluation (``None``: likewise).
        overrides: Per-algorithm settings, ``{algo: {key: value}}``, passed as ``AlgorithmConfig.overrides``.
        env_kwargs: Extra ``gym.make`` keyword arguments of every env (e.g. ``segment_length``).
        threads: Torch threads per cell.
        device: Torch device per cell.
        heldout_pairs: Held-out pairs per measurement of a PbRL algorithm's learned reward
            (:mod:`pbrl_envs.benchmark.heldout`); 0: no measurement.
    """

    preset: str = "cpu"
    steps: int | None = None
    eval_every: int | None = None
    eval_episodes: int | None = None
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    threads: int | None = 1
    device: str = "cpu"
    heldout_pairs: int = HELDOUT_PAIRS

    def __post_init__(self) -> None:
        if self.preset not in PRESET_SCHEDULES:
            raise ValueError(f"unknown preset {self.preset!r}; allowed: {', '.join(PRESET_SCHEDULES)}")
        pairs = self.heldout_pairs
        if isinstance(pairs, bool) or not isinstance(pairs, int) or pairs < 0:
            raise ValueError(f"heldout_pairs must be an int >= 0 (0: no held-out measurement), got {pairs!r}")
        for name in ("steps", "eval_every", "eval_episodes", "threads"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool)
                or not isinstance(value, int)
                or value < (0 if name == "eval_every" else 1)
            ):
                raise ValueError(f"{name} must be a positive int or None, got {value!r}")

    def schedule(self, protocol: Any) -> tuple[int, int, int]:
        """``(steps, eval_every, eval_episodes)`` for an env with ``protocol``."""
        steps, every, episodes = PRESET_SCHEDULES[self.preset]
        return (
            self.steps or steps or protocol.total_steps,
            self.eval_every if self.eval_every is not None else every or protocol.eval_every,
            self.eval_episodes or episodes or protocol.eval_episodes,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return json.loads(json.dumps(dataclasses.asdict(self), default=dict))


def eval_seed(seed: int) -> int:
    """The evaluation env's seed for a cell seed: the same for every algorithm, distinct from ``seed``."""
    return int(np.random.SeedSequence([seed, 0x5EED]).generate_state(1)[0])


def teacher_seed(seed: int) -> int:
    """The training env's ``teacher_seed`` for a cell seed: the same for every algorithm, whatever its resets.

    Example:
        >>> teacher_seed(0) == teacher_seed(0) != teacher_seed(1)
        True
    """
    return int(np.random.SeedSequence([seed, 0x7EAC4E]).generate_state(1)[0])


def cell_protocol(env_id: str, plan: RunPlan, env_kwargs: Mapping[str, Any] | None = None) -> Protocol:
    """The protocol of a cell: ``env_id``'s scaled to the plan's steps, with the plan's evaluation.

    Example:
        >>> p = cell_protocol("PbRL/Walker-walk-mistake0.3-v0", RunPlan(preset="cpu"))
        >>> p.total_steps, p.total_feedback, p.feedback_every, p.eval_every
        (120000, 1000, 10000, 10000)
    """
    base = env_protocol(env_id, **(plan.env_kwargs if env_kwargs is None else env_kwargs))
    steps, every, episodes = plan.schedule(base)
    return dataclasses.replace(base.scaled(steps), eval_every=every, eval_episodes=episodes)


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


def provenance() -> dict[str, Any]:
    """Package versions, Python, platform and the git commit of the working tree (if it is one)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {
        "versions": versions, "python": platform.python_version(), "platform": platform.platform(),
        "host": platform.node(), **git_state(),
    }  # fmt: skip


def git_state(where: Path | None = None) -> dict[str, Any]:
    """The commit of the git tree holding ``where`` (default: this package) and whether it differs from it.

    A sweep's ``sweep.json`` is left out of ``git_dirty``: every run rewrites it (the tree's root, the
    seeds run), so a committed one differs after the first run in a clone, while the code is the commit's.
    """
    here = where or Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ":/",
             ":(top,exclude,glob)**/sweep.json"],
            cwd=here, capture_output=True, text=True, timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}
    return {"git_commit": commit, "git_dirty": bool(dirty)}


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


