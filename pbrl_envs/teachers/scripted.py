"""Scripted teachers: noisy preference labels computed from true per-step rewards.

The teacher models follow Lee et al. (2021, B-Pref) and the RIME paper's appendix "Details of scripted
teachers", applied in B-Pref's order: skip, equal mask, myopic discount, (stochastic) label, mistake flip,
equal, skip.
Differences from B-Pref's ``get_label``, all deliberate:

- thresholds are ``eps * H * mean_step_reward``, recomputed on every call (B-Pref uses ``eps**2`` from its
  second feedback session on, by a bug);
- the equal threshold uses ``abs(...)`` so that tasks with negative rewards still get a nonnegative threshold;
- the skip threshold keeps its sign and applies whatever it is (B-Pref applies Skip only when its threshold is
  positive, which makes Skip a silent oracle on negative-reward tasks);
- an exact tie gets the label 0.5 (B-Pref prefers the first segment), and a 0.5 label is never flipped;
- all noise is keyed on the (canonicalised) pair of segment ids, so a pair always gets the same answer and the
  swapped pair gets the mirrored answer;
- skipped queries are returned as NaN rows instead of being dropped, so outputs stay aligned with inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from pbrl_envs.teachers.config import TeacherConfig
from pbrl_envs.teachers.noise import PairNoise, SeedLike, Stream

__all__ = ["Labels", "ScriptedTeacher", "make_teacher", "rational_label"]


@dataclass(frozen=True, eq=False)
class Labels:
    """Preference labels for N queries, in the caller's order. The arrays are read-only.

    Attributes:
        labels: float32 (N,): 0.0 = first segment preferred, 1.0 = second, 0.5 = equal, NaN = skipped.
        rational: float32 (N,): the oracle label on undiscounted returns (0.0 / 1.0, 0.5 for an exact tie),
            before myopia, sampling, mistakes, equal and skip.
        flipped: bool (N,): a mistake flip changed the final label (never set on equal, skipped or tie rows).
        skipped: bool (N,): the skip teacher declined the query (``labels`` is NaN).
        equal: bool (N,): the equal teacher set the label to 0.5 (never set on skipped rows).
        corrupted: bool (N,): not skipped and ``labels != rational``.

    Example:
        >>> t = ScriptedTeacher("oracle", seed=0)
        >>> out = t.label(np.ones((2, 3)), np.zeros((2, 3)), np.array([0, 1]), np.array([2, 3]), 0.5)
        >>> len(out), out.labels.tolist(), out.corrupted.tolist()
        (2, [0.0, 0.0], [False, False])
    """

    labels: np.ndarray
    rational: np.ndarray
    flipped: np.ndarray
    skipped: np.ndarray
    equal: np.ndarray
    corrupted: np.ndarray

    def __post_init__(self) -> None:
        """Check that all arrays are 1-D of one length, and make them read-only."""
        n = self.labels.shape
        for f in fields(self):
            arr = getattr(self, f.name)
            if not isinstance(arr, np.ndarray) or arr.shape != n or arr.ndim != 1:
                raise ValueError(
                    f"Labels.{f.name} must be a 1-D array of shape {n}, "
                    f"got {type(arr).__name__} of shape {getattr(arr, 'shape', None)}"
                )
            arr.setflags(write=False)

    def __len__(self) -> int:
        return int(self.labels.shape[0])


def rational_label(ret0: np.ndarray, ret1: np.ndarray) -> np.ndarray:
    """The rational (oracle) label of pairs of segment returns, the rule every scripted teacher starts from.

    float64, the shape of ``ret0`` and ``ret1``: 1.0 where ``ret1 > ret0`` (the second segment preferred),
    0.0 where smaller, 0.5 on an exact tie. :attr:`Labels.rational` is this on the undiscounted returns;
    the benchmark runner's held-out pairs are labelled with it too.

    Example:
        >>> rational_label(np.array([1.0, 2.0, 3.0]), np.array([2.0, 1.0, 3.0])).tolist()
        [1.0, 0.0, 0.5]
    """
    return np.where(ret1 > ret0, 1.0, np.where(ret1 < ret0, 0.0, 0.5))


def _canonical(x0: np.ndarray, x1: np.ndarray, swap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reorder per-pair values ``(x0, x1)`` into the canonical ``(lo, hi)`` order given by ``swap``."""
    return np.where(swap, x1, x0), np.where(swap, x0, x1)


def _sigmoid(z: np.ndarray) -> np.ndarray:
    """Numerically stable logistic function (no overflow for any float input)."""
    e = np.exp(-np.abs(z))
    return np.where(z >= 0, 1.0 / (1.0 + e), e / (1.0 + e))


