"""pbrl_envs: Gymnasium environments for preference-based RL with noisy scripted teachers.

Importing the package registers ``PbRL/{Task}-{teacher}-v0`` for every task and registered teacher; it
imports no simulator (each suite is imported when its first env is made).

Example:
    >>> import gymnasium as gym, pbrl_envs
    >>> env = gym.make("PbRL/Hammer-mistake0.2-v0")
    >>> type(env.unwrapped).__name__, env.unwrapped.feedback_left
    ('PbRLEnv', 40000)
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from pbrl_envs import teachers
from pbrl_envs.atomic import atomic_path
from pbrl_envs.benchmark.algorithm import AlgorithmConfig, PbRLAlgorithm
from pbrl_envs.env import PbRLEnv
from pbrl_envs.env_state import StatefulWrapper, load_env_state, save_env_state
from pbrl_envs.evaluation import METRICS, Evaluator, is_success_metric
from pbrl_envs.extras import MissingExtra
from pbrl_envs.extras import require as require_extra
from pbrl_envs.feedback import Feedback, FeedbackBudgetExceeded, FeedbackLog
from pbrl_envs.history import Segment
from pbrl_envs.progress import bar_wanted
from pbrl_envs.protocol import Protocol, protocol_for
from pbrl_envs.registration import ENV_VERSION, env_id, register_envs
from pbrl_envs.reward_track import RewardLearner, RewardLearnerConfig
from pbrl_envs.suites import PAPER_TASKS, TASKS, TaskSpec
from pbrl_envs.teachers import PAPER_TEACHER_GRID, Labels, ScriptedTeacher, TeacherConfig, make_teacher
from pbrl_envs.teachers.aggregate import aggregate as aggregate_labels
from pbrl_envs.teachers.aggregate import first_rows
from pbrl_envs.teachers.crowd import CrowdConfig, CrowdTeacher
from pbrl_envs.vector import call_each, query_each

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "AlgorithmConfig",
    "CrowdConfig",
    "CrowdTeacher",
    "ENV_VERSION",
    "METRICS",
    "PAPER_TASKS",
    "PAPER_TEACHER_GRID",
    "Evaluator",
    "Feedback",
    "FeedbackBudgetExceeded",
    "FeedbackLog",
    "Labels",
    "MissingExtra",
    "PbRLAlgorithm",
    "PbRLEnv",
    "Protocol",
    "RewardLearner",
    "RewardLearnerConfig",
    "ScriptedTeacher",
    "Segment",
    "StatefulWrapper",
    "TaskSpec",
    "TeacherConfig",
    "aggregate_labels",
    "atomic_path",
    "bar_wanted",
    "call_each",
    "env_id",
    "first_rows",
    "is_success_metric",
    "load_env_state",
    "make_teacher",
    "protocol_for",
    "query_each",
    "require_extra",
    "save_env_state",
    "tasks",
    "teachers",
]


def tasks() -> Mapping[str, TaskSpec]:
    """Every task of the suite by name, with its source suite, native id and episode length.

    Example:
        >>> import pbrl_envs
        >>> spec = pbrl_envs.tasks()["Hammer"]
        >>> spec.source, spec.episode_length, spec.in_paper
        ('metaworld', 500, True)
    """
    return MappingProxyType(TASKS)


register_envs()
