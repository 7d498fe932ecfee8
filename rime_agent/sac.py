"""The SAC backbone: stable-baselines3's SAC, driven step by step by :class:`rime_agent.RIME`.

SB3 is given an env that only carries the spaces (it never steps it): the agent steps the real env itself,
stores transitions in a :class:`~rime_agent.buffer.PbRLReplayBuffer`, and calls ``SAC.train``.

Example:
    >>> import numpy as np
    >>> from gymnasium import spaces
    >>> from rime_agent.sac import act, make_sac
    >>> box = spaces.Box(-1, 1, (3,), np.float32)
    >>> model = make_sac(box, box, net_arch=(32, 32), learning_rate=3e-4, batch_size=8, buffer_size=100,
    ...                  learning_starts=10, seed=0, buffer_seed=1)
    >>> act(model, np.zeros(3, np.float32), deterministic=True).shape
    (3,)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import Logger

from rime_agent.buffer import PbRLReplayBuffer
from rime_agent.reward_model import reinit_


class SpacesOnly(gym.Env):
    """An env that has the spaces SB3's constructor needs, and refuses to be stepped."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """Refuse: the agent steps the real env."""
        raise RuntimeError("SpacesOnly is never reset: the RIME agent steps the real env itself")

    def step(self, action: Any) -> Any:
        """Refuse: the agent steps the real env."""
        raise RuntimeError("SpacesOnly is never stepped: the RIME agent steps the real env itself")


def make_sac(
    observation_space: gym.Space,
    action_space: gym.Space,
    *,
    net_arch: tuple[int, ...],
    learning_rate: float,
    batch_size: int,
    buffer_size: int,
    learning_starts: int,
    seed: int,
    buffer_seed: int,
    gamma: float = 0.99,
    tau: float = 0.005,
    init_temperature: float = 0.1,
    device: str | torch.device = "cpu",
) -> SAC:
    """An SB3 SAC with a :class:`PbRLReplayBuffer`, one gradient step per env step and a silent logger.

    ``seed`` goes to SB3's ``seed=`` (its actor noise draws from torch's RNG seeded with it);
    ``buffer_seed`` seeds the replay sampler's own generator.
    """
    model = SAC(
        "MlpPolicy",
        SpacesOnly(observation_space, action_space),
        learning_rate=learning_rate,
        buffer_size=buffer_size,
        learning_starts=learning_starts,
        batch_size=batch_size,
        tau=tau,
        gamma=gamma,
        train_freq=1,
        gradient_steps=1,
        ent_coef=f"auto_{init_temperature}",
        replay_buffer_class=PbRLReplayBuffer,
        replay_buffer_kwargs={"seed": buffer_seed},
        policy_kwargs={"net_arch": list(net_arch)},
        seed=seed,
        device=device,
        verbose=0,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def act(model: SAC, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
    """The policy's action in ``[-1, 1]`` (SB3's scaled form, what the replay buffer stores)."""
    with torch.no_grad():
        tensor = torch.as_tensor(obs, device=model.device).float().unsqueeze(0)
        return model.actor(tensor, deterministic=deterministic)[0].cpu().numpy()


def reset_critic(model: SAC, generator: torch.Generator) -> None:
    """PEBBLE's critic reset: fresh critic weights (from ``generator``), target copied, new optimiser."""
    reinit_(model.critic, generator)
    model.critic_target.load_state_dict(model.critic.state_dict())
    model.critic.optimizer = model.policy.optimizer_class(
        model.critic.parameters(), lr=model.lr_schedule(1.0), **model.policy.optimizer_kwargs
    )


def sac_state(model: SAC) -> dict[str, Any]:
    """Networks, optimisers and the entropy temperature (SB3's parameters lack the temperature)."""
    return {"parameters": model.get_parameters(), "log_ent_coef": model.log_ent_coef.detach().clone()}


def load_sac_state(model: SAC, state: dict[str, Any]) -> None:
    """Restore :func:`sac_state`."""
    model.set_parameters(state["parameters"], exact_match=True, device=model.device)
    with torch.no_grad():
        model.log_ent_coef.copy_(state["log_ent_coef"])
