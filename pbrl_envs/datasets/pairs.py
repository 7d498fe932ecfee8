"""A run's queries as the arrays of the preference format (:mod:`pbrl_envs.datasets.schema`)."""

from __future__ import annotations

import json
import warnings

import numpy as np

from pbrl_envs.datasets.runs import RunData


def pair_arrays(run: RunData, *, include_truth: bool = False) -> dict[str, np.ndarray]:
    """Every query of ``run`` whose segments are still at hand, in the order asked.

    A pair's segments come from the history, or else from the agent's stored copies. A query whose
    segments are neither (evicted from the history, and skipped, so the agent kept nothing) is left out,
    with a warning that counts them.

    Args:
        run: The run.
        include_truth: Add the evaluation-only keys ``eval_rational_labels`` and ``eval_corrupted``.
    """
    log = run.log
    rows, segments = [], []
    for query in range(len(log)):
        start0, start1 = int(log.starts0[query]), int(log.starts1[query])
        if run.held(start0) and run.held(start1):
            segments.append((*run.segment(start0), *run.segment(start1)))
        elif query in run.stored:
            segments.append(run.stored[query])
        else:
            continue
        rows.append(query)
    dropped = len(log) - len(rows)
    if dropped:
        warnings.warn(
            f"{dropped} of {len(log)} queries of run {run.run!r} are left out: their segments are no longer "
            f"held (the history keeps {run.history.capacity} steps) and the agent kept no copy",
            stacklevel=2,
        )
    queries = np.array(rows, dtype=np.int64)
    n, h = len(queries), run.segment_length
    # A session is the queries asked at one env step, numbered from 1 over the whole log.
    session = np.unique(log.env_step, return_inverse=True)[1].astype(np.int64) + 1
    stacked = [
        np.array([s[i] for s in segments], dtype=np.float32).reshape(n, h, dim)
        for i, dim in enumerate((run.obs_dim, run.act_dim, run.obs_dim, run.act_dim))
    ]
    human = run.teacher == "human"
    # Who answered: the log's labeller ids (a crowd's members), or a human run's labeller.
    labeller = np.where(log.labeller[queries] != "", log.labeller[queries], run.labeller if human else "")
    arrays = {
        "observations0": stacked[0], "actions0": stacked[1],
        "observations1": stacked[2], "actions1": stacked[3],
        "labels": log.labels[queries].astype(np.float32), "labelled": np.ones(n, dtype=bool),
        "start0": log.starts0[queries].astype(np.int64), "start1": log.starts1[queries].astype(np.int64),
        "session": session[queries], "env_step": log.env_step[queries].astype(np.int64), "query_id": queries,
        "run": np.full(n, run.run), "env_id": np.full(n, run.env_id), "teacher": np.full(n, run.teacher),
        "labeller": labeller.astype(str), "labelled_at": np.full(n, np.nan),
        "run_info": np.full(n, json.dumps(run.info, sort_keys=True)), "pair_id": np.full(n, ""),
    }  # fmt: skip
    if include_truth:
        arrays["eval_rational_labels"] = log.rational[queries].astype(np.float32)
        arrays["eval_corrupted"] = log.corrupted[queries].astype(bool)
    return arrays
