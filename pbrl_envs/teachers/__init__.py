"""Scripted (noisy) preference teachers and crowds of them, pure numpy.

Example:
    >>> import numpy as np
    >>> from pbrl_envs.teachers import make_teacher
    >>> teacher = make_teacher("mistake0.3", seed=0)
    >>> out = teacher.label(np.zeros((1, 4)), np.ones((1, 4)), np.array([0]), np.array([9]), 0.5)
    >>> out.rational.tolist()
    [1.0]
"""

from __future__ import annotations

from pbrl_envs.teachers.config import PAPER_TEACHER_GRID, TeacherConfig
from pbrl_envs.teachers.crowd import (
    CROWD_TEACHERS,
    PRESETS,
    CrowdConfig,
    CrowdLabels,
    CrowdTeacher,
    parse_spec,
)
from pbrl_envs.teachers.scripted import Labels, ScriptedTeacher, make_teacher, rational_label

__all__ = [
    "CROWD_TEACHERS", "PAPER_TEACHER_GRID", "PRESETS", "CrowdConfig", "CrowdLabels", "CrowdTeacher", "Labels",
    "ScriptedTeacher", "TeacherConfig", "make_teacher", "parse_spec", "rational_label",
]  # fmt: skip
