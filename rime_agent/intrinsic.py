"""The k-NN state-entropy reward of unsupervised pre-training, and the warm-start normalisation.

Example:
    >>> import torch
    >>> from rime_agent.intrinsic import RunningMeanStd, knn_distance
    >>> states = torch.tensor([[0.0], [1.0], [3.0], [7.0]])
    >>> knn_distance(states[:2], states, k=1).tolist()  # the nearest *other* state
    [1.0, 1.0]
    >>> stats = RunningMeanStd()
    >>> stats.update(torch.tensor([1.0, 2.0])); stats.update(torch.tensor([3.0, 4.0, 5.0]))
    >>> round(stats.mean, 6), round(stats.var, 6)
    (3.0, 2.0)
"""

from __future__ import annotations

import math
from typing import Any

import torch


def knn_distance(queries: torch.Tensor, states: torch.Tensor, k: int, chunk: int = 16384) -> torch.Tensor:
    """Euclidean distance from each query to its k-th nearest state, skipping the query itself.

    The queries are rows of ``states`` (a batch drawn from the replay buffer), so the nearest "neighbour"
    at distance 0 is the query itself and the k-th neighbour is the (k+1)-th smallest distance. ``states``
    is processed in blocks of ``chunk`` rows, keeping a running top-(k+1), so memory is
    ``B * (chunk + k + 1)`` floats whatever the buffer size.

    Args:
        queries: float ``(B, obs_dim)``.
        states: float ``(N, obs_dim)``, ``N > k``.
        k: Which neighbour.
        chunk: Rows of ``states`` per block.

    Returns:
        float ``(B,)``: the distances.
    """
    if states.shape[0] <= k:
        raise ValueError(f"need more than k={k} states for the k-NN distance, got {states.shape[0]}")
    return smallest_distances(queries, states, k + 1, chunk)[:, k]


def smallest_distances(
    queries: torch.Tensor, states: torch.Tensor, width: int, chunk: int, exact: bool = False
) -> torch.Tensor:
    """The ``width`` smallest distances ``(B, width)``, ascending, from each query to ``states``.

    ``states`` is taken ``chunk`` rows at a time, keeping a running top-``width``. The distances are
    ``torch.cdist``'s, by a matrix product (``|x|^2 + |y|^2 - 2 x.y``), or with ``exact`` each one from
    its two rows alone (:func:`pair_distances`).
    """
    best: torch.Tensor | None = None
    for start in range(0, states.shape[0], chunk):
        block = (
            pair_distances(queries, states[start : start + chunk])
            if exact
            else torch.cdist(queries, states[start : start + chunk])
        )
        if best is not None:
            block = torch.cat([best, block], dim=1)
        best = block.topk(min(width, block.shape[1]), dim=1, largest=False).values
    assert best is not None
    return best


