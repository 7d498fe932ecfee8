"""What a cell measures of a learned reward: held-out agreement, Spearman, corruption detection.

- **agreement** (:func:`pbrl_envs.benchmark.heldout.agreement`): the share of the held-out pairs with a
  rational preference (ties left out) whose predicted returns order them the same way; a predicted tie
  counts as preferring the second segment, as in the RL track and ``reward_robustness.py``;
- **agreement_clear**: the same on the held-out pairs a clear return gap apart
  (:func:`pbrl_envs.benchmark.heldout.clear_gap`);
- **spearman**: Spearman's rank correlation of predicted and true returns of every held-out segment
  (average ranks for ties; ``None`` where either is constant);
- **detection** (learners with the ``trusted``/``flipped`` hooks): over the labels seen, flagged =
  not trusted (or flipped, without ``trusted``); precision = corrupted among flagged, recall = flagged
  among corrupted, and the flagged share (``None`` where there is nothing to divide by).

- **gap bins** (:func:`gap_bins`): the same by a pair's true return gap, in standard deviations of its
  pool's segment returns, in the bins of :data:`GAP_EDGES` (``reward_robustness.py``'s): held-out
  agreement per bin, and per bin of the training pairs seen, the corrupted share and the detection's
  flagged share, precision and recall: how far apart two segments' returns must be for a learner to
  order them, and for its detection to find their corrupted labels.

Predicted segment returns are sums of ``reward`` over the segment's steps, one call for every step of
every held-out segment (:func:`predicted_returns`).

Example:
    >>> spearman(np.array([1.0, 2.0, 3.0]), np.array([10.0, 30.0, 20.0]))
    0.5
    >>> detection(np.array([True, True, False, False]), np.array([True, False, True, False]))
    {'detect_precision': 0.5, 'detect_recall': 0.5, 'flagged': 0.5}
    >>> [r["pairs"] for r in gap_bins(np.array([0.05, 0.3, 3.0, 0.0]))]
    [2, 0, 1, 0, 0, 1]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pbrl_envs.benchmark.heldout import agreement
from pbrl_envs.reward_track.learner import checked_rewards
from pbrl_envs.reward_track.pools import Pool
from pbrl_envs.reward_track.sessions import HeldOut

GAP_EDGES = (0.0, 0.1, 0.25, 0.5, 1.0, 2.0)
"""The bins' lower edges (the last bin is open), in standard deviations of the pool's segment returns."""


def gap_bins(
    gap: np.ndarray, agree: np.ndarray | None = None, corrupted: np.ndarray | None = None,
    flagged: np.ndarray | None = None, edges: tuple[float, ...] = GAP_EDGES,
) -> list[dict[str, Any]]:  # fmt: skip
    """One row per bin ``[lo, hi)`` of ``gap`` ``(N,)``: pairs, and the shares the given masks make.

    ``agree``: bool, the pair is ordered right (its bin's ``agreement``, over the pairs with a gap above
    0); ``corrupted`` and ``flagged``: bool, the label is corrupted / flagged (the bin's ``corrupted``,
    ``flagged``, ``precision`` and ``recall``). A share over no pairs is ``None``.
    """

    def share(mask: np.ndarray) -> float | None:
        return float(mask.mean()) if len(mask) else None

    rows = []
    for lo, hi in zip(edges, [*edges[1:], None], strict=True):
        inside = (gap >= lo) & (gap < hi if hi is not None else True)
        row: dict[str, Any] = {"gap_lo": lo, "gap_hi": hi, "pairs": int(inside.sum())}
        if agree is not None:
            row["agreement"] = share(agree[inside & (gap > 0)])
        if corrupted is not None:
            row["corrupted"] = share(corrupted[inside])
            if flagged is not None:
                c, f = corrupted[inside], flagged[inside]
                row.update(flagged=share(f), precision=share(c[f]), recall=share(f[c]))
        rows.append(row)
    return rows


def _ranks(values: np.ndarray) -> np.ndarray:
    """Ranks from 0, ties given their average rank."""
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(len(values))
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    return (np.bincount(inverse, weights=ranks) / counts)[inverse]


def spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's rank correlation of ``x`` and ``y`` (average ranks); ``None`` if either is constant."""
    if len(x) < 2 or np.all(x == x[0]) or np.all(y == y[0]):
        return None
    return float(np.corrcoef(_ranks(x), _ranks(y))[0, 1])


def predicted_returns(learner: Any, pool: Pool, segments: np.ndarray, name: str) -> np.ndarray:
    """float64 ``(len(segments),)``: the learner's return of each pool segment (one ``reward`` call)."""
    obs, act = pool.obs[segments], pool.act[segments]
    flat = checked_rewards(learner, obs.reshape(-1, obs.shape[-1]), act.reshape(-1, act.shape[-1]), name)
    return flat.reshape(len(segments), -1).sum(axis=1)


def heldout_scores(learner: Any, pool: Pool, pairs: HeldOut, name: str) -> dict[str, Any]:
    """Agreement (all and clear-gap pairs, with their counts) and Spearman on the held-out pool."""
    segments = pool.heldout
    predicted = np.zeros(len(pool.obs))
    predicted[segments] = predicted_returns(learner, pool, segments, name)
    p0, p1, clear = predicted[pairs.first], predicted[pairs.second], pairs.clear
    return {
        "agreement": agreement(p0, p1, pairs.rational), "heldout_pairs": int(len(pairs.first)),
        "agreement_clear": agreement(p0[clear], p1[clear], pairs.rational[clear]),
        "clear_pairs": int(clear.sum()), "spearman": spearman(predicted[segments], pool.returns[segments]),
    }  # fmt: skip


def gap_record(
    learner: Any, pool: Pool, pairs: HeldOut, name: str, first: np.ndarray, second: np.ndarray,
    corrupted: np.ndarray, flagged: np.ndarray | None,
) -> dict[str, Any]:  # fmt: skip
    """The record's ``gap_bins``: held-out agreement, and the training pairs' detection, by gap.

    ``first``, ``second``: pool indices of the labels seen; ``corrupted``, ``flagged``: theirs.
    """
    held = pool.heldout
    predicted = np.zeros(len(pool.obs))
    predicted[held] = predicted_returns(learner, pool, held, name)
    returns = pool.returns
    p0, p1 = predicted[pairs.first], predicted[pairs.second]
    agree = (p0 > p1) == (pairs.rational == 0.0)
    spread = float(returns[held].std()) or 1.0
    train = float(returns[pool.train].std()) or 1.0
    return {
        "edges": list(GAP_EDGES),
        "heldout": gap_bins(np.abs(returns[pairs.first] - returns[pairs.second]) / spread, agree),
        "training": gap_bins(np.abs(returns[first] - returns[second]) / train, None, corrupted, flagged),
    }


def detection(flagged: np.ndarray | None, corrupted: np.ndarray) -> dict[str, float | None]:
    """Precision and recall of ``flagged`` against ``corrupted`` (bool ``(L,)``), and the flagged share."""
    if flagged is None:
        return {"detect_precision": None, "detect_recall": None, "flagged": None}
    return {
        "detect_precision": float(corrupted[flagged].mean()) if flagged.any() else None,
        "detect_recall": float(flagged[corrupted].mean()) if corrupted.any() else None,
        "flagged": float(flagged.mean()) if len(flagged) else None,
    }
