"""The benchmark protocol of each task and noise level: budgets, schedules and evaluation.

For the RIME paper's six tasks the numbers come from the paper: feedback in total and per session from
its Table "hyperparameters_condition" (which depends on the error rate), the feedback frequency from its
PEBBLE table, pre-training steps from its SAC and RIME tables. Where the paper is silent, from the official
code (see ``shared/reference/prior-implementations.md``): 1M env steps, evaluation every 10,000 steps
over 10 episodes. The paper gives budgets only for the mistake teacher; every other teacher uses the
error-rate-0 row (its ``eps_mistake``, 0 unless combined with a mistake, decides the row).

Hopper-backflip, the task of the paper's human-teacher experiment, asks 100 labels, 10 a session (the
paper), every 20,000 steps after 19,000 steps of pre-training (the official run script).

For every other task these are documented defaults, not tuned values: dm_control and Gymnasium MuJoCo tasks
of 1000-step episodes follow Walker, Meta-World tasks follow Button-press, and short-episode tasks (Fetch,
Reacher, Pusher) ask 1,000 labels, 100 every 5,000 steps, over 500k steps.
"""

from __future__ import annotations

from dataclasses import dataclass

from pbrl_envs.suites.spec import TaskSpec


@dataclass(frozen=True)
class Protocol:
    """How a benchmark run on one env is scheduled.

    Example:
        >>> from pbrl_envs import protocol_for
        >>> p = protocol_for("Walker-walk", eps_mistake=0.3)
        >>> p.total_feedback, p.feedback_per_session, p.feedback_every
        (1000, 100, 20000)
    """

    total_feedback: int
    """Labels an algorithm may ask for over the whole run (the env's default budget)."""
    feedback_per_session: int
    """Labels asked in one feedback session."""
    feedback_every: int
    """Env steps between feedback sessions."""
    total_steps: int
    """Env steps of a run."""
    unsupervised_steps: int
    """Steps of unsupervised pre-training before the first session (the PEBBLE pipeline's)."""
    seed_steps: int
    """Random-action steps at the start of the run."""
    eval_every: int
    """Env steps between evaluations."""
    eval_episodes: int
    """Deterministic episodes per evaluation, on a separate env instance."""
    metric: str
    """What evaluations report: ``"return"``, ``"success_rate"`` (Meta-World: success at any step) or
    ``"final_success_rate"`` (Fetch: success at the last step); see :data:`pbrl_envs.evaluation.METRICS`."""
    source: str
    """Where these numbers come from."""


_SUCCESS_METRICS = {"metaworld": "success_rate", "gymnasium_robotics": "final_success_rate"}
"""The metric of the suites that report success (each suite's own rule); the others report the return."""

_PAPER_SOURCE = "RIME paper (Tables: feedback amount, PEBBLE, SAC, RIME); official code for steps and eval"


def _paper_feedback(task: str, eps: float) -> tuple[int, int]:
    """The paper's (total, per session) feedback for ``task`` at error rate ``eps``."""
    low, high = {
        "Walker-walk": ((500, 50), (1000, 100)),
        "Cheetah-run": ((500, 50), (1000, 100)),
        "Quadruped-walk": ((2000, 200), (4000, 400)),
        "Button-press": ((10000, 50), (20000, 100)),
        "Sweep-into": ((10000, 50), (20000, 100)),
        "Hammer": ((20000, 100), (40000, 200)),
    }[task]
    if task == "Hammer" and eps >= 0.3 - 1e-9:
        return 80000, 400
    return high if eps >= 0.2 - 1e-9 else low


def protocol_for(task: str | TaskSpec, eps_mistake: float = 0.0) -> Protocol:
    """The protocol of ``task`` under a teacher whose mistake rate is ``eps_mistake``.

    Args:
        task: A task name of :func:`pbrl_envs.tasks` or its :class:`TaskSpec`.
        eps_mistake: The teacher's flip probability; it selects the paper's budget row.
    """
    from pbrl_envs.suites import TASKS

    spec = task if isinstance(task, TaskSpec) else TASKS[task]
    if spec.in_paper:
        total, per_session = _paper_feedback(spec.name, eps_mistake)
        every = {"Quadruped-walk": 30000}.get(spec.name, 20000 if spec.source == "dm_control" else 5000)
        return Protocol(
            total_feedback=total,
            feedback_per_session=per_session,
            feedback_every=every,
            total_steps=1_000_000,
            unsupervised_steps=9000,
            seed_steps=1000,
            eval_every=10_000,
            eval_episodes=10,
            metric=_SUCCESS_METRICS.get(spec.source, "return"),
            source=_PAPER_SOURCE,
        )
    if spec.name == "Hopper-backflip":
        return Protocol(
            total_feedback=100,
            feedback_per_session=10,
            feedback_every=20000,
            total_steps=1_000_000,
            unsupervised_steps=19000,
            seed_steps=1000,
            eval_every=10_000,
            eval_episodes=10,
            metric="return",
            source="RIME paper (human-teacher experiment: 100 labels, 10 a session); official run script",
        )
    if spec.episode_length < 500:
        total, per_session, every, steps = 1000, 100, 5000, 500_000
    elif spec.source == "metaworld":
        total, per_session = (20000, 100) if eps_mistake >= 0.2 - 1e-9 else (10000, 50)
        every, steps = 5000, 1_000_000
    else:
        total, per_session = (1000, 100) if eps_mistake >= 0.2 - 1e-9 else (500, 50)
        every, steps = 20000, 1_000_000
    return Protocol(
        total_feedback=total,
        feedback_per_session=per_session,
        feedback_every=every,
        total_steps=steps,
        unsupervised_steps=min(9000, steps // 50),
        seed_steps=1000,
        eval_every=10_000,
        eval_episodes=10,
        metric=_SUCCESS_METRICS.get(spec.source, "return"),
        source="pbrl-envs default for this kind of task (not tuned)",
    )
