"""The simulator suites: the task table, and one adapter per suite (imported lazily, when an env is made)."""

from pbrl_envs.suites.spec import SOURCES, Source, TaskSpec
from pbrl_envs.suites.table import PAPER_TASKS, TASKS

__all__ = ["PAPER_TASKS", "SOURCES", "TASKS", "Source", "TaskSpec"]
