"""Per-session diagnostics of the reward model and the discriminator.

Everything that compares with the truth (clean vs corrupted labels, rational labels) reads the env's
evaluation-only :meth:`pbrl_envs.PbRLEnv.feedback_log`. This is the only module of ``rime_agent`` that
calls it, and nothing it returns reaches training: it is written to ``sessions.csv`` and TensorBoard.
"""

from __future__ import annotations

import math

import numpy as np

from pbrl_envs import PbRLEnv
from rime_agent.preferences import PreferenceDataset
from rime_agent.reward_training import SessionStats


def _ratio(numerator: np.ndarray, denominator: np.ndarray) -> float:
    count = int(denominator.sum())
    return float((numerator & denominator).sum() / count) if count else math.nan


def discriminator_quality(trusted: np.ndarray, flipped: np.ndarray, clean: np.ndarray) -> dict[str, float]:
    """Precision and recall of the trusted set against the clean labels, and the accuracy of the flips.

    Args:
        trusted: bool ``(N,)``: trained on with the given label.
        flipped: bool ``(N,)``: trained on with the flipped label.
        clean: bool ``(N,)``: the given label equals the rational one.

    Example:
        >>> import numpy as np
        >>> q = discriminator_quality(np.array([1, 1, 1, 0], bool), np.array([0, 0, 0, 1], bool),
        ...                           np.array([1, 1, 0, 0], bool))
        >>> round(q["trust_precision"], 3), q["trust_recall"], q["flip_accuracy"]
        (0.667, 1.0, 1.0)
    """
    return {
        "trust_precision": _ratio(clean, trusted),
        "trust_recall": _ratio(trusted, clean),
        "flip_accuracy": _ratio(~clean, flipped),
    }


def session_diagnostics(
    pbrl: PbRLEnv, data: PreferenceDataset, stats: SessionStats, probs: np.ndarray
) -> dict[str, float]:
    """The diagnostics row of one session.

    Args:
        pbrl: The training env (its feedback log is read).
        data: Every labelled pair so far.
        stats: What the session's reward training did.
        probs: float ``(N,)``: the trained ensemble's mean ``P[sigma1 > sigma0]`` for every pair.

    Returns:
        The threshold's last and first values in the session (``tau_lower``, ``tau_lower_first``), the
        last epoch's ``rho``, ``uncertainty`` (tau_lower's uncertainty term), ``beta`` and
        ``learning_rate``, then ``trusted_frac``, ``flipped_frac``, ``train_accuracy``,
        ``rational_agreement`` (the model's preferences vs the noise-free labels, ties left out),
        ``label_noise`` (corrupted share of the stored labels), ``trust_precision``, ``trust_recall`` and
        ``flip_accuracy``.
    """
    log = pbrl.feedback_log()
    ids = data.query_ids
    rational = log.rational[ids]
    clean = data.labels == rational  # the stored label (a crowd's aggregate too) is the rational one
    decided = rational != 0.5
    agreement = float(((probs > 0.5) == (rational > 0.5))[decided].mean()) if decided.any() else math.nan
    trusted = stats.used & ~stats.flipped
    n = max(len(data), 1)
    return {
        "tau_lower": stats.tau_lower,
        "tau_lower_first": stats.tau_lower_first,
        "rho": stats.rho,
        "uncertainty": stats.uncertainty,
        "beta": stats.beta,
        "learning_rate": stats.learning_rate,
        "trusted_frac": float(trusted.sum() / n),
        "flipped_frac": float(stats.flipped.sum() / n),
        "train_accuracy": stats.accuracy,
        "rational_agreement": agreement,
        "label_noise": float((~clean).mean()) if len(data) else math.nan,
        **discriminator_quality(trusted, stats.flipped, clean),
    }
