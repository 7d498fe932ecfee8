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

Scaling to a shorter run (:meth:`Protocol.scaled`, what ``pbrl-bench`` gives every algorithm of a cell, and
what rime_agent's ``cpu`` and ``demo`` presets use). One rule, applied in this order, with
``span = total_steps - pre-training``:

1. Pre-training (``seed_steps + unsupervised_steps``) ends by a third of the run: if it is longer, both
   parts shrink in proportion (rounded down). Runs of the protocol's length are never affected.
2. A run shorter than the protocol's keeps the protocol's label density where that leaves at least
   :data:`MIN_SCALED_SESSIONS` (10) sessions, and otherwise keeps (up to) 10 sessions: it asks
   ``min(sessions, max(10, paced))`` sessions of the protocol's size, where ``paced = span // every - 1``
   is how many sessions rule 3 places at the protocol's own interval (``paced + 1`` intervals fit in the
   span). A budget of more sessions is cut to ``sessions * feedback_per_session``. A protocol of 10
   sessions or fewer (every one but Meta-World's 200) is never cut by this rule.
3. The sessions: ``sessions = ceil(total_feedback / feedback_per_session)``, the first right after
   pre-training, then one every ``feedback_every = max(100, min(every, spread))`` steps, where
   ``spread = span // (sessions + 1)``, rounded down to a multiple of 100: the whole budget is asked, and
   the last session still leaves an interval of training after it. Where rule 2 kept the paced sessions,
   ``spread >= every`` and the protocol's interval stays.
4. Where even 100-step intervals cannot fit every session (a run of a few thousand steps), the budget
   shrinks to the whole sessions that fit: ``total_feedback = min(total, fit * per_session)`` with
   ``fit = span // feedback_every``.

Labels per session and evaluation are never changed. Scaling a scaled protocol to the same length changes
nothing (the run is then not shorter than its protocol, and rule 3 keeps its interval). What the rule gives
the paper's tasks at rime_agent's ``cpu`` length, 120k steps (pre-training 1,000 + 9,000, span 110,000):

- Walker-walk at mistake 0.3 (1,000 labels, 100 every 20,000): only ``110000 // 20000 - 1 = 4`` sessions
  fit at the protocol's interval, so rule 2 keeps all 10 and rule 3 brings them closer,
  ``110000 // 11 = 10,000`` steps apart: 1,000 labels (the whole budget), 100 every 10,000 steps from step
  10,000 to 100,000. Cheetah-run and Quadruped-walk (10 sessions, every 20,000 and 30,000) the same: the
  whole budget every 10,000 steps.
- Button-press at mistake 0.3 (20,000 labels, 100 every 5,000, 200 sessions): ``110000 // 5000 - 1 = 21``
  sessions fit at the paper's interval: 2,100 labels, 100 every 5,000 steps from step 10,000 to 110,000,
  the paper's label density for as long as the run lasts. Every Meta-World row gets 21 sessions of its
  size: Sweep-into as Button-press, 2,100 labels at mistake 0.2 and 0.3, 1,050 at 0.1 (sessions of 50);
  Hammer 2,100 at 0.1, 4,200 at 0.2 (200 a session), 8,400 at 0.3 (400 a session).

So one rule explains both: a task's protocol schedule, at its own pace, for as long as a shorter run can hold
it, but never fewer than 10 sessions while 10 fit. Why the floor: Walker's budget spans its whole 1M-step
protocol, so its density at 120k would be 4 sessions, 400 labels; a cpu run keeps its 10 sessions (every
budget of 10 sessions or fewer is kept whole wherever rule 4 lets it). Why not 10 sessions for Meta-World too
(the rule's earlier form, which cut its 200 sessions to 10, every 10,000 steps at 120k): that kept 1,000 of
its 20,000 labels, 5% of the paper's budget at 12% of its steps, where the paper's own trade-off table has
RIME at mistake 0.3 fall from 80 with 20,000 labels to 38.8 +- 33.8 with 10,000. The cost: a session trains
the reward model on every label held, so a run's reward training grows with the square of its session count
(``benchmarks/results/session_cost.json``): Button-press's 21 sessions of 100 cost 3.9-4.1 times 10 of them,
measured in one learner's sessions (``benchmarks/results/session_cost_metaworld_density.json``: 8.5-12.3
minutes of reward training a cell at 7-10 epochs a session, against 2.1-3.1, one torch thread; by labels held
alone, 4.2). The rule is :func:`_scaled_pretraining` and :func:`_scaled_sessions`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace

from pbrl_envs.suites.spec import TaskSpec

MIN_SESSION_INTERVAL = 100
"""The shortest interval between feedback sessions that :meth:`Protocol.scaled` makes, in env steps (also
the multiple intervals are rounded down to)."""

MIN_SCALED_SESSIONS = 10
"""The fewest feedback sessions rule 2 of :meth:`Protocol.scaled` cuts a shorter run's protocol to, where
fewer would fit at the protocol's own interval: the session count of every protocol but Meta-World's (so
none of them is cut, and Meta-World's 200 are cut to no fewer than 10)."""

PRETRAINING_SHARE = 3
"""Scaled pre-training ends by ``total_steps // PRETRAINING_SHARE``."""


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

    @property
    def pretraining_steps(self) -> int:
        """``seed_steps + unsupervised_steps``: the env step of the first feedback session."""
        return self.seed_steps + self.unsupervised_steps

    @property
    def sessions(self) -> int:
        """Feedback sessions that ask the whole budget: ``ceil(total_feedback / feedback_per_session)``."""
        return math.ceil(self.total_feedback / self.feedback_per_session) if self.total_feedback else 0

    @property
    def session_steps(self) -> tuple[int, ...]:
        """The env step of each feedback session: after pre-training, then every ``feedback_every``.

        Example:
            >>> from pbrl_envs import protocol_for
            >>> protocol_for("Walker-walk", 0.3).scaled(120_000).session_steps[:3]
            (10000, 20000, 30000)
        """
        return tuple(self.pretraining_steps + k * self.feedback_every for k in range(self.sessions))

    def scaled(self, total_steps: int, cap_sessions: bool = True) -> Protocol:
        """This protocol for a run of ``total_steps`` env steps, by the rule of :mod:`pbrl_envs.protocol`.

        Args:
            total_steps: The run's length.
            cap_sessions: Apply rule 2 (a shorter run asks at most ``max(10, paced)`` sessions, those
                that fit at the protocol's interval). ``False`` keeps a budget someone chose explicitly:
                rule 3 still spaces its sessions (closer, down to 100 steps apart, if they must be) and
                rule 4 cuts only what does not fit even then.

        Raises:
            ValueError: If ``total_steps`` is not a positive int.

        Example:
            >>> from pbrl_envs import protocol_for
            >>> walker = protocol_for("Walker-walk", 0.3).scaled(120_000)
            >>> walker.total_feedback, walker.feedback_per_session, walker.feedback_every
            (1000, 100, 10000)
            >>> button = protocol_for("Button-press", 0.3).scaled(120_000)  # the paper's density, 21 sessions
            >>> button.total_feedback, button.feedback_every, button.session_steps[::10]
            (2100, 5000, (10000, 60000, 110000))
            >>> protocol_for("Button-press", 0.3).scaled(120_000, cap_sessions=False).feedback_every
            500
            >>> reacher = protocol_for("Reacher", 0.3).scaled(1200)  # pre-training and budget shrink
            >>> reacher.seed_steps, reacher.unsupervised_steps, reacher.total_feedback, reacher.feedback_every
            (40, 360, 800, 100)
            >>> reacher.scaled(1200) == reacher
            True
        """
        if isinstance(total_steps, bool) or not isinstance(total_steps, numbers.Integral) or total_steps < 1:
            raise ValueError(f"total_steps must be a positive int, got {total_steps!r}")
        total_steps = int(total_steps)
        seed, unsupervised = _scaled_pretraining(
            self.seed_steps, self.unsupervised_steps, total_steps // PRETRAINING_SHARE
        )
        span = total_steps - seed - unsupervised
        per_session, every = self.feedback_per_session, self.feedback_every
        total, every = _scaled_sessions(
            self.total_feedback,
            per_session,
            every,
            span,
            shorter=cap_sessions and total_steps < self.total_steps,
        )
        values = {"total_steps": total_steps, "seed_steps": seed, "unsupervised_steps": unsupervised,
                  "total_feedback": total, "feedback_every": every}  # fmt: skip
        if all(getattr(self, name) == value for name, value in values.items()):
            return self
        original = self.source.split("; scaled to ")[0]
        source = f"{original}; scaled to {total_steps:,} env steps (Protocol.scaled)"
        return replace(self, **values, source=source)


def _scaled_pretraining(seed_steps: int, unsupervised_steps: int, limit: int) -> tuple[int, int]:
    """Seed and unsupervised steps, shrunk in proportion if together they exceed ``limit`` (rule 1)."""
    pretraining = seed_steps + unsupervised_steps
    if pretraining <= limit:
        return seed_steps, unsupervised_steps
    return seed_steps * limit // pretraining, unsupervised_steps * limit // pretraining


def _scaled_sessions(total: int, per_session: int, every: int, span: int, shorter: bool) -> tuple[int, int]:
    """``(total_feedback, feedback_every)`` for ``span`` steps after pre-training (rules 2 to 4)."""
    sessions = math.ceil(total / per_session) if total else 0
    if sessions == 0:
        return total, every
    paced = max(0, span) // every - 1  # rule 2: the sessions rule 3 places at the protocol's interval
    kept = max(MIN_SCALED_SESSIONS, paced)
    if shorter and sessions > kept:
        sessions, total = kept, kept * per_session
    spread = span // (sessions + 1) // MIN_SESSION_INTERVAL * MIN_SESSION_INTERVAL
    every = max(MIN_SESSION_INTERVAL, min(every, spread))
    fit = max(0, span) // every
    return min(total, fit * per_session), every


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
