"""Teacher configuration and the teacher-spec string grammar.

A scripted teacher is described by five numbers (``eps_mistake``, ``eps_equal``, ``eps_skip``,
``gamma``, ``beta``) that follow the noisy-teacher models of Lee et al. (2021, B-Pref) as used by the RIME
paper. The same configuration can be written as a short string, which is the teacher part of an
environment id such as ``PbRL/Walker-walk-mistake0.3-v0``::

    spec      := "oracle" | component ("_" component)*
    component := "mistake" eps | "equal" eps | "skip" eps | "myopic" gamma | "stochastic" beta
    number    := a decimal literal such as 0.3, 0.05, 1 or 1e-3

The canonical name lists the components in the order in which the teacher applies them
(skip, equal, myopic, stochastic, mistake) and leaves out components that hold their neutral value.
"""

from __future__ import annotations

import math
import numbers
import re
import string
from dataclasses import dataclass, fields
from typing import Any

__all__ = ["PAPER_TEACHER_GRID", "TeacherConfig"]

# Component name -> TeacherConfig field, in the canonical (application) order used by ``TeacherConfig.name``.
_COMPONENTS: dict[str, str] = {
    "skip": "eps_skip",
    "equal": "eps_equal",
    "myopic": "gamma",
    "stochastic": "beta",
    "mistake": "eps_mistake",
}
_NEUTRAL: dict[str, float | None] = {
    "eps_skip": 0.0,
    "eps_equal": 0.0,
    "gamma": 1.0,
    "beta": None,
    "eps_mistake": 0.0,
}
_ALLOWED_FORMS = (
    "allowed forms: 'oracle', or components joined by '_' from "
    "mistake{eps}, equal{eps}, skip{eps} (eps in [0, 1]), myopic{gamma} (gamma in (0, 1]), "
    "stochastic{beta} (beta > 0), each at most once, numbers like 0.3, 0.05, 1 or 1e-3 "
    "(e.g. 'mistake0.3', 'mistake0.1_skip0.1', 'myopic0.9_stochastic1')"
)
_NUMBER_RE = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")


