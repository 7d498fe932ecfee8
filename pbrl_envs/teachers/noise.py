"""Counter-based uniform noise keyed on segment pairs.

A teacher's random draws are a pure function of ``(teacher seed, stream, lo, hi)``, where ``lo < hi`` are
the canonical ids of the two segments of a query. The same pair therefore always receives the same draw, no
matter how many queries came before it, in which order, or in which batch it is asked. There is no sequential
RNG state.

Construction: each stream gets a 64-bit key from ``np.random.SeedSequence(seed).generate_state``. A draw is
two chained splitmix64 steps in wrapping ``uint64`` arithmetic (``G`` is splitmix64's golden-ratio step)::

    h = fmix64(fmix64(key + lo * G) + hi * G)
    u = (h >> 11) * 2**-53                     # float64 in [0, 1)

i.e. the ``lo``-th output of a splitmix64 sequence seeded with the stream key seeds a second splitmix64
sequence, whose ``hi``-th output is the draw. ``lo`` and ``hi`` enter asymmetrically, so ``(a, b)`` and
``(b, a)`` get different draws; canonicalising the order is the caller's job.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = ["PairNoise", "SeedLike", "Stream", "pair_uniform", "resolve_seed", "splitmix64"]

SeedLike = int | np.integer | np.random.SeedSequence | None

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_MUL2 = np.uint64(0x94D049BB133111EB)
_TO_UNIT = 1.0 / float(1 << 53)


class Stream(IntEnum):
    """Independent noise streams of a teacher (one 64-bit key each)."""

    MISTAKE = 0
    """Draws compared with ``eps_mistake`` to decide label flips."""
    STOCHASTIC = 1
    """Draws compared with the Bradley-Terry probability of a stochastic teacher."""


def splitmix64(x: np.ndarray) -> np.ndarray:
    """Apply the splitmix64 finaliser (a bijection on 64-bit words) elementwise.

    Args:
        x: Array of any shape; converted to ``uint64``.

    Returns:
        A new ``uint64`` array of the same shape.

    Example:
        >>> int(splitmix64(np.array([0x9E3779B97F4A7C15], dtype=np.uint64))[0]) == 0xE220A8397B1DCDAF
        True
    """
    z = np.array(x, dtype=np.uint64, copy=True)
    with np.errstate(over="ignore"):
        z ^= z >> np.uint64(30)
        z *= _MUL1
        z ^= z >> np.uint64(27)
        z *= _MUL2
        z ^= z >> np.uint64(31)
    return z


def _as_uint64(ids: np.ndarray) -> np.ndarray:
    """Reinterpret integer ids as ``uint64`` bit patterns (negative ids wrap, two's complement)."""
    return np.asarray(ids, dtype=np.int64).view(np.uint64)


def pair_uniform(key: int | np.uint64, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Uniform draws in [0, 1) that depend only on ``(key, lo, hi)``.

    Args:
        key: 64-bit stream key.
        lo: int64 ids of the first segment of each pair, shape (N,) (or any shape broadcastable with ``hi``).
        hi: int64 ids of the second segment of each pair, same shape as ``lo``.

    Returns:
        float64 array of draws, shape (N,), multiples of 2**-53 in [0, 1).

    Example:
        >>> u = pair_uniform(12345, np.array([0, 1, 0]), np.array([1, 0, 1]))
        >>> bool(u[0] == u[2]), bool(u[0] == u[1])
        (True, False)
    """
    k = np.uint64(key)
    lo_u = _as_uint64(lo)
    hi_u = _as_uint64(hi)
    with np.errstate(over="ignore"):
        h = splitmix64(k + lo_u * _GOLDEN)
        h = splitmix64(h + hi_u * _GOLDEN)
    return (h >> np.uint64(11)).astype(np.float64) * _TO_UNIT


def resolve_seed(seed: SeedLike = None) -> int:
    """Turn a seed argument into the non-negative int that determines all of a teacher's noise.

    ``None`` draws fresh OS entropy. An int is returned as is. A plain ``SeedSequence(int)`` returns its
    entropy; any other ``SeedSequence`` (spawned, or with list entropy) is condensed to a 128-bit int derived
    from its output, so ``resolve_seed(resolve_seed(s)) == resolve_seed(s)`` and the int reproduces the noise.

    Args:
        seed: An int >= 0, a ``np.random.SeedSequence``, or None.

    Returns:
        The int seed.

    Raises:
        ValueError: If ``seed`` is negative, a bool, or of another type.

    Example:
        >>> resolve_seed(7)
        7
        >>> resolve_seed(np.random.SeedSequence(7))
        7
    """
    if seed is None:
        return int(np.random.SeedSequence().entropy)
    if isinstance(seed, np.random.SeedSequence):
        entropy = seed.entropy
        if isinstance(entropy, numbers.Integral) and not seed.spawn_key and seed.pool_size == 4:
            return int(entropy)
        return int.from_bytes(seed.generate_state(4, dtype=np.uint32).astype("<u4").tobytes(), "little")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"seed must be an int >= 0, a numpy SeedSequence or None, got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed!r}")
    return int(seed)


@dataclass(frozen=True, eq=False)
class PairNoise:
    """The per-stream keys of one teacher, and draws keyed on segment pairs.

    Attributes:
        seed: The int seed (see :func:`resolve_seed`).
        keys: Stream keys, uint64 array of shape (len(Stream),), from ``SeedSequence(seed).generate_state``.

    Example:
        >>> noise = PairNoise.from_seed(0)
        >>> u = noise.uniform(Stream.MISTAKE, np.array([3]), np.array([8]))
        >>> bool(0.0 <= u[0] < 1.0), u.shape
        (True, (1,))
    """

    seed: int
    keys: np.ndarray

    @classmethod
    def from_seed(cls, seed: SeedLike = None) -> PairNoise:
        """Derive the stream keys from a seed.

        Args:
            seed: An int >= 0, a ``np.random.SeedSequence``, or None for fresh entropy.

        Returns:
            The noise source; its ``seed`` attribute reproduces it.

        Example:
            >>> PairNoise.from_seed(3).seed
            3
        """
        seed_int = resolve_seed(seed)
        keys = np.random.SeedSequence(seed_int).generate_state(len(Stream), dtype=np.uint64)
        keys.setflags(write=False)
        return cls(seed=seed_int, keys=keys)

    def uniform(self, stream: Stream, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Draws in [0, 1) for the canonical pairs ``(lo, hi)`` in one stream.

        Args:
            stream: Which stream to draw from.
            lo: int64 ids, shape (N,).
            hi: int64 ids, shape (N,).

        Returns:
            float64 array of shape (N,).

        Example:
            >>> noise = PairNoise.from_seed(1)
            >>> a = noise.uniform(Stream.MISTAKE, np.array([1, 2]), np.array([5, 6]))
            >>> b = noise.uniform(Stream.MISTAKE, np.array([2]), np.array([6]))
            >>> bool(a[1] == b[0])
            True
        """
        return pair_uniform(self.keys[int(stream)], lo, hi)
