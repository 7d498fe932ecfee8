"""The store's side of an export: its pairs and answers read back as arrays, run by run.

:func:`export_rows` selects the pairs (of one run or all, answered or all) in the order each run asked
them; :func:`dataset` turns those rows into the arrays that :func:`pbrl_envs.human.export.write_dataset`
completes and writes (segments stacked, labels NaN where skipped or unanswered), refusing runs whose
segments have different shapes.

Example:
    >>> arrays = dataset([])
    >>> arrays["observations0"].shape, arrays["labels"].dtype
    ((0, 0, 0), dtype('float32'))
"""

from __future__ import annotations

import sqlite3
from typing import Any

import numpy as np

from pbrl_envs.human.store_records import blob_segment

_EXPORT_COLUMNS = (
    "p.run, r.env_id, r.info, p.session, p.start0, p.start1, p.segment0, p.segment1, "
    "p.labelled, p.label, p.labeller, p.labelled_at, p.pair_id"
)
"""The columns :func:`dataset` reads, in the order of its row indices."""


def export_rows(db: sqlite3.Connection, run: str | None, include_unlabelled: bool) -> list[tuple[Any, ...]]:
    """The rows of the pairs to export (only ``run``'s unless ``None``; answered only, unless asked)."""
    query = f"SELECT {_EXPORT_COLUMNS} FROM pairs p JOIN runs r ON r.run = p.run"
    conditions, arguments = [], []
    if run is not None:
        conditions.append("p.run = ?")
        arguments.append(run)
    if not include_unlabelled:
        conditions.append("p.labelled = 1")
    if conditions:
        query += " WHERE " + " AND ".join(conditions)
    return db.execute(query + " ORDER BY r.number, p.position", arguments).fetchall()


def dataset(rows: list[tuple[Any, ...]]) -> dict[str, np.ndarray]:
    """The arrays of :func:`export_rows`' rows.

    Raises:
        ValueError: The rows hold segments of different shapes (runs of different envs).
    """
    segments0 = [blob_segment(row[6]) for row in rows]
    segments1 = [blob_segment(row[7]) for row in rows]
    runs_by_shape: dict[tuple, set[str]] = {}
    for row, *pair in zip(rows, segments0, segments1, strict=True):
        for segment in pair:
            shape = (segment["observations"].shape, segment["actions"].shape)
            runs_by_shape.setdefault(shape, set()).add(row[0])
    if len(runs_by_shape) > 1:
        listed = "; ".join(
            f"obs {obs}, actions {act}: {', '.join(sorted(names))}"
            for (obs, act), names in runs_by_shape.items()
        )
        raise ValueError(
            f"these runs hold segments of different shapes ({listed}): export one run at a time (--run RUN)"
        )

    def stack(segments: list[dict[str, np.ndarray]], key: str) -> np.ndarray:
        return np.stack([s[key] for s in segments]) if segments else np.zeros((0, 0, 0), np.float32)

    return {
        "observations0": stack(segments0, "observations"),
        "actions0": stack(segments0, "actions"),
        "observations1": stack(segments1, "observations"),
        "actions1": stack(segments1, "actions"),
        "labels": np.array([np.nan if r[9] is None else r[9] for r in rows], dtype=np.float32),
        "labelled": np.array([bool(r[8]) for r in rows], dtype=bool),
        "labeller": np.array([r[10] or "" for r in rows], dtype=str),
        "labelled_at": np.array([np.nan if r[11] is None else r[11] for r in rows], dtype=np.float64),
        "run": np.array([r[0] for r in rows], dtype=str),
        "env_id": np.array([r[1] for r in rows], dtype=str),
        "run_info": np.array([r[2] for r in rows], dtype=str),
        "session": np.array([r[3] for r in rows], dtype=np.int64),
        "start0": np.array([r[4] for r in rows], dtype=np.int64),
        "start1": np.array([r[5] for r in rows], dtype=np.int64),
        "pair_id": np.array([r[12] for r in rows], dtype=str),
    }
