"""The interface between the benchmark runner and any PbRL algorithm.

An algorithm is a factory ``make(env, seed, config) -> agent`` whose agent has ``learn(total_steps)`` and
``predict(obs, deterministic=True)``. That is all: the runner evaluates the agent's current policy on a
separate env instance every ``eval_every`` training steps (by watching the training env's steps), counts
the feedback used from the env, and writes the results, so the algorithm knows nothing about evaluation
or bookkeeping.

What the runner fixes for every algorithm of a cell, so that a comparison is fair by construction:

- the schedule: ``config.protocol`` is the env's protocol scaled to ``total_steps``
  (:meth:`pbrl_envs.Protocol.scaled`): the budget, labels per session, the session steps
  (``config.protocol.session_steps``) and pre-training. Follow it; the env's own ``protocol`` is the same;
- the budget: the env is made with ``feedback_budget=config.protocol.total_feedback``, so no algorithm can
  ask more (:class:`pbrl_envs.FeedbackBudgetExceeded`); the record keeps the labels asked, charged,
  skipped and refused;
- the teacher's noise: the env is made with a ``teacher_seed`` derived from the cell's seed, so every
  algorithm of a cell meets the same noise whether or how it seeds its resets;
- the evaluation episodes (a separate env seeded from the cell's seed).

**``predict`` is called from inside ``env.step()``.** The evaluation runs right after the training step
that completes a multiple of ``eval_every``, inside that ``step`` call, on the evaluation env. So
``predict`` must not step the training env or change training state, and must work mid-``learn`` (SB3's
``model.predict`` does).

**Steps.** ``learn`` should take exactly ``total_steps`` env steps. The runner counts the steps taken and
records them (``steps``) next to those asked (``total_steps``); the report flags a cell whose algorithm
took more or fewer (on-policy learners such as PPO round up to whole rollouts: stop them at
``total_steps``, or expect the flag).

**Resuming a killed cell** (optional). A factory with ``resumable = True`` builds agents that write
checkpoints into ``config.work_dir`` at least every ``config.checkpoint_every`` steps, at points where they
can continue exactly, saving the env they were given with :func:`pbrl_envs.save_env_state` (which holds the
runner's evaluation state too), and that have ``resume_from_checkpoint() -> int | None``: restore the
latest checkpoint of ``work_dir`` into the freshly built agent and return its step (``None``: none there;
``ValueError``: refused). The runner then calls ``learn(total_steps)``, which must continue from that step.
A killed cell of such an algorithm continues from its last checkpoint; any other starts again.

Two optional methods add to the result record:

- ``config_dict()``: the agent's fully resolved configuration, JSON-ready (recorded as
  ``resolved_config``);
- ``diagnostics()``: anything it measured about itself, JSON-ready (recorded as ``diagnostics``). The
  report reads two keys: ``"sessions"``, a list with one dict per feedback session, and from each the
  numbers it finds among :data:`DIAGNOSTIC_COLUMNS` (mean over sessions and seeds; a missing or
  non-numeric value is left out of the mean, a column no session has shows "–"); and ``"seconds"``, a
  dict of wall-clock seconds per part of the run, each second counted in one part only (the report's
  timing table shows each part's share of the cell). Everything else is kept in the record but not
  reported. RIME reports every column and its time split.

Two optional methods let the runner measure the algorithm's learned reward on held-out pairs
(:mod:`pbrl_envs.benchmark.heldout`: at each feedback session and at the end, on segment pairs of the
training env's history that it never queried, against the rational labels; recorded as ``heldout``):

- ``reward(obs, act)``: the learned reward of a batch of transitions, float ``(N,)`` for observations
  ``(N, obs_dim)`` and the env's actions ``(N, act_dim)`` (as ``PbRLEnv.segments`` returns them, the
  signature :class:`pbrl_envs.wrappers.LearnedReward` takes). Without it the record's ``heldout`` is
  ``None`` and the report shows "–";
- ``reward_saturation(obs, act)``: the share in [0, 1] of the reward's outputs on those transitions that
  are saturated (RIME: members' tanh outputs with slope under 0.01), or NaN.

Both must be methods of the agent's class (:func:`optional_method`) and, like ``predict``, must not change
training state: they are called from inside ``env.step()``.

Example (a complete, if useless, algorithm; a real one asks ``env.unwrapped.query`` for labels):
    >>> import gymnasium as gym, pbrl_envs
    >>> from pbrl_envs import AlgorithmConfig
    >>> class RandomPolicy:
    ...     def __init__(self, env, seed, config):
    ...         self.env, self.seed = env, seed
    ...     def learn(self, total_steps):
    ...         self.env.reset(seed=self.seed)
    ...         for _ in range(total_steps):
    ...             *_, terminated, truncated, _ = self.env.step(self.env.action_space.sample())
    ...             if terminated or truncated:
    ...                 self.env.reset()
    ...     def predict(self, obs, deterministic=True):
    ...         return self.env.action_space.sample()
    >>> agent = RandomPolicy(gym.make("PbRL/Reacher-oracle-v0"), 0, AlgorithmConfig(total_steps=100))
    >>> isinstance(agent, pbrl_envs.PbRLAlgorithm)
    True
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, runtime_checkable

import numpy as np

from pbrl_envs.protocol import Protocol

if TYPE_CHECKING:
    import gymnasium as gym

DIAGNOSTIC_COLUMNS: Mapping[str, str] = {
    "trusted_frac": "share of the labelled pairs trained on with the label given",
    "flipped_frac": "share of the labelled pairs trained on with the label flipped",
    "trust_precision": "of the pairs trusted, the share whose label is clean (equals the rational label)",
    "trust_recall": "of the clean labels, the share trusted",
    "flip_accuracy": "of the flipped labels, the share that undid a real mistake",
    "rational_agreement": "the reward model's preferences against the noise-free labels (ties left out)",
    "tau_lower": "the discriminator's lower KL threshold that session (RIME)",
}
"""The per-session keys of ``diagnostics()["sessions"]`` the report shows, with what each means. Shares are
in [0, 1]; the truth (clean, rational) comes from the env's evaluation-only ``feedback_log()``."""


