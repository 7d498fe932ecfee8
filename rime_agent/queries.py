"""Which segment pairs a feedback session asks about: valid starts, candidate pairs, and their selection.

Segments are cut from the agent's own recent episodes (its replay buffer, in time order) and named by
the step id of their first transition, which is what :meth:`pbrl_envs.PbRLEnv.query` takes.

Example:
    >>> import numpy as np, torch
    >>> from rime_agent.queries import choose, segment_starts
    >>> step_ids, episodes = np.arange(10), np.array([0] * 6 + [1] * 4)
    >>> segment_starts(step_ids, episodes, segment_length=3, oldest_step_id=0, recent_episodes=2).tolist()
    [0, 1, 2, 3, 6, 7]
    >>> logits = torch.tensor([[0.0, 3.0, -1.0], [0.0, -2.0, -1.0]])  # (members, candidates)
    >>> choose("disagreement", logits, 1).tolist(), choose("entropy", logits, 1).tolist()
    ([1], [0])
"""

from __future__ import annotations

import numpy as np
import torch


def segment_starts(
    step_ids: np.ndarray, episodes: np.ndarray, segment_length: int, oldest_step_id: int, recent_episodes: int
) -> np.ndarray:
    """Positions ``i`` where a whole segment ``i .. i + H - 1`` lies in one of the recent episodes.

    Args:
        step_ids: int ``(N,)``: step ids of the held transitions, oldest first.
        episodes: int ``(N,)``: their episode numbers.
        segment_length: H.
        oldest_step_id: The env's oldest queryable step id.
        recent_episodes: Only the last this many episodes (the current one included) are used.

    Returns:
        int ``(M,)``: positions into ``step_ids``.
    """
    n = len(step_ids)
    if n < segment_length:
        return np.zeros(0, dtype=np.int64)
    first = np.arange(n - segment_length + 1)
    last = first + segment_length - 1
    ok = (episodes[first] == episodes[last]) & (step_ids[last] - step_ids[first] == segment_length - 1)
    ok &= (step_ids[first] >= oldest_step_id) & (episodes[first] > episodes[-1] - recent_episodes)
    return first[ok]


def draw_pairs(starts: np.ndarray, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``count`` distinct unordered pairs of different starts drawn uniformly (fewer if too few exist).

    Returns:
        Two int ``(C,)`` arrays of entries of ``starts``.
    """
    if len(starts) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    a = rng.integers(0, len(starts), size=count)
    b = (a + rng.integers(1, len(starts), size=count)) % len(starts)  # never a itself
    key = np.minimum(a, b) * len(starts) + np.maximum(a, b)
    _, first = np.unique(key, return_index=True)
    keep = np.sort(first)
    return starts[a[keep]], starts[b[keep]]


def choose(method: str, logits: torch.Tensor | None, count: int) -> torch.Tensor:
    """Indices of the ``count`` candidates to ask, by ``method``.

    Args:
        method: ``uniform`` (the first ``count``; candidates are already random), ``disagreement``
            (largest std over members of ``P[sigma1 > sigma0]``) or ``entropy`` (largest entropy of the
            ensemble-mean preference).
        logits: ``(E, C)`` preference logits of the candidates (unused for ``uniform``).
        count: How many to choose.

    Returns:
        int ``(min(count, C),)``.
    """
    if method == "uniform" or logits is None:
        n = count if logits is None else min(count, logits.shape[1])
        return torch.arange(n)
    probs = torch.sigmoid(logits)
    if method == "disagreement":
        score = probs.std(dim=0, unbiased=False)
    elif method == "entropy":
        p = probs.mean(dim=0).clamp(1e-7, 1 - 1e-7)
        score = -(p * p.log() + (1 - p) * (1 - p).log())
    else:
        raise ValueError(f"unknown sampling {method!r}; allowed: uniform, disagreement, entropy")
    return score.topk(min(count, score.numel())).indices
