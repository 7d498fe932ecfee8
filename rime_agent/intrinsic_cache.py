"""The k-NN distances of every row of an append-only buffer, kept up to date as rows are appended.

The official warm start draws 5 fresh replay batches per pre-training step and needs each row's distance
to its k-th nearest stored state (:func:`rime_agent.intrinsic.knn_distance`). Computed per batch, that
is a ``(batch, N)`` distance matrix and its top-(k+1) five times a step, against a buffer that has only
grown by one row since the step before. :class:`BufferKNN` keeps, for every stored row, its k+1
smallest distances to the rows stored (itself included, at 0): an appended row gets its own list from
one pass over the buffer, and each older row's list takes in its distance to the new row when it is
among its k+1 smallest. A batch's k-th neighbour distances are then a lookup.

Each distance is :func:`rime_agent.intrinsic.pair_distances`'s, a function of its two rows alone, so the
lists do not depend on how the rows arrived (one at a time, or all at once after a resume: a resumed run
looks up the same floats). :func:`knn_distance` takes them from a matrix product
(``|x|^2 + |y|^2 - 2 x.y``): the same values up to float rounding (about 1e-7 relative).

Example:
    >>> import torch
    >>> from rime_agent.intrinsic import knn_distance
    >>> from rime_agent.intrinsic_cache import BufferKNN
    >>> states = torch.tensor([[0.0], [1.0], [3.0], [7.0], [15.0]])
    >>> cache = BufferKNN(k=1)
    >>> cache.sync(states[:3]); cache.distances(torch.tensor([0, 2])).tolist()
    [1.0, 2.0]
    >>> cache.sync(states); cache.distances(torch.arange(5)).tolist()  # two rows appended
    [1.0, 1.0, 2.0, 4.0, 8.0]
    >>> knn_distance(states, states, k=1).tolist()
    [1.0, 1.0, 2.0, 4.0, 8.0]
"""

from __future__ import annotations

import torch

from rime_agent.intrinsic import pair_distances, smallest_distances

_BLOCK_ELEMENTS = 1 << 24
"""Distances per block when older rows take in the new rows' distances (64 MiB of float32)."""


class BufferKNN:
    """Every stored row's k+1 smallest distances to the stored rows, for rows that are only appended.

    :meth:`sync` brings the lists up to the buffer's rows; rows must only ever be appended between two
    calls. A buffer that is shorter than at the last call, or whose last synced row has changed (a
    restored checkpoint, a wrapped buffer), is started over from its rows.

    Args:
        k: The k of the k-NN distance.
        chunk: Buffer rows per distance block (as :func:`rime_agent.intrinsic.knn_distance`).
    """

    def __init__(self, k: int, chunk: int = 16384) -> None:
        self.k, self.chunk = k, chunk
        self.best = torch.empty(0, k + 1)
        """float ``(count, k + 1)``: row i's k+1 smallest distances to rows ``< count``, ascending."""
        self.count = 0
        """Rows synced."""
        self._last: torch.Tensor | None = None

    def reset(self) -> None:
        """Forget every row."""
        self.best, self.count, self._last = torch.empty(0, self.k + 1), 0, None

    def sync(self, states: torch.Tensor) -> None:
        """Take in ``states[count:]``, the rows appended since the last call (``states``: ``(N, d)``).

        Raises:
            ValueError: With ``N <= k`` (as :func:`rime_agent.intrinsic.knn_distance`).
        """
        n = states.shape[0]
        if n <= self.k:
            raise ValueError(f"need more than k={self.k} states for the k-NN distance, got {n}")
        last = self._last
        stale = last is not None and (n < self.count or not torch.equal(states[self.count - 1], last))
        if stale or self.best.device != states.device:
            self.reset()
            self.best = self.best.to(states.device)
        if n == self.count:
            return
        old, new = self.count, states[self.count :]
        width = self.k + 1
        if old:  # older rows: merge their distances to the new rows, where one is among the k+1 smallest
            rows_per_block = max(1, _BLOCK_ELEMENTS // len(new))
            for low in range(0, old, rows_per_block):
                best = self.best[low : low + rows_per_block]
                for start in range(0, len(new), self.chunk):
                    block = pair_distances(states[low : low + len(best)], new[start : start + self.chunk])
                    closer = (block.min(dim=1).values < best[:, -1]).nonzero().squeeze(1)
                    if len(closer):
                        merged = torch.cat([best[closer], block[closer]], dim=1)
                        best[closer] = merged.topk(width, dim=1, largest=False).values
        queries = max(1, _BLOCK_ELEMENTS // min(n, self.chunk))
        lists = [
            smallest_distances(new[i : i + queries], states, width, self.chunk, exact=True)
            for i in range(0, len(new), queries)
        ]
        self.best = torch.cat([self.best, *lists])
        self.count, self._last = n, states[n - 1].clone()

    def distances(self, rows: torch.Tensor) -> torch.Tensor:
        """The k-th neighbour distances ``(B,)`` of synced rows ``rows`` (int ``(B,)``), self skipped."""
        return self.best[rows, self.k]
