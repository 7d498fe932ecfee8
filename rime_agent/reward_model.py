"""The reward ensemble: per-step rewards r_hat(s, a), segment returns, preference logits, relabelling.

Example:
    >>> import torch
    >>> from rime_agent.reward_model import RewardEnsemble
    >>> model = RewardEnsemble(obs_dim=4, act_dim=2, generator=torch.Generator().manual_seed(0))
    >>> obs, act = torch.zeros(5, 50, 4), torch.zeros(5, 50, 2)
    >>> model.segment_returns(obs, act).shape  # (members, segments)
    torch.Size([3, 5])
    >>> model.preference_logits(obs, act, obs, act).abs().max().item()  # equal segments: P = 0.5
    0.0
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

SATURATED_PREACTIVATION = 3.0
"""``|z|`` beyond which the output tanh's slope ``1 - tanh(z)^2`` is under 0.01."""


def init_linear_(layer: nn.Linear, generator: torch.Generator) -> None:
    """PyTorch's default ``nn.Linear`` initialisation, drawn from ``generator`` instead of the global RNG."""
    bound = 1.0 / math.sqrt(layer.in_features)
    with torch.no_grad():
        layer.weight.uniform_(-bound, bound, generator=generator)
        if layer.bias is not None:
            layer.bias.uniform_(-bound, bound, generator=generator)


def reinit_(module: nn.Module, generator: torch.Generator) -> None:
    """Re-initialise every ``nn.Linear`` inside ``module`` from ``generator``."""
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            init_linear_(layer, generator)