def _as_float(name: str, value: Any, allowed: str) -> float:
    """Return ``value`` as a finite float, or raise ``ValueError`` naming ``name`` and the allowed range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number {allowed}, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be a finite real number {allowed}, got {value!r}")
    return out


def _format_number(x: float) -> str:
    """Format ``x`` with ``:g``, falling back to ``repr`` when ``:g`` would not read back as ``x``."""
    short = f"{x:g}"
    return short if float(short) == x else repr(x)


@dataclass(frozen=True)
class TeacherConfig:
    """Parameters of a scripted (noisy) teacher.

    The default values describe the perfectly rational ``oracle`` teacher. Integers are stored as floats.

    Attributes:
        eps_mistake: Probability in [0, 1] that a (non-tie) label is flipped.
        eps_equal: Equal-teacher threshold factor in [0, 1]; pairs whose undiscounted returns differ by less
            than ``|eps_equal * H * mean_step_reward|`` get the label 0.5. 0 disables it.
        eps_skip: Skip-teacher threshold factor in [0, 1]; a pair is skipped when both undiscounted returns
            are below ``eps_skip * H * mean_step_reward``. 0 disables it.
        gamma: Myopic discount in (0, 1]; step ``t`` of ``H`` is weighted ``gamma ** (H - 1 - t)``.
            1 disables it.
        beta: Bradley-Terry rationality (> 0) of a stochastic teacher, or None for a deterministic teacher.

    Example:
        >>> cfg = TeacherConfig(eps_mistake=0.3)
        >>> cfg.name
        'mistake0.3'
        >>> TeacherConfig.parse("myopic0.9_mistake0.1") == TeacherConfig(eps_mistake=0.1, gamma=0.9)
        True
    """

    eps_mistake: float = 0.0
    eps_equal: float = 0.0
    eps_skip: float = 0.0
    gamma: float = 1.0
    beta: float | None = None

    def __post_init__(self) -> None:
        """Validate the fields and store them as floats.

        Raises:
            ValueError: If a value is not a finite real number in its allowed range.
        """
        for name in ("eps_mistake", "eps_equal", "eps_skip"):
            value = _as_float(name, getattr(self, name), "in [0, 1]")
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        gamma = _as_float("gamma", self.gamma, "in (0, 1]")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        object.__setattr__(self, "gamma", gamma)
        if self.beta is not None:
            beta = _as_float("beta", self.beta, "> 0 (or None)")
            if not beta > 0.0:
                raise ValueError(f"beta must be > 0 (or None for a rational teacher), got {self.beta!r}")
            object.__setattr__(self, "beta", beta)

    @property
    def name(self) -> str:
        """Canonical spec string, with components in application order; ``'oracle'`` when nothing is set.

        ``TeacherConfig.parse(cfg.name) == cfg`` holds for every config.

        Example:
            >>> TeacherConfig(eps_mistake=0.1, eps_skip=0.1).name
            'skip0.1_mistake0.1'
            >>> TeacherConfig().name
            'oracle'
        """
        parts = []
        for component, field_name in _COMPONENTS.items():
            value = getattr(self, field_name)
            if value != _NEUTRAL[field_name]:
                parts.append(f"{component}{_format_number(value)}")
        return "_".join(parts) if parts else "oracle"

    @classmethod
    def parse(cls, spec: str) -> TeacherConfig:
        """Build a config from a teacher spec string such as ``'mistake0.1_skip0.1'``.

        Components may appear in any order; each at most once. ``'oracle'`` stands alone.

        Args:
            spec: The spec string (see the module docstring for the grammar).

        Returns:
            The parsed configuration.

        Raises:
            ValueError: On an empty spec, an unknown or repeated component, a missing or garbled number,
                ``oracle`` combined with other components, or a value outside its allowed range. The message
                names the offending token and lists the allowed forms.

        Example:
            >>> TeacherConfig.parse("mistake0.3")
            TeacherConfig(eps_mistake=0.3, eps_equal=0.0, eps_skip=0.0, gamma=1.0, beta=None)
            >>> TeacherConfig.parse("myopic0.9_stochastic1").name
            'myopic0.9_stochastic1'
        """
        if not isinstance(spec, str):
            raise ValueError(f"teacher spec must be a str, got {spec!r}; {_ALLOWED_FORMS}")
        if spec == "":
            raise ValueError(f"empty teacher spec ''; {_ALLOWED_FORMS}")
        if spec == "oracle":
            return cls()
        values: dict[str, float] = {}
        for token in spec.split("_"):
            where = f"in teacher spec {spec!r}"
            if token == "":
                raise ValueError(f"empty component '' {where} (stray '_'); {_ALLOWED_FORMS}")
            number = token.lstrip(string.ascii_lowercase)
            component = token[: len(token) - len(number)]
            if component == "oracle":
                raise ValueError(
                    f"'oracle' cannot be combined with other components: {token!r} {where}; {_ALLOWED_FORMS}"
                )
            if component not in _COMPONENTS:
                raise ValueError(f"unknown teacher component {token!r} {where}; {_ALLOWED_FORMS}")
            if number == "":
                raise ValueError(
                    f"missing number after {component!r} in component {token!r} {where}; {_ALLOWED_FORMS}"
                )
            if not _NUMBER_RE.fullmatch(number):
                raise ValueError(
                    f"garbled number {number!r} in component {token!r} {where}; {_ALLOWED_FORMS}"
                )
            field_name = _COMPONENTS[component]
            if field_name in values:
                raise ValueError(f"component {component!r} repeated ({token!r}) {where}; {_ALLOWED_FORMS}")
            values[field_name] = float(number)
        try:
            return cls(**values)
        except ValueError as err:
            raise ValueError(f"invalid value in teacher spec {spec!r}: {err}; {_ALLOWED_FORMS}") from err

    def to_dict(self) -> dict[str, float | None]:
        """Return the fields as a plain dict (JSON-friendly), the inverse of ``TeacherConfig(**d)``.

        Example:
            >>> TeacherConfig(gamma=0.9).to_dict()["gamma"]
            0.9
        """
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: Teacher names registered as environment ids: the oracle, the mistake grid 0.05..0.5 in steps of 0.05,
#: and the four other B-Pref teachers at their paper settings.
PAPER_TEACHER_GRID: tuple[str, ...] = (
    "oracle",
    *(f"mistake{round(0.05 * k, 2):g}" for k in range(1, 11)),
    "equal0.1",
    "skip0.1",
    "myopic0.9",
    "stochastic1",
)
