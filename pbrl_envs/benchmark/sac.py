"""``sac``: stable-baselines3 SAC on the true reward, the paper's upper bound (not a PbRL algorithm).

The runner gives it ``gym.make(id, reveal_reward=True)`` (its factory says ``reveals_reward``) and every
report marks it as not PbRL. Its hyperparameters are those of the rime_agent presets for the same task,
so that it differs from RIME and PEBBLE only in the reward it learns from (a test keeps the two tables
equal), but for Cheetah's learning rate: the paper's SAC table (``paper``: 2x1024, batch 1024 on
DMControl; 3x256, batch 512 on Meta-World; the per-task learning rate, 1e-3 on Cheetah where the PbRL
methods take the PEBBLE table's 5e-4), or ``[256, 256]`` / batch 256 for ``cpu`` and ``demo``, and
``[64, 64]`` / batch 64 for ``smoke``. ``overrides`` may set any of :class:`SACSettings`' fields.

Example:
    >>> import gymnasium as gym, pbrl_envs
    >>> from pbrl_envs import AlgorithmConfig
    >>> from pbrl_envs.benchmark.sac import sac
    >>> env = gym.make("PbRL/Reacher-oracle-v0", reveal_reward=True)
    >>> agent = sac(env, 0, AlgorithmConfig(total_steps=300, preset="smoke"))
    >>> agent.settings.net_arch, agent.settings.learning_starts
    ((64, 64), 200)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_envs.extras import require

# Before torch is imported, so that pbrl-bench list and run name the extra.
require("agent", ("torch", "stable_baselines3"), "pbrl-bench's sac algorithm")

import torch  # noqa: E402

from pbrl_envs.benchmark.algorithm import AlgorithmConfig  # noqa: E402


@dataclass(frozen=True)
class SACSettings:
    """SB3 SAC's settings (one gradient step per env step, learned temperature).

    Attributes:
        net_arch: Hidden sizes of actor and critics.
        learning_rate: Adam learning rate.
        batch_size: Minibatch size.
        learning_starts: Uniform-random steps before the first update (the protocol's seed steps).
        gamma: Discount.
        tau: Target-critic EMA rate.
        init_temperature: Initial entropy temperature.
    """

    net_arch: tuple[int, ...]
    learning_rate: float
    batch_size: int
    learning_starts: int
    gamma: float = 0.99
    tau: float = 0.005
    init_temperature: float = 0.1


_PAPER_LEARNING_RATE = {"Walker-walk": 5e-4, "Cheetah-run": 1e-3, "Quadruped-walk": 1e-4}
_PRESET_NETWORKS = {"cpu": ((256, 256), 256), "demo": ((128, 128), 128), "smoke": ((64, 64), 64)}


def sac_settings(env: gym.Env, preset: str, overrides: dict[str, Any] | None = None) -> SACSettings:
    """The settings of ``preset`` for ``env``'s task (the rime_agent presets' SAC), with ``overrides``.

    The one difference: the paper's SAC table gives Cheetah a learning rate of 1e-3 (its PEBBLE table,
    which the PbRL methods follow, 5e-4).

    Raises:
        ValueError: For an unknown preset or override field.
    """
    pbrl = env.unwrapped
    task = pbrl.task
    if preset not in (*_PRESET_NETWORKS, "paper"):
        raise ValueError(f"unknown preset {preset!r}; allowed: paper, {', '.join(_PRESET_NETWORKS)}")
    if task.source == "metaworld":
        net_arch, lr, batch = (256, 256, 256), 3e-4, 512
    elif task.source == "dm_control":
        net_arch, lr, batch = (1024, 1024), _PAPER_LEARNING_RATE.get(task.name, 5e-4), 1024
    else:
        net_arch, lr, batch = (256, 256), 3e-4, 256
    if preset != "paper":
        net_arch, batch = _PRESET_NETWORKS[preset]
    seed_steps = 200 if preset == "smoke" else pbrl.protocol.seed_steps
    settings = SACSettings(tuple(net_arch), lr, batch, seed_steps)
    names = {f.name for f in dataclasses.fields(SACSettings)}
    unknown = sorted(set(overrides or {}) - names)
    if unknown:
        raise ValueError(f"unknown sac override(s) {unknown}; allowed: {', '.join(sorted(names))}")
    return dataclasses.replace(settings, **(overrides or {}))


class TrueRewardSAC:
    """SB3 SAC trained on the env's true reward (``reveal_reward=True``).

    Args:
        env: The env, made with ``reveal_reward=True``.
        seed: SB3's seed.
        config: The run's :class:`AlgorithmConfig`.
    """

    def __init__(self, env: gym.Env, seed: int, config: AlgorithmConfig) -> None:
        from stable_baselines3 import SAC

        if config.threads:
            torch.set_num_threads(config.threads)
        self.settings = s = sac_settings(env, config.preset, dict(config.overrides))
        self.model = SAC(
            "MlpPolicy", env, learning_rate=s.learning_rate, buffer_size=config.total_steps,
            learning_starts=s.learning_starts, batch_size=s.batch_size, tau=s.tau, gamma=s.gamma,
            train_freq=1, gradient_steps=1, ent_coef=f"auto_{s.init_temperature}",
            policy_kwargs={"net_arch": list(s.net_arch)}, seed=seed, device=config.device,
        )  # fmt: skip

    def learn(self, total_steps: int) -> TrueRewardSAC:
        """Train for ``total_steps`` env steps (SB3's ``learn``)."""
        self.model.learn(total_steps)
        return self

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The policy's action for ``obs``."""
        return self.model.predict(obs, deterministic=deterministic)[0]

    def config_dict(self) -> dict[str, Any]:
        """The resolved settings."""
        return dataclasses.asdict(self.settings)


def sac(env: gym.Env, seed: int, config: AlgorithmConfig) -> TrueRewardSAC:
    """Build :class:`TrueRewardSAC` (the ``sac`` entry point)."""
    return TrueRewardSAC(env, seed, config)


sac.reveals_reward = True  # type: ignore[attr-defined]
sac.description = "upper bound: SB3 SAC on the true reward (not PbRL)"  # type: ignore[attr-defined]
