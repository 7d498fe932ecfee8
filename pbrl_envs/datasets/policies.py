"""Where the offline generator's actions come from: uniform random, a fixed linear map, or a SAC snapshot.

A snapshot is an ``.npz`` of an SB3 SAC actor's ``state_dict`` (``latent_pi.{i}.weight/bias``, ``mu.*``,
``log_std.*``), as ``benchmarks/reward_robustness.py`` caches them. It is evaluated in NumPy (ReLU MLP,
then ``tanh`` of ``mu`` scaled to the action bounds: SB3's deterministic action), so generating a dataset
needs neither torch nor SB3. ``linear`` is a cheap deterministic policy of another quality than random
(no training): ``tanh(W obs / sqrt(obs_dim))`` scaled to the action bounds, with ``W`` drawn once from the
policy's generator (standard normal, ``(act_dim, obs_dim)``).

Example:
    >>> import numpy as np, gymnasium as gym
    >>> from pbrl_envs.datasets.policies import make_policy
    >>> space = gym.spaces.Box(-1, 1, (2,), np.float32)
    >>> policy = make_policy("random", space, obs_dim=3, rng=np.random.default_rng(0))
    >>> policy.name, policy(np.zeros(3, np.float32)).shape
    ('random', (2,))
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np


@dataclass(frozen=True)
class Policy:
    """``obs -> action`` (float32, inside the action space), with a name for the dataset's metadata."""

    name: str
    act: Callable[[np.ndarray], np.ndarray]

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The action for ``observation``."""
        return self.act(observation)


class SnapshotActor:
    """The deterministic action of an SB3 SAC actor whose weights are in a ``.npz`` file.

    Args:
        path: The snapshot.
        space: The env's action space (the tanh output is scaled to its bounds).
        obs_dim: The env's observation size, checked against the snapshot's input layer.

    Raises:
        ValueError: The file is not a SAC actor snapshot, or it does not fit the env.
    """

    def __init__(self, path: str | Path, space: gym.spaces.Box, obs_dim: int) -> None:
        with np.load(path, allow_pickle=False) as data:
            weights = {key: data[key].astype(np.float64) for key in data.files}
        hidden = sorted({int(k.split(".")[1]) for k in weights if k.startswith("latent_pi.")})
        needed = [f"latent_pi.{i}.{p}" for i in hidden for p in ("weight", "bias")] + ["mu.weight", "mu.bias"]
        missing = [k for k in needed if k not in weights]
        if not hidden or missing:
            lacking = missing[0] if missing else "latent_pi.* layers"
            raise ValueError(f"{path} is not an SB3 SAC actor snapshot: no {lacking}")
        self.layers = [(weights[f"latent_pi.{i}.weight"], weights[f"latent_pi.{i}.bias"]) for i in hidden]
        self.mu = (weights["mu.weight"], weights["mu.bias"])
        inputs, outputs = self.layers[0][0].shape[1], self.mu[0].shape[0]
        if inputs != obs_dim or outputs != space.shape[0]:
            raise ValueError(
                f"{path} maps {inputs} observation entries to {outputs} actions; the env has {obs_dim} and "
                f"{space.shape[0]}"
            )
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """SB3's deterministic action: the MLP, ``tanh``, scaled from [-1, 1] to the bounds."""
        x = np.asarray(observation, dtype=np.float64)
        for weight, bias in self.layers:
            x = np.maximum(weight @ x + bias, 0.0)
        squashed = np.tanh(self.mu[0] @ x + self.mu[1])
        return (self.low + 0.5 * (squashed + 1.0) * (self.high - self.low)).astype(np.float32)


def make_policy(
    source: str, space: gym.spaces.Box, obs_dim: int, rng: np.random.Generator, action_noise: float = 0.0
) -> Policy:
    """The policy ``source`` names: ``"random"``, ``"linear"`` or the path of a SAC actor snapshot (``.npz``).

    Args:
        source: ``"random"``, ``"linear"`` or a snapshot path.
        space: The env's action space.
        obs_dim: The env's observation size.
        rng: Draws the random actions, the linear policy's weights and the action noise.
        action_noise: Standard deviation of Gaussian noise added to a snapshot's or the linear policy's
            actions (then clipped to the bounds); varied data from one snapshot, as
            ``benchmarks/reward_robustness.py`` rolls out.

    Raises:
        ValueError: ``source`` is none of them; the noise is negative.
    """
    if not action_noise >= 0:
        raise ValueError(f"action_noise must be >= 0, got {action_noise!r}")
    low, high = space.low, space.high
    if source == "random":
        return Policy("random", lambda _: rng.uniform(low, high).astype(np.float32))
    if source == "linear":
        actor, name = _linear(space, obs_dim, rng), "linear"
    else:
        path = Path(source)
        if path.suffix != ".npz" or not path.is_file():
            raise ValueError(
                f"policy {source!r}: give 'random', 'linear' or the path of a SAC actor snapshot (.npz file)"
            )
        actor, name = SnapshotActor(path, space, obs_dim), path.stem
    if action_noise == 0:
        return Policy(name, actor)

    def noisy(observation: np.ndarray) -> np.ndarray:
        action = actor(observation) + action_noise * rng.standard_normal(low.shape)
        return np.clip(action, low, high).astype(np.float32)

    return Policy(f"{name}+noise{action_noise:g}", noisy)


def _linear(
    space: gym.spaces.Box, obs_dim: int, rng: np.random.Generator
) -> Callable[[np.ndarray], np.ndarray]:
    """``tanh(W obs / sqrt(obs_dim))`` scaled to ``space``'s bounds, ``W`` standard normal from ``rng``."""
    weights = rng.standard_normal((space.shape[0], obs_dim)) / np.sqrt(obs_dim)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)

    def act(observation: np.ndarray) -> np.ndarray:
        squashed = np.tanh(weights @ np.asarray(observation, dtype=np.float64))
        return (low + 0.5 * (squashed + 1.0) * (high - low)).astype(np.float32)

    return act
