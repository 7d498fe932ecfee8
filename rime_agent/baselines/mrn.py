"""MRN (Liu et al., NeurIPS 2022, Meta-Reward-Net): the reward model learns from the critic's success.

What MRN adds to PEBBLE (as in the official code, ``train_MRN.py::bilevel_update``): every ``N`` env steps
one bi-level update of the reward model,

1. inner: a differentiable SGD step of a copy of the critic on SAC's TD loss, with the rewards of a replay
   batch given by r_hat (so the pseudo-updated critic ``theta'(psi)`` depends on the reward parameters);
   the target value comes from the actor and the target critic and is held fixed;
2. outer: the cross-entropy between the labels of the newest labelled pairs and the preferences the
   pseudo-updated critic implies, ``P[sigma1 > sigma0] = sigmoid(Q'(s1_0, a1_0) - Q'(s0_0, a0_0))`` (the
   Q-values of each segment's first step, for both critic heads), times ``outer_weight``;
3. one Adam step of the reward model (its own optimiser) on the outer loss's gradient, through the inner
   step (second order). The critic itself is not changed here; the agent's next SAC update trains it on
   the relabelled buffer.

The ordinary cross-entropy training on the labels still runs at every feedback session.

Example:
    >>> import numpy as np, torch
    >>> from gymnasium import spaces
    >>> from rime_agent.baselines.mrn import bilevel_update
    >>> from rime_agent.reward_model import RewardEnsemble
    >>> from rime_agent.sac import make_sac
    >>> box = spaces.Box(-1, 1, (3,), np.float32)
    >>> sac = make_sac(box, box, net_arch=(16,), learning_rate=1e-3, batch_size=8, buffer_size=50,
    ...                learning_starts=0, seed=0, buffer_seed=0)
    >>> for _ in range(20):
    ...     sac.replay_buffer.add_step(*np.zeros((3, 3), np.float32), False, False, 0, 0)
    >>> reward = RewardEnsemble(3, 3, hidden_dim=16, generator=torch.Generator().manual_seed(0))
    >>> opt = torch.optim.Adam(reward.parameters(), lr=3e-4)
    >>> first = torch.zeros(4, 3), torch.zeros(4, 3), torch.ones(4, 3), torch.ones(4, 3)
    >>> loss = bilevel_update(sac, reward, opt, sac.replay_buffer.sample(8), first, torch.ones(4))
    >>> loss > 0
    True
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch.func import functional_call

from rime_agent.losses import cross_entropy

if TYPE_CHECKING:
    from stable_baselines3 import SAC
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    from rime_agent.reward_model import RewardEnsemble


def inner_critic(
    sac: SAC, reward_model: RewardEnsemble, batch: ReplayBufferSamples
) -> dict[str, torch.Tensor]:
    """The critic's parameters after one SGD step on the TD loss with rewards r_hat, as a function of psi.

    The step size is the critic optimiser's current learning rate and the loss the official one, the heads'
    MSEs summed (``F.mse_loss(Q1, y) + F.mse_loss(Q2, y)``, not SB3's half of it); the graph is kept
    (``create_graph``) so that gradients flow from the new parameters to the reward model.
    """
    critic = sac.critic
    with torch.no_grad():
        next_actions, next_log_prob = sac.actor.action_log_prob(batch.next_observations)
        next_q = torch.cat(sac.critic_target(batch.next_observations, next_actions), dim=1)
        temperature = torch.exp(sac.log_ent_coef.detach())
        next_v = next_q.min(dim=1, keepdim=True).values - temperature * next_log_prob.reshape(-1, 1)
    reward = reward_model(batch.observations, batch.actions).mean(dim=0).unsqueeze(1)
    target = reward + (1.0 - batch.dones) * sac.gamma * next_v
    params = dict(critic.named_parameters())
    heads = functional_call(critic, params, (batch.observations, batch.actions))
    td_loss = sum(F.mse_loss(q, target) for q in heads)
    grads = torch.autograd.grad(td_loss, list(params.values()), create_graph=True)
    lr = critic.optimizer.param_groups[0]["lr"]  # what SB3's own critic step uses now
    return {name: p - lr * g for (name, p), g in zip(params.items(), grads, strict=True)}


def outer_loss(
    sac: SAC,
    params: dict[str, torch.Tensor],
    first_steps: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor],
    labels: torch.Tensor,
) -> torch.Tensor:
    """Cross-entropy of ``labels`` ``(B,)`` against the critic's preferences, summed over its heads.

    ``first_steps`` are ``(obs0, act0, obs1, act1)`` of each segment's first step, ``(B, dim)`` each.
    """
    obs0, act0, obs1, act1 = first_steps
    q0 = functional_call(sac.critic, params, (obs0, act0))
    q1 = functional_call(sac.critic, params, (obs1, act1))
    return sum(cross_entropy((b - a).squeeze(1), labels).mean() for a, b in zip(q0, q1, strict=True))


def bilevel_update(
    sac: SAC,
    reward_model: RewardEnsemble,
    optimizer: torch.optim.Optimizer,
    batch: ReplayBufferSamples,
    first_steps: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor],
    labels: torch.Tensor,
    weight: float = 0.1,
) -> float:
    """One bi-level update of ``reward_model`` (its ``optimizer`` steps); returns the outer loss.

    Only the reward model's gradients are computed, so the critic's ``.grad`` is left as it was.
    """
    reward_model.train()
    loss = weight * outer_loss(sac, inner_critic(sac, reward_model, batch), first_steps, labels)
    params = [p for p in reward_model.parameters() if p.requires_grad]
    grads = torch.autograd.grad(loss, params, allow_unused=True)
    optimizer.zero_grad()
    for p, g in zip(params, grads, strict=True):
        p.grad = g
    optimizer.step()
    return float(loss.detach())
