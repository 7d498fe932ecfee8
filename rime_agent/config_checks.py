"""The checks every config section runs on construction: each field's type, then its range.

A section (:mod:`rime_agent.config_pebble`, :mod:`rime_agent.config_rime`,
:mod:`rime_agent.config_baselines`) is a frozen dataclass that mixes in :class:`_Section` and names its
prefix and which of its numeric fields must be positive or in [0, 1]; every other number must be
non-negative. The messages name the option as the command line spells it (``section.field``).

Example:
    >>> _checked("reward.batch_size", 128, int)
    128
    >>> _checked("sac.gamma", 1, float)  # an int given for a float is stored as one
    1.0
    >>> _checked("sac.net_arch", [256, 256], tuple[int, ...] | None)
    (256, 256)
    >>> _checked("reward.loss", "hinge", Literal["ce", "mae"])
    Traceback (most recent call last):
    ...
    ValueError: reward.loss='hinge' is not allowed; allowed: ce, mae
"""

from __future__ import annotations

import math
import types
import typing
from dataclasses import fields
from typing import Any, ClassVar, Literal


class _Section:
    """Type and range checks shared by the config sections (a mixin, not a base with behaviour)."""

    section: ClassVar[str] = ""
    positive: ClassVar[tuple[str, ...]] = ()
    unit: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        """Check every field's type and range; store ints given for floats as floats.

        Raises:
            ValueError: Naming the field, the bad value and what is allowed.
        """
        hints = typing.get_type_hints(type(self))
        for f in fields(self):  # type: ignore[arg-type]
            value = _checked(f"{self.section}.{f.name}", getattr(self, f.name), hints[f.name])
            object.__setattr__(self, f.name, value)
            if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            name = f"{self.section}.{f.name}"
            alternative = " (or None for the default)" if "None" in str(hints[f.name]) else ""
            if f.name in self.positive and not value > 0:
                raise ValueError(f"{name} must be positive{alternative}, got {value!r}")
            if f.name in self.unit and not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
            if not value >= 0:
                raise ValueError(f"{name} must be non-negative{alternative}, got {value!r}")


def _checked(name: str, value: Any, hint: Any) -> Any:
    """``value`` if it matches the type ``hint`` (ints widened to float, lists to tuples), else raise."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if value is None:
        if type(None) in options:
            return None
        raise ValueError(f"{name} may not be None")
    for option in (o for o in options if o is not type(None)):
        if typing.get_origin(option) is Literal:
            if value in typing.get_args(option):
                return value
            raise ValueError(
                f"{name}={value!r} is not allowed; allowed: {', '.join(typing.get_args(option))}"
            )
        if option is bool and isinstance(value, bool):
            return value
        if option is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if option is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            return float(value)
        if option is str and isinstance(value, str):
            return value
        if typing.get_origin(option) is tuple and isinstance(value, (tuple, list)):
            if not value or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value):
                raise ValueError(f"{name} must be a non-empty list of positive ints, got {value!r}")
            return tuple(value)
    allowed = " or ".join(getattr(o, "__name__", str(o)) for o in options)
    raise ValueError(f"{name} must be {allowed}, got {value!r} ({type(value).__name__})")
