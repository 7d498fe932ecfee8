"""Reading a cell's ``record.json`` back, checked: an empty, cut or foreign record is never "finished".

A record is written once, atomically, when its cell ends (:func:`pbrl_envs.benchmark.cell.write_json`);
a disk that filled up, a copy that was cut short or a hand edit can still leave one that is not a record.
:func:`record_problem` says what is wrong with one (``None`` for a good record): ``pbrl-bench status``
lists such cells as ``invalid``, a rerun runs them again, and ``pbrl-bench report`` leaves them out,
naming each file.

Example:
    >>> record_problem({"status": "finished"})
    "no 'cell'"
    >>> record_problem([1, 2])
    'not a JSON object but a list'
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

_NUMBER = "a number"
_NUMBER_OR_NULL = "a number or null"


def _is(kind: str) -> Callable[[Any], bool]:
    checks: dict[str, Callable[[Any], bool]] = {
        "an int": lambda v: isinstance(v, int) and not isinstance(v, bool),
        _NUMBER: lambda v: isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v),
        _NUMBER_OR_NULL: lambda v: v is None or checks[_NUMBER](v),
        "a string": lambda v: isinstance(v, str),
        "true or false": lambda v: isinstance(v, bool),
        "an object": lambda v: isinstance(v, Mapping),
    }
    return checks[kind]


FIELDS: dict[str, str] = {
    "cell": "an object",
    "status": "a string",
    "pbrl": "true or false",
    "metric": "a string",
    "final": _NUMBER_OR_NULL,
    "steps": "an int",
    "feedback_used": "an int",
    "feedback_budget": "an int",
    "task": "a string",
    "teacher": "a string",
    "eps_mistake": _NUMBER,
    "episode_length": "an int",
    "plan": "an object",
    "protocol": "an object",
    "environment": "an object",
}
"""The fields every record holds and the report reads, with their JSON type."""

NESTED: dict[str, dict[str, str]] = {
    "cell": {"algo": "a string", "env_id": "a string", "seed": "an int"},
    "plan": {"preset": "a string"},
    "protocol": {"eval_every": "an int", "eval_episodes": "an int"},
}
"""Fields inside the nested objects."""


HELDOUT_ROW: dict[str, str] = {
    "session": "an int",
    "step": "an int",
    "end": "true or false",
    "pairs": "an int",
    "agreement": _NUMBER_OR_NULL,
    "clear_pairs": "an int",
    "agreement_clear": _NUMBER_OR_NULL,
    "saturated": _NUMBER_OR_NULL,
}
"""The fields of each row of a record's ``heldout`` (:class:`pbrl_envs.benchmark.heldout.HeldOutRow`)."""


def heldout_problem(rows: Any) -> str | None:
    """What is wrong with a record's ``heldout`` rows (``None``: a list of good rows, or no rows at all).

    ``None`` (an algorithm without a learned reward, or a record from before the runner measured it) is
    good; so is a list of objects with :data:`HELDOUT_ROW`'s fields.

    Example:
        >>> heldout_problem(None), heldout_problem([])
        (None, None)
        >>> heldout_problem([{"session": 1, "step": 266, "end": False, "pairs": "1000"}])
        "row 0: 'pairs' is '1000', not an int"
    """
    if rows is None:
        return None
    if not isinstance(rows, list):
        return f"{rows!r} is not a list of rows or null"
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping):
            return f"row {i} is {row!r}, not an object"
        if (problem := _schema_problem(row, HELDOUT_ROW, f"row {i} has ", f"row {i}: ")) is not None:
            return problem
    return None


def _schema_problem(
    mapping: Mapping[str, Any], schema: Mapping[str, str], missing: str = "", wrong: str = ""
) -> str | None:
    """The first field of ``schema`` that ``mapping`` lacks, or holds a value of another kind, in words."""
    for name, kind in schema.items():
        if name not in mapping:
            return f"{missing}no {name!r}"
        if not _is(kind)(mapping[name]):
            return f"{wrong}{name!r} is {mapping[name]!r}, not {kind}"
    return None


def record_problem(record: Any, cell: Mapping[str, Any] | None = None) -> str | None:
    """What is wrong with ``record`` as a finished cell's record (of ``cell``, if given), or ``None``."""
    if not isinstance(record, Mapping):
        return f"not a JSON object but a {type(record).__name__}"
    if (problem := _schema_problem(record, FIELDS)) is not None:
        return problem
    for outer, inner in NESTED.items():
        for name, kind in inner.items():
            value = record[outer].get(name)
            if not _is(kind)(value):
                return f"'{outer}.{name}' is {value!r}, not {kind}"
    if record["status"] != "finished":
        return f"status is {record['status']!r}, not 'finished'"
    curve = record.get("curve")
    if not isinstance(curve, list) or not curve:
        return "'curve' is not a non-empty list of evaluations"
    for point in curve:
        if not (isinstance(point, Mapping) and _is("an int")(point.get("step"))):
            return f"'curve' holds {point!r}, not {{'step': int, 'value': number or null}}"
        if not _is(_NUMBER_OR_NULL)(point.get("value")):
            return f"'curve' holds {point!r}, not {{'step': int, 'value': number or null}}"
    problem = heldout_problem(record.get("heldout"))
    if problem is not None:
        return f"'heldout': {problem}"
    if cell is not None:
        mine = {k: record["cell"][k] for k in ("algo", "env_id", "seed")}
        theirs = {k: cell[k] for k in ("algo", "env_id", "seed")}
        if mine != theirs:
            return f"it is the record of another cell ({mine})"
    return None


def read_record(
    path: Path, cell: Mapping[str, Any] | None = None,
    check: Callable[[Any, Mapping[str, Any] | None], str | None] | None = None,
) -> tuple[dict[str, Any] | None, str | None]:  # fmt: skip
    """``(record, None)`` for a good record file, ``(None, what is wrong)`` otherwise.

    ``check`` says what is wrong with a parsed record (default :func:`record_problem`; the reward-learning
    track passes its own, :func:`pbrl_envs.reward_track.records.record_problem`).
    """
    try:
        record = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as error:
        return None, f"cannot be read ({error})"
    except json.JSONDecodeError as error:
        return None, "empty" if not path.read_bytes().strip() else f"not JSON ({error})"
    problem = (check or record_problem)(record, cell)
    return (None, problem) if problem is not None else (record, None)
