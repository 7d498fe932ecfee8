"""The report's sections that set the final scores beside references: the true-reward bound, the paper.

- each PbRL algorithm's final score as a share of the true-reward upper bound (``sac``) of its task at
  the same step, beside the bound's untrained start (its step-0 evaluation: a bound not above it marks
  a task whose row measures a floor);
- the paper's numbers next to ours for the cells it reports (:mod:`pbrl_envs.benchmark.paper`), and ours
  pooled over a task's mistake-teacher cells next to its main table, with the difference in scale
  spelled out.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pbrl_envs.benchmark.markdown import mean_std, plural, section
from pbrl_envs.benchmark.paper import (
    MAIN_TABLE_ERROR_RATES,
    paper_average,
    paper_result,
)


def value_at(record: Mapping[str, Any], step: int) -> float | None:
    """A record's evaluation at ``step`` (its last one at or before it), or ``None`` if it has none.

    Example:
        >>> value_at({"curve": [{"step": 0, "value": 1.0}, {"step": 10, "value": 5.0}]}, 12)
        5.0
    """
    before = [p["value"] for p in record["curve"] if p["step"] <= step]
    return float(before[-1]) if before else None


def upper_bound_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """Each PbRL cell group's final score as a share of its task's true-reward runs at the same step."""
    upper = {}  # task -> (algo, runs) of the first algorithm that trains on the true reward
    for (_, algo), runs in groups.items():
        if not runs[0]["pbrl"]:
            upper.setdefault(runs[0]["task"], (algo, runs))
    rows = []
    for env in envs:
        for algo in algos:
            runs = groups.get((env, algo), [])
            if not runs or not runs[0]["pbrl"] or runs[0]["task"] not in upper:
                continue
            name, bound = upper[runs[0]["task"]]
            step = max(p["step"] for p in runs[0]["curve"])
            values = [v for v in (value_at(r, step) for r in bound) if v is not None]
            if not values:
                continue
            ours, mean = float(np.mean([r["final"] for r in runs])), float(np.mean(values))
            share = f"{ours / mean:.0%}" if mean > 0 else "–"
            start = [v for v in (value_at(r, 0) for r in bound) if v is not None]
            untrained = f"{np.mean(start):.1f}" if start else "–"
            rows.append(f"| {env} | {algo} | {ours:.1f} | {name} {mean_std(values)} (n={len(values)}) at "
                        f"{step:,} | {untrained} | {share} |")  # fmt: skip
    return section(
        "Against the upper bound: the true reward at the same step",
        "Each PbRL algorithm's final score (mean over seeds) as a share of its task's true-reward runs "
        "(`sac`: the same agent on the hidden reward, any teacher id of the task) evaluated at the PbRL "
        "runs' last step (a longer true-reward run is read off its curve there). `at step 0` is the "
        "bound's own first evaluation, the untrained policy (mean over its runs): a bound not clearly "
        "above it has not learned the task at this scale, and that task's row measures a floor.",
        ["env", "algo", "final", "upper bound", "at step 0", "share"], rows,
    )  # fmt: skip


def paper_table(groups: Mapping) -> list[str]:
    """Ours next to the paper's result for each cell group the paper reports (algorithm, task, teacher)."""
    rows = []
    for (env, algo), runs in groups.items():
        found = paper_result(algo, runs[0]["task"], runs[0]["teacher"])
        if found is None:
            continue
        ours = (f"{mean_std([r['final'] for r in runs])} ({plural(len(runs), 'seed')}, "
                f"preset {runs[0]['plan']['preset']}, {runs[0]['steps']:,} steps)")  # fmt: skip
        volume = "" if found.labels is None else f", {found.labels:,} labels"
        paper = f"{found.mean:g} ± {found.std:g} ({found.runs} runs, {found.table}{volume})"
        rows.append(f"| {env} | {algo} | {ours} | {paper} |")
    runs = [r for (_, algo), rs in groups.items() for r in rs if paper_result(algo, r["task"], r["teacher"])]
    return section(
        "Next to the paper",
        "Not the same scale: the paper trains 2x1024 SAC networks (3x256 on Meta-World), batch 1024 "
        f"(512), for 500k-1M env steps; ours: {_our_scale(runs)}, with the label budget of each run's "
        "protocol scaled to its steps (see the labels table). Expect lower returns; compare the "
        "ordering. "
        "Meta-World tasks are v3 here and v2 in the paper (v3 changed some rewards and dynamics).",
        ["env", "algo", "ours", "paper"], sorted(rows),
    )  # fmt: skip


def _our_scale(runs: Sequence[Mapping[str, Any]]) -> str:
    """The preset, steps and SAC sizes of ``runs``, from their records (each distinct one, joined by "; ")."""
    scales = []
    for r in runs:
        sac = (r.get("resolved_config") or {}).get("sac") or {}
        sizes = f", SAC {list(sac['net_arch'])}, batch {sac['batch_size']}" if "net_arch" in sac else ""
        steps = r.get("total_steps", r["steps"])
        scales.append(f"a `{r['plan']['preset']}`-preset run of {steps:,} env steps{sizes}")
    return "; ".join(dict.fromkeys(scales))


def paper_average_table(groups: Mapping) -> list[str]:
    """Ours pooled over a task's mistake-teacher cells, next to the paper's main table (SURF, RUNE, MRN)."""
    pooled: dict[tuple[str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for (_, algo), runs in groups.items():
        if runs[0]["teacher"].startswith("mistake"):
            pooled[(runs[0]["task"], algo)].extend(runs)
    rows = []
    for (task, algo), runs in sorted(pooled.items()):
        found = paper_average(algo, task)
        if found is None:
            continue
        teachers = sorted({r["teacher"].removeprefix("mistake") for r in runs}, key=float)
        pooled_runs = plural(len(runs), "run")
        ours = f"{mean_std([r['final'] for r in runs])} ({pooled_runs}; eps {', '.join(teachers)})"
        rows.append(f"| {task} | {algo} | {ours} | {found.mean:g} ± {found.std:g} ({found.runs} runs) |")
    rates = ", ".join(f"{e:g}" for e in MAIN_TABLE_ERROR_RATES)
    return section(
        "Next to the paper's main table",
        f"The paper's main table pools each algorithm's final results over five error rates ({rates}) "
        "of the mistake teacher, 10 runs each; ours pools the mistake-teacher cells of this sweep, whose "
        "error rates are listed. Only the ordering is comparable: the error rates and the scale (see "
        "above) differ.",
        ["task", "algo", "ours", "paper"], rows,
    )  # fmt: skip
