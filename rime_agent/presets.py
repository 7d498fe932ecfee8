"""Presets, and resolving a config's ``None`` fields from the env (its protocol and the paper's tables).

The presets' overrides (``PRESETS``) are data in :mod:`rime_agent.variants`, re-exported here:

- ``paper``: the paper's networks, batch sizes and schedules (its SAC, PEBBLE and RIME tables, the env's
  protocol for budgets and steps, through :meth:`pbrl_envs.Protocol.scaled` at the protocol's own length,
  which changes only a schedule that would not fit: Meta-World's 200 sessions every 5000 steps from step
  10,000 would end past 1M, so they come every 4900): 1M steps, for a GPU machine (``run.device=auto``).
- ``cpu``: SAC ``[256, 256]``, batch 256, 120k steps, the env's protocol scaled to that length by
  :meth:`pbrl_envs.Protocol.scaled` (``feedback.spread_budget``; on Walker-walk-mistake0.3: 1000 labels,
  100 a session, every 10k steps); about 45 minutes on one core. A run shorter than its protocol keeps the
  protocol's label density (sessions of its size at its interval) as long as the run allows, but at least
  10 sessions (``pbrl_envs.protocol.MIN_SCALED_SESSIONS``), which cuts only Meta-World's 200:
  Button-press-mistake0.3 gets 2100 labels, 100 every 5k steps from step 10k (21 sessions), and
  Hammer-mistake0.2 4200, 200 every 5k. Reward training grows with the square of the session count: those
  21 sessions cost about 4 times 10 (``benchmarks/results/session_cost_metaworld_density.json``), and 200
  would cost a cpu run hours (``benchmarks/session_cost.py``). An explicit
  ``feedback.total`` is not cut: it is refused if its sessions do not fit the run (:func:`run_schedule`).
  The networks are measured against the true reward: SAC at them learns Button-press (100% by 60-80k
  steps) but not Hammer (0-10% after 250k, 3 seeds), so cpu-preset Hammer runs are a floor. The paper's
  Meta-World SAC (3x256, batch 512, 1M steps) would take a sac run alone over 8 hours on one core.
- ``demo``: 9k steps, 1000 labels (5 sessions of 200, every 1000 steps from step 2500), SAC [128, 128]
  with batch 128, 10-20 reward epochs a session (the discriminator's threshold tightens over epochs, so
  that it filters and flips within the run): a few minutes, for ``make demo``.
- ``smoke``: tiny networks and schedules that finish in well under a minute, for tests.

Example:
    >>> import gymnasium as gym, pbrl_envs
    >>> from rime_agent import RIMEConfig
    >>> from rime_agent.presets import resolve
    >>> env = gym.make("PbRL/Walker-walk-mistake0.3-v0").unwrapped
    >>> cfg = resolve(RIMEConfig.preset("cpu"), env.task, env.protocol, env.feedback_left)
    >>> cfg.feedback.every, cfg.sac.learning_rate, cfg.denoise.beta_decay == 1 / 30
    (10000, 0.0005, True)
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from pbrl_envs import Protocol, TaskSpec
from rime_agent.config import RIMEConfig, default_rho_ema
from rime_agent.variants import PRESETS as PRESETS  # re-exported: the presets' overrides are data there

_SAC_LEARNING_RATE = {"Walker-walk": 5e-4, "Cheetah-run": 5e-4, "Quadruped-walk": 1e-4}
"""The paper's PEBBLE table, which every PbRL method shares; other dm_control tasks use Walker's rate.

Its SAC table gives Cheetah 1e-3: that is the true-reward SAC's (``pbrl-bench``'s ``sac`` uses it).
"""
RIME_UNSUPERVISED_STEPS = {"Cheetah-run": 2000}
"""The paper's RIME table: RIME's pre-training steps where they differ from the PEBBLE pipeline's 9000.

Applied to the variants with warm start, where the protocol's unsupervised phase is longer; the others
(PEBBLE, SURF, RUNE, MRN) keep the protocol's. The session schedule is the protocol's for every variant:
such a variant asks its first labels earlier, then at the same interval, the same number per session.
"""

OFFICIAL_WARM_START_UPDATES = 5
"""train_RIME.py's Adam steps of the warm start per env step, each on a fresh batch with its own k-NN."""

SCHEDULE_FIELDS = (
    "feedback.total", "feedback.per_session", "feedback.every", "pretrain.seed_steps",
    "pretrain.unsupervised_steps",
)  # fmt: skip
"""The config fields a :class:`pbrl_envs.Protocol` decides (with ``run.total_steps``)."""

