"""A preference dataset's labels with their labellers, for aggregation: human and simulated crowds alike.

A simulated crowd's export has one row per member label (``labeller`` ``"0:mistake0.05"``...), a
labelling directory's export one row per person's answer (``labeller`` ``"alice"``); both are the one
format (:mod:`pbrl_envs.datasets.schema`). :func:`labeller_rows` names each row's pair by its run and
its two segments' step ids, whichever order they were shown in (a label of the swapped order is turned
round), and :func:`aggregate_dataset` gives one label per pair with a crowd-kit aggregator
(:func:`pbrl_envs.teachers.aggregate.aggregate`, the ``[crowd]`` extra).

Example:
    >>> import numpy as np
    >>> data = {"run": np.array(["r"] * 4), "start0": np.array([0, 0, 50, 9]),
    ...         "start1": np.array([50, 50, 0, 3]), "labels": np.array([1, 1, 1, 0], np.float32),
    ...         "labeller": np.array(["a", "b", "c", "a"])}
    >>> rows = labeller_rows(data)  # c saw pair 0 swapped: its 1 prefers the segment at step 0
    >>> rows.pair.tolist(), rows.labels.tolist()
    ([0, 0, 0, 1], [1.0, 1.0, 0.0, 0.0])
    >>> aggregate_dataset(data, "majority")["labels"].tolist()
    [1.0, 0.0]
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pbrl_envs.teachers.aggregate import aggregate


@dataclass(frozen=True)
class LabellerRows:
    """A dataset's ``R`` rows as labels of pairs, oriented alike.

    Attributes:
        pair: int64 ``(R,)``: the row's pair, numbered in order of first appearance.
        labeller: str ``(R,)``: who gave the label.
        labels: float32 ``(R,)``: the label for the pair in its first row's order (0, 1, 0.5, NaN).
        first: int64 ``(P,)``: each pair's first row.
    """

    pair: np.ndarray
    labeller: np.ndarray
    labels: np.ndarray
    first: np.ndarray


def labeller_rows(data: Mapping[str, Any]) -> LabellerRows:
    """The rows of a loaded preference dataset (:func:`pbrl_envs.datasets.load_dataset`) as labelled pairs."""
    start0, start1 = np.asarray(data["start0"]), np.asarray(data["start1"])
    keys = [(run, min(a, b), max(a, b)) for run, a, b in
            zip(np.asarray(data["run"]).tolist(), start0.tolist(), start1.tolist(), strict=True)]  # fmt: skip
    numbers: dict[tuple, int] = {}
    pair = np.array([numbers.setdefault(key, len(numbers)) for key in keys], dtype=np.int64)
    first = np.array(sorted({p: i for i, p in reversed(list(enumerate(pair.tolist())))}.values()), np.int64)
    labels = np.asarray(data["labels"], dtype=np.float32)
    turned = start0 != start0[first][pair]  # asked the other way round from the pair's first row
    oriented = np.where(turned & ~np.isnan(labels), 1.0 - labels, labels).astype(np.float32)
    return LabellerRows(pair, np.asarray(data["labeller"]).astype(str), oriented, first)


def aggregate_dataset(data: Mapping[str, Any], method: str = "majority") -> dict[str, np.ndarray]:
    """One row per pair (its first row's keys), with the pair's labels aggregated by ``method``.

    Every ``(N,)`` key of ``data`` is kept at each pair's first row; ``labels`` is the aggregate,
    ``labeller`` becomes ``"{method}"``, and ``votes`` (int64) counts the answered labels. Pairs with no
    answered label are left out.

    Raises:
        ValueError: An unknown method (:data:`pbrl_envs.teachers.aggregate.AGGREGATORS`).
        pbrl_envs.MissingExtra: crowd-kit is not installed.
    """
    rows = labeller_rows(data)
    found = aggregate(rows.pair, rows.labeller, rows.labels, method)
    at = rows.first[found.pair]
    n = len(rows.pair)
    out = {key: np.asarray(value)[at] for key, value in data.items() if np.ndim(value) and len(value) == n}
    out.update(labels=found.labels, labeller=np.full(len(at), method), votes=found.votes)
    return out
