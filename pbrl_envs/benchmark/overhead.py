"""The report's agent-overhead section: a PbRL agent's wall-clock against SAC's on the true reward.

The measurements come from ``benchmarks/agent_overhead.py --out FILE`` (a RIME-pipeline run and SB3 SAC on
the true reward, the same preset's networks and steps, side by side with ``--parallel``), one JSON file
each; a report takes them with ``pbrl-bench report DIR --overhead [TAG=]FILE`` (repeatable: before and
after a change).

Example:
    >>> row = overhead_row("after", {"env": "PbRL/Walker-walk-mistake0.3-v0", "algo": "rime",
    ...     "steps": 120000, "sac_seconds": 1000.0, "rime_seconds": 1300.0,
    ...     "parts_seconds": {"sac_updates": 900.0, "reward_training": 250.0, "knn": 50.0}})
    >>> row.split(" | ")[4:7]
    ['1000', '1300', '**1.300** (over 1.25)']
    >>> row.split(" | ")[7]
    'sac_updates 900 (69%), reward_training 250 (19%), knn 50 (4%) |'
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.markdown import section

OVERHEAD_TARGET = 1.25
"""The most an agent's run may cost against SAC's on the true reward (wall-clock ratio, same steps)."""

_FIELDS: dict[str, type | tuple[type, ...]] = {
    "env": str, "algo": str, "steps": int, "sac_seconds": (int, float), "rime_seconds": (int, float),
}  # fmt: skip
_PARTS_SHOWN = 4


def read_overhead(path: str | Path) -> dict[str, Any]:
    """The measurement in ``path`` (an ``agent_overhead.py --out`` file), its fields checked.

    Raises:
        FileNotFoundError: If there is no such file.
        ValueError: If it is not JSON, or a field is missing or of the wrong type, or a time is not positive.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such overhead file (give FILE or TAG=FILE)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not JSON ({error.msg}); give an agent_overhead.py --out file") from None
    if not isinstance(data, dict):
        found = type(data).__name__
        raise ValueError(f"{path} holds a {found}; an agent_overhead.py --out file holds an object")
    for field, kind in _FIELDS.items():
        value = data.get(field)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ValueError(f"{path}: field {field!r} is {value!r}; an agent_overhead.py --out file has it")
    for field in ("sac_seconds", "rime_seconds"):
        if not (math.isfinite(data[field]) and data[field] > 0):
            raise ValueError(f"{path}: {field} is {data[field]!r}; it must be a positive number of seconds")
    parts = data.get("parts_seconds", {})
    if not isinstance(parts, dict) or not all(isinstance(v, (int, float)) for v in parts.values()):
        raise ValueError(f"{path}: parts_seconds is {parts!r}; it must map part names to seconds")
    return data


def overhead_row(name: str, data: Mapping[str, Any]) -> str:
    """One table row: the run, its env, algorithm and steps, both times, the ratio, the largest parts."""
    ratio = data["rime_seconds"] / data["sac_seconds"]
    verdict = f"**{ratio:.3f}** (over {OVERHEAD_TARGET})" if ratio > OVERHEAD_TARGET else f"{ratio:.3f}"
    parts = sorted(data.get("parts_seconds", {}).items(), key=lambda item: -item[1])[:_PARTS_SHOWN]
    shares = ", ".join(f"{part} {s:.0f} ({100 * s / data['rime_seconds']:.0f}%)" for part, s in parts)
    cells = [name, data["env"], data["algo"], f"{data['steps']:,}", f"{data['sac_seconds']:.0f}",
             f"{data['rime_seconds']:.0f}", verdict, shares or "–"]  # fmt: skip
    return "| " + " | ".join(cells) + " |"


def overhead_table(measurements: Sequence[tuple[str, Mapping[str, Any]]]) -> list[str]:
    """The report section of ``(name, measurement)`` pairs (nothing without any)."""
    note = (
        "Wall-clock seconds of an agent's run and of SB3 SAC on the true reward with the same preset's "
        "networks and steps (`benchmarks/agent_overhead.py`, side by side with `--parallel`); the target is "
        f"a ratio of at most {OVERHEAD_TARGET}. The largest parts of the agent's run follow, with their "
        "share of it."
    )
    columns = ["run", "env", "algo", "steps", "SAC (s)", "agent (s)", "ratio", "largest parts (s)"]
    rows = [overhead_row(name, data) for name, data in measurements]
    return section("Agent overhead against SAC", note, columns, rows)
