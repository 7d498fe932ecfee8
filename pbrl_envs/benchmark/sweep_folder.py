"""A sweep folder's files read back: ``sweep.json``, each cell's state, the good records.

What :class:`pbrl_envs.benchmark.sweep.Sweep` writes into its folder (see :mod:`pbrl_envs.benchmark.sweep`)
is read here without importing any algorithm; the names import from :mod:`pbrl_envs.benchmark.sweep` too.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.cell import Cell
from pbrl_envs.benchmark.records import read_record


def refuse_reward_sweep(out: str | Path) -> None:
    """A one-line ``ValueError`` if ``out`` holds a reward-track sweep (:mod:`pbrl_envs.reward_track`)."""
    definition = read_definition(out)
    if definition is not None and definition.get("track") == "reward":
        raise ValueError(f"{out} holds a reward-track sweep: see pbrl-bench reward status|report {out}")


RL_GRID = ("algos", "envs", "seeds", "plan")
"""The keys of an RL-track ``sweep.json`` (the reward track's: :data:`pbrl_envs.reward_track.sweep.GRID`)."""


def read_definition(out: str | Path, keys: Sequence[str] = ()) -> dict[str, Any] | None:
    """``out/sweep.json`` as a dict, or ``None`` where ``out`` holds none.

    Args:
        out: The sweep's folder.
        keys: Keys the definition must have (``plan`` a JSON object, the others lists).

    Raises:
        ValueError: The file is not a sweep definition (not JSON, not an object, a key missing or of the
            wrong type); one line naming the file.
    """
    path = Path(out) / "sweep.json"
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a sweep definition (not UTF-8 text)") from None
    try:
        definition = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not a sweep definition (not JSON: {error})") from None
    if not isinstance(definition, dict):
        raise ValueError(f"{path} is not a sweep definition ({_json_kind(definition)}, not a JSON object)")
    for key in keys:
        expected = {} if key == "plan" else []
        if not isinstance(definition.get(key), type(expected)):
            found = _json_kind(definition[key]) if key in definition else "missing"
            wanted = _json_kind(expected)
            raise ValueError(f"{path} is not a sweep definition (key {key!r} is {found}, expected {wanted})")
    return definition


def _json_kind(value: Any) -> str:
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", int: "a number",
             float: "a number"}  # fmt: skip
    return names.get(type(value), "null")


def cell_state(out: Path, cell: Cell) -> str:
    """``finished``, ``invalid``, ``failed`` or ``pending``, from the files in the cell's folder.

    ``invalid``: a ``record.json`` that is not a good record of this cell (empty, cut, edited:
    :func:`pbrl_envs.benchmark.records.record_problem`); such a cell is run again.
    """
    folder = _cell_dir(out, cell)
    if (folder / "record.json").exists():
        problem = read_record(folder / "record.json", dataclasses.asdict(cell))[1]
        return "finished" if problem is None else "invalid"
    return "failed" if (folder / "error.json").exists() else "pending"


def read_records(out: str | Path) -> tuple[list[dict[str, Any]], dict[Path, str]]:
    """The good records of a sweep folder in folder-name order, and what is wrong with each other one.

    A record found in two folders (a copy) counts once, from its own cell's folder.
    """
    found, invalid = {}, {}
    for path in sorted(Path(out).glob("cells/*/record.json")):
        record, problem = read_record(path)
        if record is None:
            invalid[path] = str(problem)
        else:
            found[path] = record
    keys = {path: Cell(**record["cell"]).key for path, record in found.items()}
    for path, key in keys.items():
        if list(keys.values()).count(key) > 1 and path.parent.name != key:
            invalid[path] = f"it is a copy of the record of another cell ({key})"
            del found[path]
    return list(found.values()), dict(sorted(invalid.items()))


def load_records(out: str | Path) -> list[dict[str, Any]]:
    """Every finished cell's good record in a sweep folder, in folder-name order (:func:`read_records`)."""
    return read_records(out)[0]


def _cell_dir(out: Path, cell: Cell) -> Path:
    return out / "cells" / cell.key
