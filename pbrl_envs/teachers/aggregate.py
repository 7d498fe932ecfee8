"""Aggregating several labellers' answers to one label per pair, with crowd-kit's aggregators (``[crowd]``).

The one conversion: our labels (``0`` first preferred, ``1`` second, ``0.5`` equal, NaN skipped), each with
its pair and its labeller id, become crowd-kit's frame (columns ``task``, ``worker``, ``label``; one row a
label, skips left out, ``0.5`` a third class), its aggregator runs, and its answer comes back as one label
per pair in our encoding. The aggregators are crowd-kit's (Majority vote, Dawid-Skene, GLAD,
One-coin Dawid-Skene); nothing here is an EM of its own. crowd-kit and pandas are imported on first use,
so ``import pbrl_envs`` stays light; without them a call raises :class:`pbrl_envs.MissingExtra` naming the
``[crowd]`` extra.

A label must be oriented alike for all of one pair's rows (as an env's query gives them: a pair's ``k``
member labels share its order).

Example:
    >>> import numpy as np
    >>> pair = np.array([0, 0, 0, 1, 1, 1])
    >>> labeller = np.array(["a", "b", "c", "a", "b", "c"])
    >>> labels = np.array([1, 1, 0, 0, 0, np.nan], dtype=np.float32)
    >>> out = aggregate(pair, labeller, labels, "majority")
    >>> out.pair.tolist(), out.labels.tolist()
    ([0, 1], [1.0, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pbrl_envs.extras import require

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["AGGREGATORS", "Aggregated", "aggregate", "first_rows", "from_frame", "to_frame"]

AGGREGATORS: dict[str, str] = {
    "majority": "MajorityVote",
    "dawid-skene": "DawidSkene",
    "one-coin-dawid-skene": "OneCoinDawidSkene",
    "glad": "GLAD",
}
"""Our names of crowd-kit's classification aggregators (``crowdkit.aggregation``), and their classes.

(Not Wawa: crowd-kit 1.4.2's ``Wawa.predict`` fails under scikit-learn 1.6+, the lock's 1.9.1.)"""

_ITERATIVE = {"dawid-skene", "one-coin-dawid-skene", "glad"}


@dataclass(frozen=True)
class Aggregated:
    """One label per pair, ``P`` pairs (those with at least one answered label), in first-seen order.

    Attributes:
        pair: ``(P,)``: the pair ids, as given (their dtype kept).
        labels: float32 ``(P,)``: 0, 1 or 0.5.
        votes: int64 ``(P,)``: answered labels the pair had.
    """

    pair: np.ndarray
    labels: np.ndarray
    votes: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)


def _checked(pair: Any, labeller: Any, labels: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pair, labeller = np.asarray(pair), np.asarray(labeller).astype(str)
    labels = np.asarray(labels, dtype=np.float32)
    if not (pair.ndim == labeller.ndim == labels.ndim == 1) or not len(pair) == len(labeller) == len(labels):
        raise ValueError(
            f"pair, labeller and labels must be 1-D of one length, got shapes {pair.shape}, "
            f"{labeller.shape} and {labels.shape}"
        )
    answered = labels[~np.isnan(labels)]
    bad = answered[~np.isin(answered, (0.0, 0.5, 1.0))]
    if len(bad):
        raise ValueError(f"labels must be 0, 0.5, 1 or NaN (skipped), got {float(bad[0]):g}")
    return pair, labeller, labels


def to_frame(pair: Any, labeller: Any, labels: Any) -> pd.DataFrame:
    """crowd-kit's frame of our labels: ``task`` (the pair), ``worker`` (the labeller), ``label``.

    Args:
        pair: ``(R,)`` pair ids (ints or strings), one per label.
        labeller: ``(R,)`` labeller ids (strings).
        labels: float ``(R,)``: 0, 1, 0.5 or NaN (skipped: left out of the frame).
    """
    require("crowd", None, "aggregating a crowd's labels")
    import pandas as pd

    pair, labeller, labels = _checked(pair, labeller, labels)
    keep = ~np.isnan(labels)
    return pd.DataFrame({"task": pair[keep], "worker": labeller[keep], "label": labels[keep].astype(float)})


def first_rows(pair: Any, wanted: Any) -> np.ndarray:
    """int64 ``(len(wanted),)``: for each pair id of ``wanted``, the index of its first row in ``pair``.

    Where an aggregated label goes back into per-row data (its query id, its segments): the pair's first row.

    Example:
        >>> first_rows([7, 3, 7, 3, 9], [3, 9, 7]).tolist()
        [1, 4, 0]
    """
    first: dict[Any, int] = {}
    for row, p in enumerate(np.asarray(pair).tolist()):
        first.setdefault(p, row)
    return np.array([first[p] for p in np.asarray(wanted).tolist()], dtype=np.int64)


def from_frame(result: pd.Series, order: np.ndarray, votes: np.ndarray) -> Aggregated:
    """Our :class:`Aggregated` of a crowd-kit answer (a ``task``-indexed Series of labels), in ``order``."""
    labels = np.array([float(result.loc[task]) for task in order.tolist()], dtype=np.float32)
    return Aggregated(order, labels, votes.astype(np.int64))


def aggregate(pair: Any, labeller: Any, labels: Any, method: str = "majority", **options: Any) -> Aggregated:
    """One label per pair from several labellers' labels, by a crowd-kit aggregator.

    A majority vote's tie (e.g. one label 0 and one 1) is 0.5, equal, rather than crowd-kit's first
    class; the other aggregators' answers are crowd-kit's own.

    Args:
        pair: ``(R,)`` pair ids, one per label.
        labeller: ``(R,)`` labeller ids.
        labels: float ``(R,)``: 0, 1, 0.5 or NaN (skipped).
        method: A key of :data:`AGGREGATORS`.
        options: Passed to the crowd-kit class (e.g. ``n_iter=100`` for Dawid-Skene).

    Returns:
        The pairs with at least one answered label, in the order first seen, and their labels.

    Raises:
        ValueError: An unknown method, or arrays of different lengths or with other label values.
        pbrl_envs.MissingExtra: crowd-kit is not installed.
    """
    if method not in AGGREGATORS:
        raise ValueError(f"unknown aggregator {method!r}; allowed: {', '.join(AGGREGATORS)}")
    frame = to_frame(pair, labeller, labels)
    from crowdkit import aggregation

    seen, first = np.unique(frame["task"].to_numpy(), return_index=True)
    order = seen[np.argsort(first, kind="stable")]
    votes = frame.groupby("task").size().reindex(order).to_numpy()
    if not len(order):
        return Aggregated(order, np.zeros(0, np.float32), np.zeros(0, np.int64))
    if method in _ITERATIVE and "n_iter" not in options:
        options["n_iter"] = 100
    model = getattr(aggregation, AGGREGATORS[method])(**options)
    if method == "majority":
        proba = model.fit_predict_proba(frame).reindex(index=order)
        tie = (proba.to_numpy() == proba.to_numpy().max(axis=1, keepdims=True)).sum(axis=1) > 1
        found = model.labels_.reindex(order).astype(float).where(~tie, 0.5)
        return from_frame(found, order, votes)
    return from_frame(model.fit_predict(frame), order, votes)
