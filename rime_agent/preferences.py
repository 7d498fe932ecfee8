"""The labelled preference pairs collected so far (skipped queries are never stored)."""

from __future__ import annotations

import numpy as np

_FIELDS = ("obs0", "act0", "obs1", "act1", "labels", "query_ids", "starts0", "starts1")


class PreferenceDataset:
    """Segment pairs with their (noisy) labels, grown in place by doubling.

    Args:
        segment_length: H, steps per segment.
        obs_dim: Observation size.
        act_dim: Action size.

    Example:
        >>> import numpy as np
        >>> data = PreferenceDataset(segment_length=2, obs_dim=3, act_dim=1)
        >>> seg = np.zeros((2, 2, 3), np.float32), np.zeros((2, 2, 1), np.float32)
        >>> data.add(*seg, *seg, labels=np.array([1.0, np.nan]), query_ids=np.array([0, 1]),
        ...          starts0=np.array([0, 5]), starts1=np.array([9, 12]))
        1
        >>> len(data), data.labels.tolist()
        (1, [1.0])
    """

    def __init__(self, segment_length: int, obs_dim: int, act_dim: int) -> None:
        self.shapes = {
            "obs0": (segment_length, obs_dim),
            "act0": (segment_length, act_dim),
            "obs1": (segment_length, obs_dim),
            "act1": (segment_length, act_dim),
        }
        self._size = 0
        self._data = self._allocate(0)

    def _allocate(self, capacity: int) -> dict[str, np.ndarray]:
        data = {name: np.zeros((capacity, *shape), np.float32) for name, shape in self.shapes.items()}
        data["labels"] = np.zeros(capacity, np.float32)
        for name in ("query_ids", "starts0", "starts1"):
            data[name] = np.zeros(capacity, np.int64)
        return data

    def __len__(self) -> int:
        return self._size

    def column(self, name: str) -> np.ndarray:
        """The stored rows of one field (a view): ``obs0``, ``act0``, ``obs1``, ``act1``, ``labels``, ..."""
        return self._data[name][: self._size]

    @property
    def labels(self) -> np.ndarray:
        """float32 ``(N,)``: 0 first segment preferred, 1 second, 0.5 equal."""
        return self.column("labels")

    @property
    def query_ids(self) -> np.ndarray:
        """int64 ``(N,)``: each pair's row in the env's feedback log."""
        return self.column("query_ids")

    @property
    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(obs0, act0, obs1, act1)``, each ``(N, H, dim)`` float32."""
        return tuple(self.column(name) for name in ("obs0", "act0", "obs1", "act1"))  # type: ignore[return-value]

    def add(
        self,
        obs0: np.ndarray,
        act0: np.ndarray,
        obs1: np.ndarray,
        act1: np.ndarray,
        labels: np.ndarray,
        query_ids: np.ndarray,
        starts0: np.ndarray,
        starts1: np.ndarray,
    ) -> int:
        """Append the pairs whose label is not NaN; returns how many were added."""
        keep = ~np.isnan(labels)
        new = {
            "obs0": obs0, "act0": act0, "obs1": obs1, "act1": act1, "labels": labels,
            "query_ids": query_ids, "starts0": starts0, "starts1": starts1,
        }  # fmt: skip
        n = int(keep.sum())
        if self._size + n > len(self._data["labels"]):
            grown = self._allocate(max(2 * len(self._data["labels"]), self._size + n, 64))
            for name, array in self._data.items():
                grown[name][: self._size] = array[: self._size]
            self._data = grown
        for name, array in new.items():
            self._data[name][self._size : self._size + n] = np.asarray(array)[keep]
        self._size += n
        return n

    def state_dict(self) -> dict[str, np.ndarray]:
        """Every stored array."""
        return {name: self.column(name).copy() for name in _FIELDS}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Replace the contents by :meth:`state_dict`."""
        self._size = 0
        self._data = self._allocate(0)
        self.add(*(np.asarray(state[name]) for name in _FIELDS))