def _check_rewards(name: str, rewards: np.ndarray) -> np.ndarray:
    """Return ``rewards`` as a C-contiguous float64 (N, H) array, or raise ``ValueError``."""
    arr = np.asarray(rewards)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array of shape (N, H), got shape {arr.shape}")
    if arr.shape[1] < 1:
        raise ValueError(f"{name} must have segment length H >= 1, got shape {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"{name} must be finite, got {arr[row, col]} at [{row}, {col}]")
    return arr


def _check_keys(name: str, keys: np.ndarray, n: int) -> np.ndarray:
    """Return ``keys`` as an int64 (N,) array, or raise ``ValueError``."""
    arr = np.asarray(keys)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(
            f"{name} must be a 1-D array of shape ({n},), one id per pair, got shape {arr.shape}"
        )
    if arr.size == 0:
        return arr.astype(np.int64)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"{name} must have an integer dtype, got {arr.dtype}")
    if not np.can_cast(arr.dtype, np.int64) and arr.max() > np.iinfo(np.int64).max:
        raise ValueError(f"{name} must fit in int64, got max {arr.max()}")
    return arr.astype(np.int64)


def _check_scalar(name: str, value: float) -> float:
    """Return ``value`` as a finite float, or raise ``ValueError``."""
    arr = np.asarray(value)
    if arr.ndim != 0 or arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    out = float(arr)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    return out


def _check_returns(ret_lo: np.ndarray, ret_hi: np.ndarray) -> None:
    """Raise ``ValueError`` if a segment return overflowed float64."""
    if not (np.isfinite(ret_lo).all() and np.isfinite(ret_hi).all()):
        raise ValueError("segment returns overflow float64; the rewards are too large in magnitude")