def _member(in_dim: int, hidden_dim: int, hidden_layers: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(hidden_layers):
        layers += [nn.Linear(in_dim if i == 0 else hidden_dim, hidden_dim), nn.LeakyReLU()]
    return nn.Sequential(*layers, nn.Linear(hidden_dim, 1), nn.Tanh())


class RewardEnsemble(nn.Module):
    """``ensemble_size`` MLPs ``[s, a] -> hidden_layers x hidden_dim LeakyReLU -> tanh``: r_hat in (-1, 1).

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        ensemble_size: Members.
        hidden_dim: Units per hidden layer.
        hidden_layers: Hidden layers per member.
        generator: Draws the initial weights.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        ensemble_size: int = 3,
        hidden_dim: int = 256,
        hidden_layers: int = 3,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.members = nn.ModuleList(
            _member(obs_dim + act_dim, hidden_dim, hidden_layers) for _ in range(ensemble_size)
        )
        if generator is not None:
            reinit_(self, generator)

    @property
    def device(self) -> torch.device:
        """Where the parameters live."""
        return next(self.parameters()).device

    @property
    def ensemble_size(self) -> int:
        """Members of the ensemble."""
        return len(self.members)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Every member's reward of the same inputs: ``(..., obs_dim), (..., act_dim) -> (E, ...)``."""
        x = torch.cat([obs, act], dim=-1)
        return torch.stack([member(x).squeeze(-1) for member in self.members])

    def forward_each(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Member ``e``'s reward of its own inputs ``obs[e]``: ``(E, ..., obs_dim) -> (E, ...)``."""
        return torch.stack([self.member_rewards(e, obs[e], act[e]) for e in range(self.ensemble_size)])

    def member_rewards(self, member: int, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Member ``member``'s reward: ``(..., obs_dim), (..., act_dim) -> (...)``."""
        return self.members[member](torch.cat([obs, act], dim=-1)).squeeze(-1)

    @torch.no_grad()
    def predict_each(self, obs: torch.Tensor, act: torch.Tensor, chunk: int = 1024) -> torch.Tensor:
        """:meth:`forward_each` without gradients, ``chunk`` transitions at a time.

        Small chunks keep each layer's activations in the CPU's cache: about a quarter faster than one
        pass over SURF's 76,800 transitions per member.
        """
        out = torch.empty(obs.shape[:-1], device=obs.device)
        for e in range(self.ensemble_size):
            o, a, flat = obs[e].reshape(-1, obs.shape[-1]), act[e].reshape(-1, act.shape[-1]), out[e].view(-1)
            for i in range(0, len(o), chunk):
                flat[i : i + chunk] = self.member_rewards(e, o[i : i + chunk], a[i : i + chunk])
        return out

    def segment_returns(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Predicted returns ``(E, N)`` of segments ``(N, H, obs_dim), (N, H, act_dim)``."""
        return self(obs, act).sum(dim=-1)

    def preference_logits(
        self, obs0: torch.Tensor, act0: torch.Tensor, obs1: torch.Tensor, act1: torch.Tensor
    ) -> torch.Tensor:
        """Bradley-Terry logits ``(E, N)`` of ``P[sigma1 > sigma0] = sigmoid(R1 - R0)`` for ``(N, H, .)``."""
        return self.segment_returns(obs1, act1) - self.segment_returns(obs0, act0)

    @torch.no_grad()
    def pair_logits(self, pairs: tuple[np.ndarray, ...], chunk: int = 32) -> torch.Tensor:
        """:meth:`preference_logits` of numpy pairs ``(obs0, act0, obs1, act1)``, chunked, on the CPU.

        Chunks of 32 pairs (1600 transitions of 50-step segments) keep each layer's activations in the
        CPU's cache: 1.3x as fast as chunks of 512 on Quadruped-walk's shapes, with the same logits.
        """
        n = len(pairs[0])
        out = [
            self.preference_logits(*(torch.as_tensor(a[i : i + chunk], device=self.device) for a in pairs))
            for i in range(0, n, chunk)
        ]
        return torch.cat(out, dim=1).cpu() if out else torch.zeros(self.ensemble_size, 0)

    @torch.no_grad()
    def predict_rewards(self, obs: np.ndarray, act: np.ndarray, chunk: int = 65536) -> np.ndarray:
        """The ensemble-mean reward ``(N,)`` float32 of transitions ``(N, obs_dim), (N, act_dim)``."""
        return self.predict_mean_std(obs, act, chunk)[0]

    @torch.no_grad()
    def predict_mean_std(
        self, obs: np.ndarray, act: np.ndarray, chunk: int = 65536
    ) -> tuple[np.ndarray, np.ndarray]:
        """Mean and population std over the members of the rewards of ``(N, .)`` transitions: two ``(N,)``."""
        mean, std = np.empty(len(obs), dtype=np.float32), np.empty(len(obs), dtype=np.float32)
        for i in range(0, len(obs), chunk):
            o = torch.as_tensor(obs[i : i + chunk], device=self.device).float()
            a = torch.as_tensor(act[i : i + chunk], device=self.device).float()
            rewards = self(o, a)
            mean[i : i + chunk] = rewards.mean(dim=0).cpu().numpy()
            std[i : i + chunk] = rewards.std(dim=0, unbiased=False).cpu().numpy()
        return mean, std

    @torch.no_grad()
    def saturated_shares(
        self, obs: np.ndarray, act: np.ndarray, threshold: float = SATURATED_PREACTIVATION, chunk: int = 65536
    ) -> np.ndarray:
        """Each member's share ``(E,)`` of saturated outputs on ``(N, .)`` transitions.

        Saturated: the output tanh's pre-activation exceeds ``threshold`` in size (``tanh'(z) < 0.01`` at
        the default 3), where the member's gradient is all but gone.
        """
        saturated = np.zeros(self.ensemble_size)
        for i in range(0, len(obs), chunk):
            x = torch.cat([torch.as_tensor(obs[i : i + chunk], device=self.device).float(),
                           torch.as_tensor(act[i : i + chunk], device=self.device).float()], dim=-1)
            for e, member in enumerate(self.members):
                z = member[:-1](x).squeeze(-1)  # the output layer before its tanh
                saturated[e] += int((z.abs() > threshold).sum())
        return saturated / len(obs) if len(obs) else np.full(self.ensemble_size, math.nan)

    def saturated_share(self, obs: np.ndarray, act: np.ndarray) -> float:
        """The share of all members' outputs on ``(N, .)`` transitions that are saturated (see above)."""
        return float(self.saturated_shares(obs, act).mean())
