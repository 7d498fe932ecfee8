"""The collected human preferences as one ``.npz`` file in the format every teacher shares.

The format (``pbrl_envs.preferences/2``, every key with its dtype and shape) is
:mod:`pbrl_envs.datasets.schema`'s; offline PbRL code loads it with ``np.load`` alone, or with
:func:`load_dataset`, which checks every key. A labelling store knows people's answers, not the runs'
feedback logs, so ``env_step`` and ``query_id`` are -1 here, ``teacher`` is ``"human"``, and there is no
evaluation-only truth (export a ``teacher="human"`` run's directory with ``pbrl-envs export`` for that).
Pairs appear run by run, in the order each run asked them; the clips of pair ``ID`` are ``ID-0.webm`` and
``ID-1.webm`` in the store's ``clips/`` (``.webp`` in directories made before WebM clips).

Example:
    >>> import tempfile, os
    >>> from pbrl_envs.human.store import LabelStore
    >>> directory = tempfile.mkdtemp()
    >>> path = write_dataset(LabelStore(directory), os.path.join(directory, "prefs.npz"))
    >>> data = load_dataset(path)
    >>> len(data["labels"]), str(data["format"])
    (0, 'pbrl_envs.preferences/2')
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pbrl_envs.datasets import schema
from pbrl_envs.datasets.schema import FORMAT, load_dataset
from pbrl_envs.human.store import LabelStore

__all__ = ["FORMAT", "load_dataset", "write_dataset"]


def write_dataset(
    store: LabelStore, path: str | Path, *, run: str | None = None, include_unlabelled: bool = False
) -> Path:
    """Write the store's preferences (of one run, or all) to ``path`` atomically; returns the path.

    Raises:
        ValueError: ``run`` is not in the store, or the runs exported together have segments of different
            shapes (runs of different envs: export them one at a time).
    """
    if run is not None and run not in {r["run"] for r in store.runs()}:
        known = [r["run"] for r in store.runs()]
        raise ValueError(f"run {run!r} is not in {store.directory}; its runs are {known}")
    arrays = store.export(run, include_unlabelled=include_unlabelled)
    n = len(arrays["labels"])
    arrays.update(
        teacher=np.full(n, "human"), env_step=np.full(n, -1, np.int64), query_id=np.full(n, -1, np.int64)
    )
    return schema.write_dataset(path, arrays)
