"""Mixed-precision training of the reward ensemble: the same model, loss and optimiser, bf16 matmuls.

The reward track (``pbrl-bench reward``) trains the agent's reward learning thousands of times; on a CPU
its cost is the ensemble's matmuls (``RewardTrainer``'s minibatches and RIME's judging pass: members run
one after another, but each member's matmuls are large enough that stacking them changes nothing,
``benchmarks/reward_track_cell_cost.py``). Where the CPU has bf16 instructions (``avx512_bf16``, AMX),
running those matmuls under ``torch.autocast("cpu", torch.bfloat16)`` takes about a third of the time.

:func:`mixed_precision_` turns a built :class:`~rime_agent.reward_model.RewardEnsemble` into a
:class:`MixedPrecisionEnsemble` in place (its class, nothing else: the same parameters, so the trainer's
Adam keeps them): the weights stay float32 (the optimiser's master copy), each training forward pass
(``forward``, ``forward_each``: the trainer's minibatches and the discriminator's judging pass) computes
its layers in bf16 and returns float32 per-step rewards, which are summed into segment returns in
float32. Predictions (``predict_rewards``, ``predict_mean_std``: the held-out scoring) stay float32
throughout, so a learner is scored exactly as a float32 one with its weights would be.

Example:
    >>> import torch
    >>> from rime_agent.reward_model import RewardEnsemble
    >>> generator = torch.Generator().manual_seed(0)
    >>> model = mixed_precision_(RewardEnsemble(4, 2, hidden_dim=16, generator=generator))
    >>> obs, act = torch.zeros(5, 50, 4), torch.zeros(5, 50, 2)
    >>> model.segment_returns(obs, act).dtype, type(model).__name__
    (torch.float32, 'MixedPrecisionEnsemble')
"""

from __future__ import annotations

from contextlib import nullcontext

import numpy as np
import torch

from rime_agent.reward_model import RewardEnsemble

DTYPE = torch.bfloat16
"""The matmuls' precision."""


class MixedPrecisionEnsemble(RewardEnsemble):
    """A :class:`RewardEnsemble` whose training passes run in bf16 (see the module docstring)."""

    full_precision: bool = False
    """Set while predicting: every pass float32."""

    def _autocast(self) -> torch.autocast | nullcontext[None]:
        if self.full_precision or self.device.type != "cpu":
            return nullcontext()
        return torch.autocast("cpu", dtype=DTYPE)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """:meth:`RewardEnsemble.forward` in bf16, returned as float32 ``(E, ...)``."""
        with self._autocast():
            return super().forward(obs, act).float()

    def forward_each(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """:meth:`RewardEnsemble.forward_each` in bf16, returned as float32 ``(E, ...)``."""
        with self._autocast():
            return super().forward_each(obs, act).float()

    @torch.no_grad()
    def predict_mean_std(
        self, obs: np.ndarray, act: np.ndarray, chunk: int = 65536
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`RewardEnsemble.predict_mean_std` in float32 throughout."""
        self.full_precision = True
        try:
            return super().predict_mean_std(obs, act, chunk)
        finally:
            self.full_precision = False


def bf16_matmuls() -> bool:
    """Whether this CPU has bf16 matmul instructions (Linux's ``avx512_bf16`` or ``amx_bf16`` flag)."""
    try:
        with open("/proc/cpuinfo") as handle:
            flags = handle.read()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def mixed_precision_(model: RewardEnsemble) -> MixedPrecisionEnsemble:
    """``model``, its class set to :class:`MixedPrecisionEnsemble` (in place; returns it)."""
    if not isinstance(model, RewardEnsemble):
        raise ValueError(f"mixed_precision_ needs a RewardEnsemble, got {type(model).__name__}")
    model.__class__ = MixedPrecisionEnsemble
    return model  # type: ignore[return-value]
