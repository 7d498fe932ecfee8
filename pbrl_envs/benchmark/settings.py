"""The type and range of every ``pbrl-bench run`` setting, checked before anything runs.

A sweep file (TOML) and the command line give the same settings; :func:`check_settings` refuses a value of
the wrong type or out of range with one line naming the field and what it allows, so that ``workers = 0``,
``steps = true`` (TOML's booleans are not numbers here), ``steps = "100"`` or ``device = "gpu"`` stop the
sweep before it starts instead of running with a silently changed value or failing deep inside a cell.

Example:
    >>> check_settings({"workers": 2, "steps": 1000, "device": "cuda:1"}, "sweep.toml")
    >>> check_settings({"workers": 0}, "sweep.toml")
    Traceback (most recent call last):
    ...
    ValueError: sweep.toml: workers must be an int >= 1, got 0
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Mapping
from typing import Any

DEVICE_PATTERN = re.compile(r"cpu|auto|mps|cuda(:[0-9]+)?")
"""Torch devices a cell may be given."""


def int_at_least(low: int) -> Callable[[Any], str | None]:
    """A check of an int ``>= low`` (a bool is not one): ``None`` if the value is one, else what is allowed.

    Example:
        >>> int_at_least(1)(0), int_at_least(1)(True), int_at_least(1)(3)
        ('an int >= 1', 'an int >= 1', None)
    """

    def check(value: Any) -> str | None:
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
        return None if ok else f"an int >= {low}"

    return check


def _number(low: float, strict: bool) -> Callable[[Any], str | None]:
    def check(value: Any) -> str | None:
        number = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        ok = number and (value > low if strict else value >= low)
        return None if ok else f"a number {'>' if strict else '>='} {low:g}"

    return check


def _text(value: Any) -> str | None:
    ok = isinstance(value, str | os.PathLike) and str(value).strip()
    return None if ok else "a non-empty string"


def _names(value: Any) -> str | None:
    ok = isinstance(value, list) and value and all(isinstance(v, str) and v.strip() for v in value)
    return None if ok else "a non-empty list of names (or one comma-separated string)"


def _seeds(value: Any) -> str | None:
    from pbrl_envs.benchmark.sweep import parse_seeds

    try:
        parse_seeds(value)
    except ValueError:
        return "a range such as '0-4', a list such as '0,2,7' or [0, 2, 7], of non-negative ints"
    return None


def _choice(*allowed: str) -> Callable[[Any], str | None]:
    def check(value: Any) -> str | None:
        return None if isinstance(value, str) and value in allowed else f"one of {', '.join(allowed)}"

    return check


def _device(value: Any) -> str | None:
    ok = isinstance(value, str) and DEVICE_PATTERN.fullmatch(value)
    return None if ok else "a torch device: cpu, cuda, cuda:N, mps or auto"


def _table(value: Any) -> str | None:
    ok = isinstance(value, Mapping) and all(isinstance(k, str) for k in value)
    return None if ok else "a table of keyword arguments"


def _overrides(value: Any) -> str | None:
    ok = isinstance(value, Mapping) and all(isinstance(v, Mapping) for v in value.values())
    return None if ok else "a table of tables, [overrides.ALGO] with KEY = VALUE lines"


def _checks() -> dict[str, Callable[[Any], str | None]]:
    from pbrl_envs.benchmark.cell import PRESET_SCHEDULES
    from pbrl_envs.benchmark.sweep import BACKENDS

    return {
        "algos": _names,
        "envs": _names,
        "seeds": _seeds,
        "preset": _choice(*PRESET_SCHEDULES),
        "steps": int_at_least(1),
        "eval_every": int_at_least(0),
        "eval_episodes": int_at_least(1),
        "heldout_pairs": int_at_least(0),
        "out": _text,
        "backend": _choice(*BACKENDS),
        "workers": int_at_least(1),
        "threads": int_at_least(1),
        "device": _device,
        "ray_address": _text,
        "cpus_per_cell": _number(0, strict=True),
        "gpus_per_cell": _number(0, strict=False),
        "env_kwargs": _table,
        "overrides": _overrides,
    }


def check_settings(settings: Mapping[str, Any], source: str | None = None) -> None:
    """Refuse the first setting of a wrong type or out of range (fields this module does not know pass).

    Args:
        settings: Settings by field name, as in a sweep file.
        source: Where they come from (the sweep file), named in the error; ``None``: the command line,
            where the field is named as its option (``--eval-every``).

    Raises:
        ValueError: ``{source}: {field} must be {what is allowed}, got {value!r}``.
    """
    checks = _checks()
    for name, value in settings.items():
        check = checks.get(name)
        allowed = None if check is None else check(value)
        if allowed is not None:
            field = f"{source}: {name}" if source is not None else f"--{name.replace('_', '-')}"
            raise ValueError(f"{field} must be {allowed}, got {value!r}")
