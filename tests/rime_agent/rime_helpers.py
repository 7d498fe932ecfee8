"""Shared settings of the rime_agent tests: a fast env and tiny configs."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from rime_agent import RIMEConfig  # noqa: E402

FAST_ENV = "PbRL/Reacher-mistake0.3-v0"
"""Gymnasium MuJoCo Reacher: 50-step episodes, 25-step segments, thousands of steps per second."""

QUIET = {"run.progress_bar": False, "run.tensorboard": False}


def tiny_config(algo: str = "rime", **overrides: object) -> RIMEConfig:
    """The smoke preset cut to 700 steps: pre-training ends at 300, sessions of 10 labels at 300/400/500."""
    return RIMEConfig.preset("smoke", algo=algo).override(
        {
            **QUIET,
            "sac.net_arch": (32, 32),
            "sac.batch_size": 32,
            "reward.hidden_dim": 32,
            "pretrain.seed_steps": 100,
            "pretrain.unsupervised_steps": 200,
            "feedback.total": 30,
            "feedback.per_session": 10,
            "feedback.every": 100,
            "run.total_steps": 700,
            "run.eval_every": 700,
            "run.eval_episodes": 1,
            "run.checkpoint_every": 0,
            **{k.replace("__", "."): v for k, v in overrides.items()},
        }
    )
