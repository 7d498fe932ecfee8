"""Reward quality on held-out pairs: the runner's own measure of an algorithm's learned reward.

An algorithm's ``rational_agreement`` (its ``diagnostics()``) is measured on the labels its reward model
was trained on, so a model that memorised the teacher's noise looks as if it learned the task. The runner
measures every PbRL cell's learned reward on pairs the algorithm never saw, the same way for any
algorithm, evaluation only:

- **when**: at each feedback session, at the first training step after ``feedback_used`` grew (the
  algorithm has trained its reward on that session's labels by then), at most once per session of the
  cell's protocol (``Protocol.session_steps``; an algorithm that asks a label every step is measured once
  per session all the same); and once more at the end of the run (unless a measurement was just made);
- **which pairs**: :data:`HELDOUT_PAIRS` (the plan's ``heldout_pairs``) distinct pairs of the training
  env's current history, each segment one of its valid starts (``PbRLEnv.segment_starts``, the env's
  segment length), both orders of every pair the algorithm queried left out; drawn from a
  ``np.random.Generator`` seeded by the cell's seed and the session (:func:`draw_rng`), so every
  algorithm of a cell meets the same generator at the same session;
- **labels**: the rational teacher's (:func:`pbrl_envs.teachers.rational_label`, ties 0.5) on the
  segments' true returns from the hidden reward;
- **agreement** (:func:`agreement`): the share of the pairs with a rational preference (ties left out)
  that the learned reward orders the same way, on all pairs and on the pairs with a clear return gap
  (:func:`clear_gap`: true returns at least :data:`CLEAR_GAP` standard deviations of the returns of
  every valid segment apart), the definitions ``benchmarks/reward_robustness.py`` uses;
- **saturation**: the share of saturated outputs, where the algorithm reports one.

The learned reward comes from the optional agent method ``reward(obs, act) -> (N,)``, batched over
transitions (observations ``(N, obs_dim)``, the env's actions ``(N, act_dim)``: as ``PbRLEnv.segments``
returns them), and the share from ``reward_saturation(obs, act) -> float``; each is called once per
measurement, on every distinct transition of the drawn segments. An algorithm without ``reward`` is not
measured (its record holds ``None``, the report "–").

Nothing the algorithm sees changes: the measurement reads the history and the feedback log, draws from
its own generator, never queries the teacher and never steps an env (``tests/benchmark/test_heldout.py``
runs a cell with it on and off).

Example:
    >>> import gymnasium as gym, numpy as np
    >>> env = gym.make("PbRL/Reacher-mistake0.3-v0")
    >>> _ = env.reset(seed=0)
    >>> for _ in range(500):
    ...     *_, terminated, truncated, _ = env.step(env.action_space.sample())
    ...     if terminated or truncated:
    ...         _ = env.reset()
    >>> pairs = draw_pairs(env.unwrapped, 1000, draw_rng(0, session=1))
    >>> len(pairs), sorted(set(pairs.rational.tolist()))
    (1000, [0.0, 1.0])
    >>> def action_size(obs, act):  # a learned reward that knows nothing of Reacher's
    ...     return -np.abs(act).sum(axis=1)
    >>> row = measure(env.unwrapped, pairs, action_size, session=1, step=500)
    >>> row.pairs, 0.0 < row.agreement < 1.0, row.clear_pairs < row.pairs, row.saturated
    (1000, True, True, None)
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pbrl_envs.benchmark.algorithm import optional_method
from pbrl_envs.env import PbRLEnv
from pbrl_envs.teachers import rational_label

HELDOUT_PAIRS = 1000
"""Held-out pairs per measurement, the runner's default (the plan's ``heldout_pairs``; 0: none)."""

CLEAR_GAP = 0.5
"""A pair has a clear return gap when its true returns differ by at least this many standard deviations
of the true returns of every valid segment (``benchmarks/reward_robustness.py``'s ``--clear-gap``)."""

DRAW_ROUNDS = 10
"""Rounds of rejection sampling (self-pairs, queried pairs, repeats) before a draw settles for fewer pairs
than asked: only a history too short to hold that many distinct unqueried pairs gives fewer."""

_STREAM = 0x4E1D
"""Mixed into the cell's seed so the held-out draws are independent of every other stream of the cell."""

RewardFn = Callable[[np.ndarray, np.ndarray], Any]


def agreement(predicted0: np.ndarray, predicted1: np.ndarray, rational: np.ndarray) -> float | None:
    """The share of pairs with a rational preference that the predicted returns order the same way.

    ``predicted0``, ``predicted1``: ``(N,)`` predicted segment returns; ``rational``: ``(N,)`` rational
    labels (:func:`pbrl_envs.teachers.rational_label`: 0.0 the first segment preferred, 1.0 the second,
    0.5 a tie). Ties are left out; a pair is ordered right when "the first predicted higher" is "the first
    preferred", so a predicted tie counts as preferring the second segment (as ``reward_robustness.py``
    always has; drawn pairs come in random order, so such a tie is a coin flip). ``None`` without a
    single pair that is not a tie.

    Example:
        >>> agreement(np.array([1.0, 0.0, 5.0]), np.array([0.0, 1.0, 5.0]), np.array([0.0, 0.0, 0.5]))
        0.5
    """
    decided = rational != 0.5
    if not decided.any():
        return None
    return float(((predicted0 > predicted1) == (rational == 0.0))[decided].mean())


def clear_gap(
    returns0: np.ndarray, returns1: np.ndarray, spread: float, gap: float = CLEAR_GAP
) -> np.ndarray:
    """Which pairs, bool ``(N,)``: the pairs whose true returns differ by at least ``gap`` times ``spread``.

    ``spread`` is the standard deviation of the true returns of the segments the pairs are drawn from.

    Example:
        >>> clear_gap(np.array([0.0, 0.0]), np.array([1.0, 0.4]), spread=2.0).tolist()
        [True, False]
    """
    return np.abs(returns0 - returns1) >= gap * spread


def draw_rng(seed: int, session: int, end: bool = False) -> np.random.Generator:
    """The generator of one measurement's draw: the cell's seed, the session and whether it is the end's.

    The same for every algorithm of a cell at the same session; no other stream of the cell draws from it.

    Example:
        >>> bool(draw_rng(0, 3).random() == draw_rng(0, 3).random() != draw_rng(0, 3, end=True).random())
        True
    """
    return np.random.default_rng([seed, _STREAM, session, int(end)])


@dataclass(frozen=True)
class HeldOutPairs:
    """The drawn pairs of one measurement, with their truth. ``N`` pairs of ``H``-step segments.

    Attributes:
        starts0: int64 ``(N,)``: the first segment of each pair, a valid start of the env's history.
        starts1: int64 ``(N,)``: the second segment; no pair is one the algorithm queried, in either order.
        returns0: float64 ``(N,)``: the first segments' true returns (the hidden reward's sums).
        returns1: float64 ``(N,)``: the second segments' true returns.
        rational: float64 ``(N,)``: the rational label (:func:`pbrl_envs.teachers.rational_label`).
        spread: The standard deviation of the true returns of every valid segment of the history (NaN
            with none).
    """

    starts0: np.ndarray
    starts1: np.ndarray
    returns0: np.ndarray
    returns1: np.ndarray
    rational: np.ndarray
    spread: float

    def __len__(self) -> int:
        return len(self.starts0)


def draw_pairs(pbrl: PbRLEnv, n: int, rng: np.random.Generator) -> HeldOutPairs:
    """``n`` distinct pairs of valid segments of ``pbrl``'s history that it never answered, labelled.

    Reads the env's history and feedback log only (evaluation-only: nothing is charged, drawn from the
    env or the teacher, or changed). Fewer than ``n`` only where the history holds fewer such pairs
    (:data:`DRAW_ROUNDS`).
    """
    history, length = pbrl._history, pbrl.segment_length  # the hidden rewards, read as query() reads them
    starts = pbrl.segment_starts()
    log = pbrl.feedback_log()
    width = np.int64(pbrl.num_steps + 1)
    taken = np.minimum(log.starts0, log.starts1) * width + np.maximum(log.starts0, log.starts1)
    first: list[np.ndarray] = []
    second: list[np.ndarray] = []
    have = 0
    for _ in range(DRAW_ROUNDS if len(starts) >= 2 else 0):
        if have >= n:
            break
        s0, s1 = starts[rng.integers(len(starts), size=(2, n - have))]
        key = np.minimum(s0, s1) * width + np.maximum(s0, s1)
        keep = (s0 != s1) & ~np.isin(key, taken)
        _, index = np.unique(key[keep], return_index=True)  # the first of each repeated pair
        index = np.sort(np.flatnonzero(keep)[index])
        first.append(s0[index])
        second.append(s1[index])
        taken = np.concatenate([taken, key[index]])
        have += len(index)
    s0 = np.concatenate(first)[:n] if first else np.zeros(0, np.int64)
    s1 = np.concatenate(second)[:n] if second else np.zeros(0, np.int64)
    ret0, ret1 = (history.rewards[history.slots(s, length)].sum(axis=1) for s in (s0, s1))
    return HeldOutPairs(s0, s1, ret0, ret1, rational_label(ret0, ret1), _returns_spread(pbrl, starts))


def _returns_spread(pbrl: PbRLEnv, starts: np.ndarray) -> float:
    """The standard deviation of the true returns of the segments starting at ``starts`` (NaN: none)."""
    if len(starts) == 0:
        return math.nan
    history, length = pbrl._history, pbrl.segment_length
    oldest = history.oldest_id
    held = history.rewards[np.arange(oldest, history.num_steps) % history.capacity]
    total = np.concatenate([[0.0], np.cumsum(held)])
    return float((total[starts - oldest + length] - total[starts - oldest]).std())


@dataclass(frozen=True)
class HeldOutRow:
    """One measurement of a cell's learned reward, as its record keeps it (``record["heldout"]``).

    Attributes:
        session: The protocol's feedback session whose labels the reward was last trained on, from 1
            (0: before the first session step).
        step: The training env step it was measured at.
        end: Whether it is the end-of-run measurement.
        pairs: Held-out pairs drawn.
        agreement: Agreement with the rational labels on them (ties left out; ``None``: none but ties).
        clear_pairs: Of them, the pairs with a clear return gap.
        agreement_clear: Agreement on those (``None``: none).
        saturated: The share of saturated outputs on the pairs' transitions (``None``: not reported).
    """

    session: int
    step: int
    end: bool
    pairs: int
    agreement: float | None
    clear_pairs: int
    agreement_clear: float | None
    saturated: float | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return asdict(self)


def measure(
    pbrl: PbRLEnv, pairs: HeldOutPairs, reward: RewardFn, session: int, step: int, end: bool = False,
    saturation: RewardFn | None = None,
) -> HeldOutRow:  # fmt: skip
    """Score ``reward`` (and ``saturation``, if given) on ``pairs`` of ``pbrl``'s history.

    Each distinct transition of the pairs' segments is passed once, in one batch.

    Raises:
        ValueError: ``reward`` returned other than one number per transition, or ``saturation`` other
            than a share in [0, 1] (or NaN).
    """
    history, length = pbrl._history, pbrl.segment_length
    steps0, steps1 = (s[:, None] + np.arange(length) for s in (pairs.starts0, pairs.starts1))
    ids = np.unique(np.concatenate([steps0.ravel(), steps1.ravel()]))
    obs, act = history.observations[ids % history.capacity], history.actions[ids % history.capacity]
    predicted = np.zeros(0) if len(ids) == 0 else _rewards(reward, obs, act)
    returns0, returns1 = (predicted[np.searchsorted(ids, s)].sum(axis=1) for s in (steps0, steps1))
    clear = clear_gap(pairs.returns0, pairs.returns1, pairs.spread)
    share = None if saturation is None or len(ids) == 0 else _share(saturation(obs, act))
    return HeldOutRow(
        session=session, step=step, end=end, pairs=len(pairs),
        agreement=agreement(returns0, returns1, pairs.rational), clear_pairs=int(clear.sum()),
        agreement_clear=agreement(returns0[clear], returns1[clear], pairs.rational[clear]), saturated=share,
    )  # fmt: skip


def _rewards(reward: RewardFn, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    """``reward(obs, act)`` as float64 ``(N,)``; a one-line error for anything else."""
    out = reward(obs, act)
    detach = getattr(out, "detach", None)  # a torch tensor
    values = np.asarray(detach().cpu().numpy() if callable(detach) else out, dtype=np.float64)
    if values.shape != (len(obs),):
        raise ValueError(
            f"the agent's reward(obs {obs.shape}, act {act.shape}) returned shape {values.shape}; the runner "
            f"needs one reward per transition, shape ({len(obs)},)"
        )
    return values


def _share(value: Any) -> float | None:
    """A saturation share in [0, 1]; ``None`` for NaN; a one-line error for anything else."""
    number = isinstance(value, int | float | np.number) and not isinstance(value, bool | np.bool_)
    if number and math.isnan(value):
        return None
    if not number or not 0.0 <= value <= 1.0:
        raise ValueError(
            f"the agent's reward_saturation returned {value!r}; the runner needs a share in [0, 1] (or NaN)"
        )
    return float(value)


class HeldOutMeter:
    """The runner's held-out measurements of one cell: when they are due, and the rows so far.

    :class:`pbrl_envs.benchmark.schedule.EvaluationSchedule` calls :meth:`after_step` after every
    training step and saves :meth:`state_dict` with its checkpoint state, so the rows of the sessions
    before a checkpoint survive a resumed cell.

    Args:
        pbrl: The training env.
        seed: The cell's seed (the draws' root, :func:`draw_rng`).
        pairs: Pairs per measurement (>= 1).
        session_steps: The protocol's feedback session steps.
    """

    def __init__(self, pbrl: PbRLEnv, seed: int, pairs: int, session_steps: Sequence[int]) -> None:
        self.pbrl, self.seed, self.pairs = pbrl, seed, pairs
        self.session_steps = list(session_steps)
        self.reward: RewardFn | None = None
        self.saturation: RewardFn | None = None
        self.rows: list[HeldOutRow] = []
        self.seconds = 0.0
        """Wall-clock seconds of the measurements, this attempt's and the earlier ones' up to a checkpoint."""
        self._seen = 0
        """``feedback_used`` at the last step seen."""
        self._session: int | None = None
        """The session measured last (``None``: none yet)."""

    def attach(self, agent: Any) -> None:
        """Measure ``agent``'s ``reward`` and ``reward_saturation`` methods, where it has them."""
        self.reward = optional_method(agent, "reward")
        self.saturation = optional_method(agent, "reward_saturation")

    def after_step(self, steps: int) -> None:
        """After the ``steps``-th training step: measure if labels came since the last one, once a session."""
        used = self.pbrl.feedback_used
        if self.reward is None or used == self._seen:
            return
        self._seen = used
        session = bisect.bisect_right(self.session_steps, steps - 1)  # the labels came after step - 1
        if session != self._session:
            self._session = session
            self._measure(session, steps, end=False)

    def at_end(self, steps: int) -> None:
        """The end-of-run measurement (none where the last one was at this step)."""
        if self.reward is None or (self.rows and self.rows[-1].step == steps):
            return
        self._measure(bisect.bisect_right(self.session_steps, steps), steps, end=True)

    def _measure(self, session: int, steps: int, end: bool) -> None:
        assert self.reward is not None
        start = time.perf_counter()
        pairs = draw_pairs(self.pbrl, self.pairs, draw_rng(self.seed, session, end))
        self.rows.append(measure(self.pbrl, pairs, self.reward, session, steps, end, self.saturation))
        self.seconds += time.perf_counter() - start

    def records(self) -> list[dict[str, Any]] | None:
        """The rows as the record keeps them; ``None`` for an agent without ``reward``."""
        return None if self.reward is None else [row.to_dict() for row in self.rows]

    # ------------------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """JSON-ready: the rows, the last session measured, the labels seen, the seconds."""
        return {"rows": [row.to_dict() for row in self.rows], "session": self._session, "seen": self._seen,
                "seconds": self.seconds}  # fmt: skip

    def load_state_dict(self, state: Any, where: str) -> None:
        """Restore :meth:`state_dict`, checked first (a one-line ``ValueError`` names ``where`` and field)."""
        rows = checked_state(state, where)
        self.rows = [HeldOutRow(**row) for row in rows]
        self._session, self._seen, self.seconds = state["session"], state["seen"], float(state["seconds"])


def checked_state(state: Any, where: str) -> list[Mapping[str, Any]]:
    """The rows of a saved :meth:`HeldOutMeter.state_dict`, every field checked."""
    from pbrl_envs.benchmark.records import heldout_problem

    if not isinstance(state, Mapping):
        raise ValueError(f"{where}: field 'heldout' must be an object, got {state!r}")
    for name, ok in (
        ("session", lambda v: v is None or (isinstance(v, int) and not isinstance(v, bool) and v >= 0)),
        ("seen", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0),
        ("seconds", lambda v: isinstance(v, int | float) and not isinstance(v, bool) and v >= 0),
    ):
        if not ok(state.get(name)):
            raise ValueError(f"{where}: field 'heldout.{name}' is {state.get(name)!r}, not a number >= 0")
    problem = heldout_problem(state.get("rows"))
    if problem is not None:
        raise ValueError(f"{where}: field 'heldout.rows': {problem}")
    return state["rows"]
