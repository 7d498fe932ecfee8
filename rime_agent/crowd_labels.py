"""Where a session's labels enter the preference data: one row a label, or one a pair after aggregation.

A crowd teacher asked with redundancy ``k >= 2`` (:mod:`pbrl_envs.teachers.crowd`) answers each asked pair
with ``k`` rows (``Feedback.pair`` says which pair, ``Feedback.labellers`` who). With
``crowd.aggregate = "none"`` each row is a training pair of its own; with ``"majority"`` or
``"dawid-skene"`` crowd-kit's aggregator (:func:`pbrl_envs.teachers.aggregate.aggregate`, the ``[crowd]``
extra) turns the session's rows into one label per pair first. Dawid-Skene is fit on the session's labels
alone, so a resumed run repeats it exactly. A single teacher's feedback (one row a pair) passes through
unchanged whatever the setting.

Example:
    >>> import numpy as np
    >>> from pbrl_envs import Feedback
    >>> feedback = Feedback(labels=np.array([1, 1, 0], np.float32), starts0=np.zeros(3, np.int64),
    ...                     starts1=np.full(3, 50), query_ids=np.arange(3),
    ...                     labellers=np.array(["0:oracle", "1:mistake0.1", "2:mistake1"]),
    ...                     pair=np.zeros(3, np.int64))
    >>> segments = tuple(np.zeros((1, 2, 3), np.float32) for _ in range(4))
    >>> rows = session_rows(feedback, segments, "majority")
    >>> rows[4].tolist(), rows[5].tolist(), rows[0].shape
    ([1.0], [0], (1, 2, 3))
    >>> session_rows(feedback, segments, "none")[4].tolist()
    [1.0, 1.0, 0.0]
"""

from __future__ import annotations

from typing import Any

import numpy as np


def session_rows(feedback: Any, segments: tuple[np.ndarray, ...], aggregate: str) -> tuple[np.ndarray, ...]:
    """The arguments of :meth:`PreferenceDataset.add` for a session's feedback.

    Args:
        feedback: The :class:`pbrl_envs.Feedback` of the session's query (``R`` rows).
        segments: ``(obs0, act0, obs1, act1)`` of the ``P`` pairs asked, each ``(P, L, dim)``.
        aggregate: ``none``, ``majority`` or ``dawid-skene`` (:class:`rime_agent.config.CrowdLabelsConfig`).

    Returns:
        ``(obs0, act0, obs1, act1, labels, query_ids, starts0, starts1)``: one row per label, or with an
        aggregator and several labels of a pair, one row per pair (its first label's query id).
    """
    pair = np.asarray(feedback.pair)
    rows = np.arange(len(pair))
    labels = feedback.labels
    if aggregate != "none" and len(np.unique(pair)) < len(pair):
        from pbrl_envs import aggregate_labels, first_rows

        found = aggregate_labels(pair, feedback.labellers, labels, aggregate)
        rows = first_rows(pair, found.pair)
        labels = found.labels
    picked = pair[rows]
    return (
        *(np.asarray(s)[picked] for s in segments),
        np.asarray(labels, dtype=np.float32),
        feedback.query_ids[rows],
        feedback.starts0[rows],
        feedback.starts1[rows],
    )
