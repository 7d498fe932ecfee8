"""RUNE (Liang et al., ICLR 2022): the reward ensemble's disagreement as an exploration bonus.

What RUNE adds to PEBBLE (as in the official code, ``agent/sac_explore.py``): SAC's critic target uses
``r_hat(s, a) + beta_t * std_e r_hat_e(s, a)``, the population std over the ensemble members of their
rewards, not normalised (the members' tanh bounds it), with ``beta_t = beta_0 (1 - rho)^t`` and ``t`` the
env steps of the run (seed and pre-training steps included). Mean and std are stored in the replay buffer
when it is relabelled after each session (:meth:`rime_agent.buffer.PbRLReplayBuffer.relabel`); the weight
is applied when a batch is sampled, so it decays every step without relabelling. During pre-training the
state-entropy reward is used, as in PEBBLE. Query selection is PEBBLE's.

Example:
    >>> from rime_agent.baselines.rune import bonus_weight
    >>> bonus_weight(0, 0.05, 1e-4), round(bonus_weight(10_000, 0.05, 1e-4), 5)
    (0.05, 0.01839)
"""

from __future__ import annotations


def bonus_weight(step: int, beta_init: float, decay: float) -> float:
    """``beta_t = beta_init * (1 - decay) ** step``."""
    if step < 0:
        raise ValueError(f"step must be non-negative, got {step}")
    return beta_init * (1.0 - decay) ** step