class ScriptedTeacher:
    """A stateless scripted teacher whose noise is keyed on segment pairs.

    Args:
        config: A :class:`TeacherConfig`, or a spec string such as ``'mistake0.3'``.
        seed: An int >= 0, a ``np.random.SeedSequence``, or None for fresh entropy.

    Attributes:
        config: The teacher configuration.
        seed: The int seed actually used; ``ScriptedTeacher(config, seed=teacher.seed)`` repeats the labels.

    Example:
        >>> teacher = ScriptedTeacher("mistake0.3", seed=42)
        >>> teacher.config.eps_mistake, teacher.seed
        (0.3, 42)
    """

    def __init__(self, config: TeacherConfig | str, seed: SeedLike = None) -> None:
        if isinstance(config, str):
            config = TeacherConfig.parse(config)
        elif not isinstance(config, TeacherConfig):
            raise ValueError(f"config must be a TeacherConfig or a spec string, got {config!r}")
        self.config: TeacherConfig = config
        self._noise = PairNoise.from_seed(seed)
        self.seed: int = self._noise.seed

    def __repr__(self) -> str:
        return f"ScriptedTeacher({self.config.name!r}, seed={self.seed})"

    def label(
        self,
        rewards0: np.ndarray,
        rewards1: np.ndarray,
        keys0: np.ndarray,
        keys1: np.ndarray,
        mean_step_reward: float,
    ) -> Labels:
        """Label N segment pairs.

        Each pair is canonicalised to ``(lo, hi) = (min(key), max(key))`` and labelled in that order; rows
        with ``keys0 > keys1`` are mirrored at the end (label ``1 - label``; 0.5 and NaN unchanged). Rows with
        equal keys are labelled in the given order.

        Args:
            rewards0: float (N, H) true per-step rewards of the first segments.
            rewards1: float (N, H) true per-step rewards of the second segments.
            keys0: int64 (N,) unique ids of the first segments (e.g. their start step ids).
            keys1: int64 (N,) unique ids of the second segments.
            mean_step_reward: Mean true per-step reward of recent episodes; the skip and equal thresholds are
                ``eps * H * mean_step_reward``.

        Returns:
            The labels and per-row diagnostics, in the caller's order.

        Raises:
            ValueError: If the rewards are not finite 2-D arrays of one shape with H >= 1, the keys are not
                1-D integer arrays of length N, or ``mean_step_reward`` is not a finite number.

        Example:
            >>> teacher = ScriptedTeacher("oracle", seed=0)
            >>> r0 = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
            >>> r1 = np.array([[1.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
            >>> teacher.label(r0, r1, np.array([0, 2, 4]), np.array([1, 3, 5]), 0.5).labels
            array([1. , 0. , 0.5], dtype=float32)
        """
        r0 = _check_rewards("rewards0", rewards0)
        r1 = _check_rewards("rewards1", rewards1)
        if r0.shape != r1.shape:
            raise ValueError(f"rewards0 and rewards1 must have the same shape, got {r0.shape} and {r1.shape}")
        n, horizon = r0.shape
        k0 = _check_keys("keys0", keys0, n)
        k1 = _check_keys("keys1", keys1, n)
        msr = _check_scalar("mean_step_reward", mean_step_reward)
        if n == 0:
            empty_f, empty_b = np.zeros(0, np.float32), np.zeros(0, bool)
            return Labels(empty_f, empty_f.copy(), empty_b, empty_b.copy(), empty_b.copy(), empty_b.copy())

        cfg = self.config
        swap = k0 > k1
        lo, hi = np.minimum(k0, k1), np.maximum(k0, k1)
        # Row sums do not depend on the batch (each contiguous row is reduced on its own), so the returns of
        # the canonical (lo, hi) order are the per-array sums swapped where keys0 > keys1.
        with np.errstate(over="ignore"):  # overflow is reported below as a ValueError
            ret_lo, ret_hi = _canonical(r0.sum(axis=1), r1.sum(axis=1), swap)
        _check_returns(ret_lo, ret_hi)
        rational = rational_label(ret_lo, ret_hi)

        # 1. skip and 2. equal masks, on undiscounted returns.
        skipped = np.zeros(n, dtype=bool)
        if cfg.eps_skip > 0.0:
            skipped = np.maximum(ret_lo, ret_hi) < cfg.eps_skip * horizon * msr
        equal = np.zeros(n, dtype=bool)
        if cfg.eps_equal > 0.0:
            equal = (np.abs(ret_hi - ret_lo) < abs(cfg.eps_equal * horizon * msr)) & ~skipped

        # 3. myopic discount: step t of H weighted gamma ** (H - 1 - t), the last step weight 1.
        if cfg.gamma < 1.0:
            weights = cfg.gamma ** np.arange(horizon - 1, -1, -1, dtype=np.float64)
            with np.errstate(over="ignore"):
                disc_lo, disc_hi = _canonical((r0 * weights).sum(axis=1), (r1 * weights).sum(axis=1), swap)
            _check_returns(disc_lo, disc_hi)
        else:
            disc_lo, disc_hi = ret_lo, ret_hi

        # 4. label: rational on the (discounted) returns, or a Bradley-Terry sample.
        if cfg.beta is None:
            label = rational_label(disc_lo, disc_hi)
        else:
            with np.errstate(over="ignore"):
                p_hi = _sigmoid(cfg.beta * (disc_hi - disc_lo))
            label = (self._noise.uniform(Stream.STOCHASTIC, lo, hi) < p_hi).astype(np.float64)

        # 5. mistake: flip non-tie labels with probability eps_mistake.
        flipped = np.zeros(n, dtype=bool)
        if cfg.eps_mistake > 0.0:
            flip = (self._noise.uniform(Stream.MISTAKE, lo, hi) < cfg.eps_mistake) & (label != 0.5)
            label = np.where(flip, 1.0 - label, label)
            flipped = flip & ~equal & ~skipped

        # 6. equal overrides the mistake, 7. skipped rows get NaN.
        label[equal] = 0.5
        label[skipped] = np.nan
        corrupted = ~skipped & (label != rational)

        # Mirror back to the caller's order.
        label = np.where(swap, 1.0 - label, label)
        rational = np.where(swap, 1.0 - rational, rational)
        return Labels(
            labels=label.astype(np.float32),
            rational=rational.astype(np.float32),
            flipped=flipped,
            skipped=skipped,
            equal=equal,
            corrupted=corrupted,
        )


def make_teacher(spec: Any, seed: SeedLike = None) -> Any:
    """Build a :class:`ScriptedTeacher` (or a crowd's :class:`~pbrl_envs.teachers.crowd.CrowdTeacher`).

    Args:
        spec: A spec string such as ``'mistake0.1_skip0.1'`` or ``'crowdmixed_k3'``, a
            :class:`TeacherConfig` or a :class:`~pbrl_envs.teachers.crowd.CrowdConfig`.
        seed: An int >= 0, a ``np.random.SeedSequence``, or None for fresh entropy.

    Returns:
        The teacher: a ``CrowdTeacher`` for a crowd spec, else a ``ScriptedTeacher``.

    Example:
        >>> make_teacher("myopic0.9", seed=1)
        ScriptedTeacher('myopic0.9', seed=1)
        >>> make_teacher("crowdmixed_k3", seed=1)
        CrowdTeacher('crowdmixed_k3', seed=1)
    """
    from pbrl_envs.teachers.crowd import make_crowd_or_teacher

    return make_crowd_or_teacher(spec, seed=seed)