SURF_THRESHOLD = {"Cheetah-run": 0.999, "Sweep-into": 0.999}
"""The paper's SURF table: tau per task; every other task 0.99."""
RUNE_DECAY = {"Walker-walk": 1e-3, "Sweep-into": 1e-5, "Hammer": 1e-5}
"""The paper's RUNE table: rho per task (tuned over 1e-3, 1e-4, 1e-5); every other task 1e-4."""
MRN_EVERY = {"Walker-walk": 1000, "Quadruped-walk": 3000, "Sweep-into": 10_000}
"""The paper's MRN table: bi-level updating frequency N per task; every other task 5000."""


def baseline_defaults(task: TaskSpec) -> dict[str, Any]:
    """The paper's SURF, RUNE and MRN values for ``task`` (tasks outside its tables get the common value)."""
    return {
        "surf.threshold": SURF_THRESHOLD.get(task.name, 0.99),
        "surf.unlabelled_ratio": 10 if task.source == "metaworld" else 100,
        "surf.budget_epochs": 20 if task.source == "metaworld" else 1000,
        "rune.decay": RUNE_DECAY.get(task.name, 1e-4),
        "mrn.every": MRN_EVERY.get(task.name, 5000),
    }


def domain_defaults(task: TaskSpec) -> dict[str, Any]:
    """The paper's per-domain values for ``task`` (DMControl or Meta-World; other suites: noted below).

    Tasks from Gymnasium MuJoCo and Gymnasium-Robotics are not in the paper: they get SB3's SAC defaults
    (``[256, 256]``, batch 256, lr 3e-4) and the DMControl values for everything else. Hopper-backflip
    (the human-teacher experiment) gets the DMControl values, as in the official code.
    """
    if task.source == "metaworld":
        return {
            "sac.net_arch": (256, 256, 256),
            "sac.learning_rate": 3e-4,
            "sac.batch_size": 512,
            "reward.max_epochs": 10,
            "reward.min_epochs": 7,
            "denoise.beta_decay": 1 / 300,
            "denoise.adt_drop_rate": 0.0003,
        }
    # The official human-labeller scripts train Hopper with the same SAC as DMControl, at lr 5e-4.
    dmc = task.source == "dm_control" or task.name == "Hopper-backflip"
    return {
        "sac.net_arch": (1024, 1024) if dmc else (256, 256),
        "sac.learning_rate": _SAC_LEARNING_RATE.get(task.name, 5e-4) if dmc else 3e-4,
        "sac.batch_size": 1024 if dmc else 256,
        "reward.max_epochs": 50,
        "reward.min_epochs": 17,
        "denoise.beta_decay": 1 / 30,
        "denoise.adt_drop_rate": 0.003,
    }


def unsupervised_steps(task: TaskSpec, protocol: Protocol, warm_start: bool) -> int:
    """The unsupervised pre-training steps of a variant: the protocol's, or RIME's table's where shorter."""
    steps = protocol.unsupervised_steps
    return min(RIME_UNSUPERVISED_STEPS.get(task.name, steps), steps) if warm_start else steps


def run_schedule(config: RIMEConfig, protocol: Protocol, env_budget: int) -> Protocol:
    """``protocol`` with the config's explicit schedule fields, scaled to ``run.total_steps``.

    What ``feedback.spread_budget`` resolves against: the one rule of :meth:`pbrl_envs.Protocol.scaled`.
    The unsupervised steps in it are the protocol's (or the config's own), never RIME's shorter warm-start
    phase, so that every variant gets the same sessions.

    Raises:
        ValueError: If an explicit ``feedback.total`` does not fit the run: the rule spreads the env's
            budget by cutting what does not fit, but a budget someone chose is refused, not cut.
    """
    feedback, pretrain = config.feedback, config.pretrain
    explicit = {
        "total_feedback": env_budget if feedback.total is None else feedback.total,
        "feedback_per_session": feedback.per_session, "feedback_every": feedback.every,
        "seed_steps": pretrain.seed_steps, "unsupervised_steps": pretrain.unsupervised_steps,
    }  # fmt: skip
    schedule = replace(protocol, **{k: v for k, v in explicit.items() if v is not None})
    # An explicit feedback.total is kept (and checked against the env's budget), not cut by rule 2.
    scaled = schedule.scaled(config.run.total_steps or protocol.total_steps, feedback.total is None)
    if feedback.total is not None and scaled.total_feedback < feedback.total:
        raise ValueError(
            f"feedback.total={feedback.total} does not fit the run: sessions of "
            f"{scaled.feedback_per_session} every {scaled.feedback_every} steps from step "
            f"{scaled.pretraining_steps} ask at most {scaled.total_feedback} labels before "
            f"run.total_steps={scaled.total_steps}; lower feedback.total or lengthen the run"
        )
    return scaled


