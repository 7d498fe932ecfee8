"""Reading a reward cell's ``record.json`` back, checked: a cut, edited or foreign record is never finished.

The reward track's twin of :mod:`pbrl_envs.benchmark.records` (whose :func:`read_record` reads the file
and whose type checks this module uses): :func:`record_problem` names the first field of a record that is
missing or of the wrong type or range; ``pbrl-bench reward status`` lists such cells as ``invalid``, a
rerun runs them again and the report leaves them out, naming each file.

Example:
    >>> record_problem({"track": "reward"})
    "no 'format'"
    >>> record_problem([1])
    'not a JSON object but a list'
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.records import _is, read_record
from pbrl_envs.reward_track.cells import RECORD_FORMAT, RewardCell

_SHARE = "a share in [0, 1] or null"
_CORRELATION = "a correlation in [-1, 1] or null"
_SECONDS = "a number >= 0"
_SECONDS_OR_NULL = "a number >= 0 or null"

FIELDS: dict[str, str] = {
    "track": "a string", "format": "a string", "cell": "an object", "status": "a string",
    "teacher": "a string", "eps_mistake": "a number", "teacher_seed": "an int", "pool": "an object",
    "labels": "an object", "metrics": "an object", "sessions": "a list", "seconds": "an object",
    "plan": "an object",
}  # fmt: skip
"""The top-level fields every record holds and the report reads, with their JSON type."""

NESTED: dict[str, dict[str, str]] = {
    "cell": {"learner": "a string", "task": "a string", "teacher": "a string", "seed": "an int"},
    "pool": {"id": "a string", "content_hash": "a string"},
    "labels": {"asked": "an int", "given": "an int", "skipped": "an int", "sessions": "an int"},
    "metrics": {
        "agreement": _SHARE, "agreement_clear": _SHARE, "heldout_pairs": "an int", "clear_pairs": "an int",
        "spearman": _CORRELATION, "detect_precision": _SHARE, "detect_recall": _SHARE, "flagged": _SHARE,
    },
    "seconds": {"total": _SECONDS, "per_session": _SECONDS_OR_NULL},
}  # fmt: skip
"""Fields inside the nested objects."""

SESSION: dict[str, str] = {"session": "an int", "labels": "an int", "seconds": _SECONDS, "agreement": _SHARE}
"""The fields of each of ``sessions``' rows."""


def _check(kind: str, value: Any) -> bool:
    """Whether ``value`` is of ``kind`` (this module's kinds, then :mod:`pbrl_envs.benchmark.records`')."""
    number = _is("a number")
    if kind == "a list":
        return isinstance(value, list)
    if kind == _SHARE:
        return value is None or (number(value) and 0.0 <= value <= 1.0)
    if kind == _CORRELATION:
        return value is None or (number(value) and -1.0 - 1e-9 <= value <= 1.0 + 1e-9)
    if kind in (_SECONDS, _SECONDS_OR_NULL):
        return (value is None and kind == _SECONDS_OR_NULL) or (number(value) and value >= 0)
    return _is(kind)(value)


def record_problem(record: Any, cell: Mapping[str, Any] | None = None) -> str | None:
    """What is wrong with ``record`` as a finished reward cell's record (of ``cell``, if given), or None."""
    if not isinstance(record, Mapping):
        return f"not a JSON object but a {type(record).__name__}"
    for name, kind in FIELDS.items():
        if name not in record:
            return f"no {name!r}"
        if not _check(kind, record[name]):
            return f"{name!r} is {record[name]!r}, not {kind}"
    if record["track"] != "reward" or record["format"] != RECORD_FORMAT:
        return f"track {record['track']!r}, format {record['format']!r}: not a {RECORD_FORMAT} record"
    if record["status"] != "finished":
        return f"status is {record['status']!r}, not 'finished'"
    for outer, inner in NESTED.items():
        for name, kind in inner.items():
            value = record[outer].get(name)
            if not _check(kind, value):
                return f"'{outer}.{name}' is {value!r}, not {kind}"
    if len(record["sessions"]) != record["labels"]["sessions"]:
        says = record["labels"]["sessions"]
        return f"'sessions' has {len(record['sessions'])} rows, 'labels.sessions' says {says}"
    for i, row in enumerate(record["sessions"]):
        if not isinstance(row, Mapping):
            return f"'sessions' row {i} is {row!r}, not an object"
        for name, kind in SESSION.items():
            if not _check(kind, row.get(name)):
                return f"'sessions' row {i}: {name!r} is {row.get(name)!r}, not {kind}"
    if cell is not None:
        mine = {k: record["cell"][k] for k in ("learner", "task", "teacher", "seed")}
        theirs = {k: cell[k] for k in ("learner", "task", "teacher", "seed")}
        if mine != theirs:
            return f"it is the record of another cell ({mine})"
    return None


def read_reward_record(path: Path, cell: Mapping[str, Any] | None = None) -> tuple[dict | None, str | None]:
    """``(record, None)`` for a good reward record file, ``(None, what is wrong)`` otherwise."""
    return read_record(path, cell, check=record_problem)


def cell_state(out: Path, cell: RewardCell) -> str:
    """``finished``, ``invalid`` (a ``record.json`` not a good record of it), ``failed`` or ``pending``."""
    folder = Path(out) / "cells" / cell.key
    if (folder / "record.json").exists():
        problem = read_reward_record(folder / "record.json", dataclasses.asdict(cell))[1]
        return "finished" if problem is None else "invalid"
    return "failed" if (folder / "error.json").exists() else "pending"


def read_records(out: str | Path) -> tuple[list[dict[str, Any]], dict[Path, str]]:
    """The good records of a reward sweep folder in folder-name order, and what is wrong with each other one.

    A record in a folder that is not its own cell's (a copy) is left out.
    """
    found, invalid = [], {}
    for path in sorted(Path(out).glob("cells/*/record.json")):
        record, problem = read_reward_record(path)
        if record is None:
            invalid[path] = str(problem)
        elif RewardCell(**record["cell"]).key != path.parent.name:
            invalid[path] = f"it is the record of another cell ({RewardCell(**record['cell']).key})"
        else:
            found.append(record)
    return found, invalid