@dataclass(frozen=True)
class AlgorithmConfig:
    """What the runner tells an algorithm about the run it is built for.

    Attributes:
        total_steps: Env steps of the run; ``learn`` is called with the same number, given here too so
            that schedules (feedback sessions, pre-training) can be planned at construction.
        preset: A size name (``smoke``, ``demo``, ``cpu``, ``paper``) that the algorithm maps to its own
            networks and schedules; an algorithm that has no such notion may ignore it.
        overrides: Algorithm-specific settings (for the rime_agent algorithms, dotted ``section.field``
            keys of ``RIMEConfig``), from the command line or the sweep file.
        work_dir: A folder the algorithm may write its own logs and checkpoints to, or ``None``.
        threads: Torch threads the algorithm should use (``None``: leave torch's default).
        device: The torch device: ``cpu``, ``cuda`` or ``auto``.
        protocol: The run's schedule: the env's protocol scaled to ``total_steps``
            (:meth:`pbrl_envs.Protocol.scaled`). The runner always sets it; :meth:`run_protocol` gives it
            for a config made by hand without one.
        checkpoint_every: Env steps between checkpoints of a resumable algorithm (0: none); the runner
            sets its evaluation interval. Checkpoints change nothing the run computes.
    """

    total_steps: int
    preset: str = "cpu"
    overrides: Mapping[str, Any] = field(default_factory=dict)
    work_dir: str | None = None
    threads: int | None = 1
    device: str = "cpu"
    protocol: Protocol | None = None
    checkpoint_every: int = 0

    def run_protocol(self, env: gym.Env) -> Protocol:
        """:attr:`protocol`, or where it is ``None``, ``env``'s protocol scaled to :attr:`total_steps`.

        Example:
            >>> import gymnasium as gym, pbrl_envs
            >>> env = gym.make("PbRL/Walker-walk-mistake0.3-v0")
            >>> AlgorithmConfig(total_steps=120_000).run_protocol(env).session_steps[:2]
            (10000, 20000)
        """
        return self.protocol if self.protocol is not None else env.unwrapped.protocol.scaled(self.total_steps)


@runtime_checkable
class PbRLAlgorithm(typing.Protocol):
    """An agent the runner can train and evaluate."""

    def learn(self, total_steps: int) -> Any:
        """Train for ``total_steps`` env steps on the env the agent was built with."""
        ...

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The action of the current policy for one observation ``(obs_dim,)``."""
        ...


AlgorithmFactory = Callable[..., PbRLAlgorithm]
"""``factory(env, seed, config)``: builds an agent on ``env`` (a ``PbRL/...`` env, possibly wrapped) from
an ``int`` seed and an :class:`AlgorithmConfig`. A factory with ``reveals_reward = True`` is given
``gym.make(id, reveal_reward=True)`` (the true reward; not PbRL, reported as such)."""


def reveals_reward(factory: AlgorithmFactory) -> bool:
    """Whether ``factory`` trains on the true reward (an upper bound, never a PbRL result)."""
    return bool(getattr(factory, "reveals_reward", False))


def resumable(factory: AlgorithmFactory) -> bool:
    """Whether ``factory``'s agents continue a killed cell from a checkpoint (see the module docstring)."""
    return bool(getattr(factory, "resumable", False))


def optional_report(agent: Any, method: str) -> Mapping[str, Any] | None:
    """``agent.method()`` if the agent defines it (``config_dict`` or ``diagnostics``), else ``None``."""
    fn = getattr(agent, method, None)
    return fn() if callable(fn) else None


def optional_method(agent: Any, name: str) -> Callable[..., Any] | None:
    """``agent.name`` if the agent's class defines it as a method (``reward``, ``reward_saturation``).

    An attribute of the instance is not taken for it: an agent that keeps its reward network as
    ``self.reward`` has no ``reward`` method (calling the network on numpy arrays would fail).

    Example:
        >>> class Agent:
        ...     def __init__(self):
        ...         self.reward_saturation = lambda obs, act: 0.0  # an attribute, not a method
        ...     def reward(self, obs, act):
        ...         return obs.sum(axis=1)
        >>> optional_method(Agent(), "reward") is not None, optional_method(Agent(), "reward_saturation")
        (True, None)
    """
    if not callable(getattr(type(agent), name, None)):
        return None
    return getattr(agent, name)
