"""The report's fairness sections: the checks in words, and the labels of every cell.

A comparison is at equal feedback where, on each env, the PbRL algorithms' labels charged (mean over seeds)
are within :data:`BUDGET_TOLERANCE` of each other; :func:`unequal_budgets` names the envs where they are
not, and every table marks those with :data:`UNEQUAL`. The checks also flag a cell whose algorithm took
more or fewer steps than asked, labels asked beyond the budget, and cells of one env and seed that met
different teacher seeds. The labels table shows budget, charged, asked, skipped and refused (mean over
seeds). Each section takes the report's records grouped by ``(env id, algo)`` and returns Markdown lines.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

BUDGET_TOLERANCE = 0.05
"""Two algorithms' labels on an env "differ" when the smaller mean is below ``1 - BUDGET_TOLERANCE`` times
the larger (means over seeds of the labels charged)."""

UNEQUAL = "‡"
"""The mark of an env, or a comparison, whose PbRL algorithms' budgets differ."""


def labels(record: Mapping[str, Any]) -> dict[str, int | None]:
    """A record's ``budget``, ``charged``, ``asked``, ``skipped`` and ``refused`` labels.

    A record written before the runner counted them has ``None`` for the counts it lacks.
    """
    found = record.get("labels")
    if found:
        return dict(found)
    old = {"budget": record.get("feedback_budget"), "charged": record.get("feedback_used")}
    return {**old, "asked": None, "skipped": None, "refused": None}


def pbrl_algos(groups: Mapping, algos: Sequence[str]) -> list[str]:
    """The algorithms every run of which learned from labels (not ``sac``)."""
    return [a for a in algos if all(r["pbrl"] for (e, b), rs in groups.items() if b == a for r in rs)]


def unequal_budgets(
    groups: Mapping, envs: Sequence[str], algos: Sequence[str]
) -> dict[str, dict[str, float]]:
    """The envs whose PbRL algorithms' labels differ, with each algorithm's mean labels charged.

    Differ: the smallest mean is more than :data:`BUDGET_TOLERANCE` below the largest.

    Example:
        >>> run = {"pbrl": True, "feedback_used": 100, "feedback_budget": 100}
        >>> groups = {("E", "a"): [run], ("E", "b"): [{**run, "feedback_used": 94}]}
        >>> unequal_budgets(groups, ["E"], ["a", "b"])
        {'E': {'a': 100.0, 'b': 94.0}}
        >>> unequal_budgets({**groups, ("E", "b"): [{**run, "feedback_used": 96}]}, ["E"], ["a", "b"])
        {}
    """
    out = {}
    for env in envs:
        used = {
            a: float(np.mean([labels(r)["charged"] or 0 for r in groups[env, a]]))
            for a in pbrl_algos(groups, algos) if (env, a) in groups
        }  # fmt: skip
        if len(used) > 1 and min(used.values()) < (1 - BUDGET_TOLERANCE) * max(used.values()):
            out[env] = used
    return out


def budgets_differ(unequal: Mapping[str, Mapping[str, float]], envs: Sequence[str], x: str, y: str) -> bool:
    """Whether ``x`` and ``y`` themselves are more than the tolerance apart on one of ``envs``."""
    for env in envs:
        used = unequal.get(env, {})
        if x in used and y in used and min(used[x], used[y]) < (1 - BUDGET_TOLERANCE) * max(used[x], used[y]):
            return True
    return False


def fairness_checks(
    groups: Mapping, envs: Sequence[str], algos: Sequence[str], unequal: Mapping
) -> list[str]:
    """The fairness checks, in words."""
    lines = []
    for env, used in unequal.items():
        listed = ", ".join(f"{a} {n:,.0f}" for a, n in used.items())
        lines.append(
            f"- {UNEQUAL} **Unequal budgets on {env}**: the labels charged (mean over seeds) are {listed}, "
            f"more than {BUDGET_TOLERANCE:.0%} apart. These algorithms' results on this env are not a "
            "comparison at equal feedback; the tables mark it with " + UNEQUAL + "."
        )
    compared = [e for e in envs if sum((e, a) in groups for a in pbrl_algos(groups, algos)) > 1]
    if compared and not unequal:
        lines.append(
            f"- Every compared cell used the same budget: on each env, the PbRL algorithms' labels charged "
            f"are within {BUDGET_TOLERANCE:.0%} of each other (see the labels table)."
        )
    lines += _teacher_seed_checks(groups, algos)
    for (env, algo), runs in groups.items():
        off = [r for r in runs if r.get("total_steps") is not None and r["steps"] != r["total_steps"]]
        if off:
            taken = ", ".join(f"seed {r['cell']['seed']}: {r['steps']:,}" for r in off)
            lines.append(
                f"- **Steps**: {algo} on {env} took other than the {off[0]['total_steps']:,} env steps asked "
                f"({taken}); its curve and final score are at the steps it took (on-policy learners round up "
                "to whole rollouts)."
            )
        refused = sum(labels(r)["refused"] or 0 for r in runs)
        if refused:
            lines.append(
                f"- **Refused labels**: {algo} on {env} asked {refused:,} labels beyond its budget over "
                f"{len(runs)} seed(s); the env refused them (not charged)."
            )
    return ["## Fairness checks", "", *lines, ""] if lines else []


def _teacher_seed_checks(groups: Mapping, algos: Sequence[str]) -> list[str]:
    """Flag a cell row (env, seed) whose PbRL algorithms met different teacher seeds (e.g. mixed commits)."""
    seeds: dict[tuple[str, int], dict[str, Any]] = defaultdict(dict)
    for algo in pbrl_algos(groups, algos):
        for (env, b), runs in groups.items():
            for r in runs if b == algo else ():
                seeds[(env, r["cell"]["seed"])][algo] = r.get("teacher_seed")
    lines = []
    for (env, seed), found in sorted(seeds.items()):
        if len(set(found.values())) > 1:
            listed = ", ".join(f"{a} {'unrecorded' if t is None else t}" for a, t in found.items())
            lines.append(
                f"- **Teacher noise**: on {env}, seed {seed}, the algorithms met different teacher seeds "
                f"({listed}): their labels' noise differs (cells from runners of different versions?)."
            )
    return lines


def labels_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """Labels per env and algorithm: the mean over seeds of each count (a range where seeds differ)."""
    keys = ("budget", "charged", "asked", "skipped", "refused")
    rows = []
    for env in envs:
        for algo in algos:
            runs = groups.get((env, algo), [])
            if not runs:
                continue
            cells = [_count([labels(r)[k] for r in runs]) for k in keys]
            name = algo if runs[0]["pbrl"] else f"{algo} †"
            rows.append(f"| {env} | {name} | {len(runs)} | " + " | ".join(cells) + " |")
    return ["## Labels per cell (mean over seeds)", "",
            "Budget: what the env allowed (the run's scaled protocol); charged: every answered pair, skipped "
            "ones included; asked: charged + refused; skipped: answered without a label; refused: asked "
            "beyond the budget, not charged. – where a record predates the count.", "",
            "| env | algo | seeds | budget | charged | asked | skipped | refused |",
            "|---|---|---|---|---|---|---|---|", *rows, ""]  # fmt: skip


def _count(values: Sequence[int | None]) -> str:
    if any(v is None for v in values):
        return "–"
    low, high = min(values), max(values)
    return f"{low:,}" if low == high else f"{np.mean(values):,.1f} ({low:,}–{high:,})"