def resolve(config: RIMEConfig, task: TaskSpec, protocol: Protocol, env_budget: int) -> RIMEConfig:
    """``config`` with every ``None`` filled from ``task``'s domain and ``protocol``, checked against them.

    With ``feedback.spread_budget``, ``protocol`` is first :func:`run_schedule`'s (the protocol scaled to
    the run), and the budget, sessions and pre-training come from it.

    Args:
        config: The config to resolve.
        task: The env's task.
        protocol: The run's protocol (budget, schedule, evaluation): the env's, or the benchmark runner's
            ``AlgorithmConfig.protocol``.
        env_budget: Labels the env still allows (``feedback_left``).

    Raises:
        ValueError: If the budget exceeds the env's or the schedule does not fit the run.
    """
    if config.feedback.spread_budget:
        explicit_unsupervised = config.pretrain.unsupervised_steps is not None
        protocol = run_schedule(config, protocol, env_budget)
        config = config.override({
            "feedback.total": protocol.total_feedback, "feedback.per_session": protocol.feedback_per_session,
            "feedback.every": protocol.feedback_every, "pretrain.seed_steps": protocol.seed_steps,
            "pretrain.unsupervised_steps": protocol.unsupervised_steps if explicit_unsupervised else None,
        })  # fmt: skip
    fill: dict[str, Any] = {}
    defaults = {
        **domain_defaults(task),
        **baseline_defaults(task),
        "pretrain.seed_steps": protocol.seed_steps,
        "pretrain.unsupervised_steps": unsupervised_steps(task, protocol, config.warm_start.enabled),
        "feedback.total": min(env_budget, protocol.total_feedback),
        "feedback.per_session": protocol.feedback_per_session,
        "feedback.every": protocol.feedback_every,
        "run.total_steps": protocol.total_steps,
        "run.eval_every": protocol.eval_every,
        "run.eval_episodes": protocol.eval_episodes,
        "warm_start.reset_critic": not config.warm_start.enabled,
        "warm_start.updates": OFFICIAL_WARM_START_UPDATES if config.warm_start.target == "official" else 1,
        "pretrain.log_distance": config.warm_start.target == "paper",
        "denoise.rho_ema": default_rho_ema(config.denoise.semantics),
    }
    for key, value in defaults.items():
        section, _, name = key.partition(".")
        if getattr(getattr(config, section), name) is None:
            fill[key] = value
    config = config.override(fill)
    if "reward.min_epochs" in fill and config.reward.min_epochs > config.reward.max_epochs:
        config = config.override({"reward.min_epochs": config.reward.max_epochs})  # a given max caps it
    if config.mrn.outer_batch is None:
        config = config.override({"mrn.outer_batch": config.feedback.per_session})
    if config.warm_start.batch_size is None:
        config = config.override({"warm_start.batch_size": config.sac.batch_size})

    feedback, pretrain, run = config.feedback, config.pretrain, config.run
    if feedback.total > env_budget:
        raise ValueError(f"feedback.total={feedback.total} exceeds the env's feedback budget of {env_budget}")
    pretrain_end = pretrain.seed_steps + pretrain.unsupervised_steps
    if pretrain_end >= run.total_steps:
        raise ValueError(
            f"pre-training (pretrain.seed_steps + pretrain.unsupervised_steps = {pretrain_end}) must end "
            f"before run.total_steps={run.total_steps}"
        )
    if config.reward.min_epochs > config.reward.max_epochs:
        r = config.reward
        raise ValueError(f"reward.min_epochs={r.min_epochs} exceeds reward.max_epochs={r.max_epochs}")
    return _resolve_warmup(config)


def _resolve_warmup(config: RIMEConfig) -> RIMEConfig:
    """``reward.warmup_epochs`` as train_RIME.py derives it from the (otherwise resolved) run.

    ``int(sessions * L / 3 + 0.5)`` with ``sessions = max_feedback / reward_batch`` and ``L`` the official
    ``least_reward_update``, which is ``reward.min_epochs - 2`` here (``epoch > L`` on 0-based epochs).
    """
    if config.reward.warmup_epochs is not None:
        return config
    sessions = config.feedback.total / config.feedback.per_session
    least = max(config.reward.min_epochs - 2, 0)
    return config.override({"reward.warmup_epochs": int(sessions * least / 3 + 0.5)})
