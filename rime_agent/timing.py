"""Wall-clock accounting of where a run's time goes (k-NN, reward training, relabelling, ...)."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager


class Timers:
    """Accumulated seconds per named section; a section inside another also counts as ``inner@outer``.

    Example:
        >>> timers = Timers()
        >>> with timers("sac_update"):
        ...     with timers("label"):
        ...         pass
        >>> sorted(timers.totals)
        ['label', 'label@sac_update', 'sac_update']
        >>> with timers("relabel") as seconds:
        ...     pass
        >>> seconds() == timers.totals["relabel"] > 0
        True
    """

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self._open: list[str] = []

    @contextmanager
    def __call__(self, name: str) -> Iterator[Callable[[], float]]:
        """Time the ``with`` block under ``name`` (and ``name@outer`` inside an open section).

        ``as`` gives a function that returns the block's own seconds once it has ended (0.0 before).
        """
        outer = self._open[-1] if self._open else None
        self._open.append(name)
        start, elapsed = time.perf_counter(), [0.0]
        try:
            yield lambda: elapsed[0]
        finally:
            elapsed[0] = seconds = time.perf_counter() - start
            self._open.pop()
            self.totals[name] += seconds
            if outer is not None:
                self.totals[f"{name}@{outer}"] += seconds

    def state_dict(self) -> dict[str, float]:
        """The totals."""
        return dict(self.totals)

    def load_state_dict(self, state: dict[str, float]) -> None:
        """Restore :meth:`state_dict`."""
        self.totals = defaultdict(float, state)


def time_parts(totals: dict[str, float]) -> dict[str, float]:
    """Seconds per part of a run, each counted once (SAC updates without the k-NN and labelling inside).

    Labelling inside a relabel or an MRN step counts there; only that inside SAC's sampling is
    ``label_new_transitions``.
    """
    label_new = totals.get("label@sac_update", 0.0)
    return {
        "knn": totals.get("knn", 0.0),
        "warm_start": totals.get("warm_start", 0.0),
        "reward_training": totals.get("reward_training", 0.0),
        "mrn_bilevel": totals.get("mrn", 0.0),
        "relabel_sessions": totals.get("relabel", 0.0),
        "label_new_transitions": label_new,
        "queries": totals.get("queries", 0.0),
        "env_steps": totals.get("env", 0.0),
        "sac_updates": totals.get("sac_update", 0.0) - totals.get("knn@sac_update", 0.0) - label_new,
    }