def pair_distances(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Euclidean distances ``(A, B)`` of rows ``(A, d)`` and ``(B, d)``, ``sqrt(sum((x - y)^2))`` each.

    Without the matrix product that ``torch.cdist`` uses for more than 25 rows, each distance is a
    function of its two rows alone, whatever the shapes around them: ``d(x, y)`` is the same float in any
    call, and equals ``d(y, x)``.
    """
    return torch.cdist(a, b, compute_mode="donot_use_mm_for_euclid_dist")


class RunningMeanStd:
    """The exact mean and variance of every value seen so far, merged batch by batch (Chan et al.).

    The official RIME/BPref ``TorchRunningMeanStd`` adds ``delta + n/N`` to the mean where the merge is
    ``delta * n/N``; this is the correct update, so ``mean``/``var`` equal those of all values at once.
    """

    def __init__(self) -> None:
        self.mean = 0.0
        self.var = 1.0
        self.count = 0

    @property
    def std(self) -> float:
        """The (population) standard deviation."""
        return math.sqrt(self.var)

    def update(self, values: torch.Tensor) -> None:
        """Merge a batch of values (any shape)."""
        values = values.detach().reshape(-1).double()
        n = values.numel()
        if n == 0:
            return
        batch_mean = values.mean().item()
        batch_var = values.var(unbiased=False).item()
        if self.count == 0:
            self.mean, self.var, self.count = batch_mean, batch_var, n
            return
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * n / total
        m2 = self.var * self.count + batch_var * n + delta * delta * self.count * n / total
        self.var = m2 / total
        self.count = total

    def state_dict(self) -> dict[str, Any]:
        """Mean, variance and count."""
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.mean, self.var, self.count = float(state["mean"]), float(state["var"]), int(state["count"])


def normalise(values: torch.Tensor, stats: RunningMeanStd, delta: float = 1e-8) -> torch.Tensor:
    """The paper's warm-start normalisation ``clip((r - mean) / (3 std), -1 + delta, 1 - delta)``.

    Args:
        values: float ``(B,)`` intrinsic rewards.
        stats: Their running statistics.
        delta: Meant to keep the target strictly inside tanh's range. With the paper's 1e-8 it does
            not in float32, where ``1 - 1e-8`` rounds to 1 (the official code clips to [-1, 1] the same
            way); a delta of 6e-8 or more does.

    Returns:
        float ``(B,)`` in ``[-1 + delta, 1 - delta]`` (as rounded to the dtype): the reward SAC sees during
        pre-training and the warm-start target.
    """
    scaled = (values - stats.mean) / (3.0 * max(stats.std, 1e-8))
    return scaled.clamp(-1.0 + delta, 1.0 - delta)


def official_target(values: torch.Tensor, stats: RunningMeanStd, low: float, high: float) -> torch.Tensor:
    """train_RIME.py's warm-start target ``((x - mean) / std) / scale``, not clipped.

    ``scale = max(|(low - mean) / std|, |(high - mean) / std|)``, with ``low``/``high`` the smallest and
    largest value seen in SAC's batches: values inside that range land in [-1, 1]. An amplitude about 2.5
    times smaller than :func:`normalise`'s on Button-press (std 0.13 against 0.33).

    Example:
        >>> import torch
        >>> stats = RunningMeanStd(); stats.update(torch.tensor([1.0, 3.0]))  # mean 2, std 1
        >>> official_target(torch.tensor([1.0, 2.0, 6.0]), stats, low=1.0, high=6.0).tolist()
        [-0.25, 0.0, 1.0]
    """
    std = max(stats.std, 1e-8)
    scale = max(abs(low - stats.mean), abs(high - stats.mean)) / std
    return (values - stats.mean) / std / max(scale, 1e-8)


class StateEntropyReward:
    """The pre-training reward of a replay batch: normalised k-NN entropy against the whole buffer.

    The running mean and std (and smallest and largest value) are those of SAC's batches, the
    statistics the official warm-start target is normalised by (:meth:`target`).

    Args:
        k: The k of the k-NN estimate.
        chunk: Buffer rows per distance block.
        log_distance: Use ``log(distance)`` (the paper's equation); else the raw distance (official).
        delta: The clip margin of :func:`normalise`.
    """

    def __init__(
        self, k: int = 5, chunk: int = 16384, log_distance: bool = True, delta: float = 1e-8
    ) -> None:
        self.k = k
        self.chunk = chunk
        self.log_distance = log_distance
        self.delta = delta
        self.stats = RunningMeanStd()
        self.low, self.high = math.inf, -math.inf

    def entropy(self, observations: torch.Tensor, all_observations: torch.Tensor) -> torch.Tensor:
        """The k-NN entropy estimate ``(B,)`` of a batch ``(B, obs_dim)`` (no statistics updated)."""
        return self.of_distance(knn_distance(observations, all_observations, self.k, self.chunk))

    def of_distance(self, distance: torch.Tensor) -> torch.Tensor:
        """The entropy estimate of k-th neighbour distances ``distance``: their log, or themselves."""
        return torch.log(distance.clamp_min(1e-6)) if self.log_distance else distance

    def __call__(self, observations: torch.Tensor, all_observations: torch.Tensor) -> torch.Tensor:
        """Normalised rewards ``(B,)`` of a batch ``(B, obs_dim)``; updates the running statistics."""
        raw = self.entropy(observations, all_observations)
        self.stats.update(raw)
        self.low, self.high = min(self.low, float(raw.min())), max(self.high, float(raw.max()))
        return normalise(raw, self.stats, self.delta)

    def target(self, observations: torch.Tensor, all_observations: torch.Tensor) -> torch.Tensor:
        """The official warm-start target ``(B,)`` of a fresh batch (:func:`official_target`).

        Its own k-NN, normalised by the statistics of SAC's batches, which it leaves as they are.
        """
        return self.target_of_distance(knn_distance(observations, all_observations, self.k, self.chunk))

    def target_of_distance(self, distance: torch.Tensor) -> torch.Tensor:
        """:meth:`target` of a fresh batch whose k-th neighbour distances are ``distance`` ``(B,)``."""
        return official_target(self.of_distance(distance), self.stats, self.low, self.high)

    def state_dict(self) -> dict[str, Any]:
        """The running statistics and the range seen."""
        return {**self.stats.state_dict(), "low": self.low, "high": self.high}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (one from before the range was kept restores the statistics)."""
        self.stats.load_state_dict(state)
        self.low, self.high = float(state.get("low", math.inf)), float(state.get("high", -math.inf))
