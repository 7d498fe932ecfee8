"""rime_agent: the reference RIME agent (and PEBBLE) on the PEBBLE pipeline, built on ``pbrl_envs``.

It uses only the public ``pbrl_envs`` API: the env's hidden-reward ``step``, ``info["step_id"]`` and
``info["true_episode"]``, and ``PbRLEnv.query`` for labels; the evaluation-only ``feedback_log()`` feeds
diagnostics, never training (``tests/rime_agent/test_rime_public_api.py`` enforces this). Usage, outputs
and every deliberate difference from the official RIME/BPref code: ``rime_agent/README.md``.

Example:
    >>> from rime_agent import ALGORITHMS, RIME, RIMEConfig
    >>> cfg = RIMEConfig.preset("cpu", algo="pebble")
    >>> cfg.warm_start.enabled, cfg.denoise.lower_bound, "rime-no-ws" in ALGORITHMS
    (False, False, True)
"""

from __future__ import annotations

from pbrl_envs import require_extra

# Before torch and SB3 are imported, so that a missing one is named clearly.
require_extra("agent", None, "rime_agent")

from rime_agent.agent import RIME  # noqa: E402
from rime_agent.config import (  # noqa: E402
    DenoiseConfig,
    FeedbackConfig,
    MRNConfig,
    PretrainConfig,
    RewardModelConfig,
    RIMEConfig,
    RunConfig,
    RUNEConfig,
    SACConfig,
    SURFConfig,
    WarmStartConfig,
)
from rime_agent.variants import ALGORITHMS, PRESETS, Algorithm  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ALGORITHMS",
    "PRESETS",
    "RIME",
    "Algorithm",
    "DenoiseConfig",
    "FeedbackConfig",
    "MRNConfig",
    "PretrainConfig",
    "RIMEConfig",
    "RUNEConfig",
    "RewardModelConfig",
    "RunConfig",
    "SACConfig",
    "SURFConfig",
    "WarmStartConfig",
]
