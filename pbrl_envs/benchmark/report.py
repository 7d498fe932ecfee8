"""``pbrl-bench report DIR``: a Markdown report and PNG figures from a sweep's result records.

What it holds:

- final performance per env and algorithm, mean ± std over seeds (as the paper reports it);
- IQM with a 95% stratified-bootstrap interval, per env and, where every env's metric has a known scale
  (DMControl returns / episode length, success rates / 100), aggregated over the envs;
- the probability of improvement between every pair of PbRL algorithms, with its interval (rliable's
  definitions, :mod:`pbrl_envs.benchmark.stats`);
- the denoising diagnostics of the algorithms that report them (mean over sessions and seeds);
- the paper's numbers next to ours for the cells it reports, with the difference in scale spelled out;
- ``curves.png`` (a row per task, a column per teacher, laid out like the paper's figures) and
  ``final_vs_error_rate.png``.

``sac`` (or any algorithm that trains on the true reward) is marked "not PbRL" everywhere.
"""

from __future__ import annotations

import itertools
import json
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.benchmark.paper import MAIN_TABLE_ERROR_RATES, paper_average, paper_result
from pbrl_envs.benchmark.stats import (
    iqm,
    mean_and_std,
    probability_of_improvement_interval,
    stratified_bootstrap,
)
from pbrl_envs.benchmark.sweep import read_records
from pbrl_envs.evaluation import is_success_metric

_DIAGNOSTICS = ("trusted_frac", "flipped_frac", "trust_precision", "trust_recall", "flip_accuracy",
                "rational_agreement", "tau_lower")  # fmt: skip


def _group(records: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], list[Mapping[str, Any]]]:
    """Records by (env id, algo), each list ordered by seed."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for record in sorted(records, key=lambda r: r["cell"]["seed"]):
        groups[(record["cell"]["env_id"], record["cell"]["algo"])].append(record)
    return dict(groups)


def write_report(out: str | Path, seed: int = 0, repetitions: int = 2000) -> Path:
    """Write ``out/report.md``, ``out/curves.png`` and ``out/final_vs_error_rate.png``; returns the report.

    Records that are not good records (:func:`pbrl_envs.benchmark.sweep.read_records`) are left out and
    named in the report.

    Raises:
        FileNotFoundError: If ``out`` holds no finished cell.
    """
    out = Path(out)
    records, left_out = read_records(out)
    if not records:
        raise FileNotFoundError(f"{out} holds no finished cell (cells/*/record.json)")
    rng = np.random.default_rng(seed)
    names = display_names(_algo_order(out, records))
    records = [{**r, "cell": {**r["cell"], "algo": names[r["cell"]["algo"]]}} for r in records]
    groups = _group(records)
    envs = list(dict.fromkeys(r["cell"]["env_id"] for r in sorted(records, key=_env_order)))
    algos = list(names.values())
    lines = _header(out, records) + _left_out_note(out, left_out)
    lines += [f"`{short}` is `{full}`." for full, short in names.items() if short != full] + [""]
    lines += _final_table(groups, envs, algos)
    lines += _iqm_tables(groups, envs, algos, rng, repetitions)
    lines += _improvement_table(groups, envs, algos, rng, repetitions)
    lines += _diagnostics_table(groups, envs, algos)
    lines += _paper_table(groups)
    lines += _paper_average_table(groups)
    from pbrl_envs.benchmark.figures import plot_curves, plot_final_vs_error_rate

    lines += ["## Figures", "", "![learning curves](curves.png)", "", "![final vs error rate]"
              "(final_vs_error_rate.png)", ""]  # fmt: skip
    plot_curves(groups, out / "curves.png")
    plot_final_vs_error_rate(groups, out / "final_vs_error_rate.png")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _left_out_note(out: Path, left_out: Mapping[Path, str]) -> list[str]:
    """Name each record the report could not use, and why (``pbrl-bench run`` runs those cells again)."""
    if not left_out:
        return []
    listed = [f"- `{path.relative_to(out)}`: {problem}" for path, problem in left_out.items()]
    return [f"Left out: {len(left_out)} record(s) that are not good records (a rerun runs them again):",
            "", *listed, ""]  # fmt: skip


def display_names(algos: Sequence[str]) -> dict[str, str]:
    """Short names for the report: ``module:attr`` and ``file.py:attr`` become ``attr`` where unambiguous.

    Example:
        >>> display_names(["rime", "examples/third_party_algorithm.py:PrefSAC"])
        {'rime': 'rime', 'examples/third_party_algorithm.py:PrefSAC': 'PrefSAC'}
    """
    short = {a: a.rsplit(":", 1)[-1] for a in algos}
    taken = list(short.values())

    def name(algo: str) -> str:
        s = short[algo]
        return s if s == algo or (taken.count(s) == 1 and s not in algos) else algo

    return {a: name(a) for a in algos}


def _algo_order(out: Path, records: Sequence[Mapping[str, Any]]) -> list[str]:
    """The sweep file's order of algorithms where there is one, else sorted; only those with records."""
    present = {r["cell"]["algo"] for r in records}
    definition = out / "sweep.json"
    order = json.loads(definition.read_text())["algos"] if definition.exists() else []
    return [a for a in order if a in present] + sorted(present - set(order))


def _env_order(record: Mapping[str, Any]) -> tuple[str, float, str]:
    return (record["task"], record["eps_mistake"], record["teacher"])


def _header(out: Path, records: Sequence[Mapping[str, Any]]) -> list[str]:
    plan = records[0]["plan"]
    steps = sorted({r["steps"] for r in records})
    commits = sorted({str(r["environment"].get("git_commit"))[:10] for r in records})
    protocol = records[0]["protocol"]
    return [
        f"# Benchmark report: {out.name}",
        "",
        f"{len(records)} finished cells. Preset `{plan['preset']}`, {', '.join(map(str, steps))} env steps "
        f"per run, evaluation every {protocol['eval_every']} steps over {protocol['eval_episodes']} "
        f"deterministic episodes on a separate env; the final score is the last evaluation. "
        f"Git commit(s): {', '.join(commits)}.",
        "",
    ]


def _final_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    lines = ["## Final performance (mean ± std over seeds)", "", "| env | " + " | ".join(algos) + " |",
             "|---|" + "---|" * len(algos)]  # fmt: skip
    for env in envs:
        cells = []
        for algo in algos:
            runs = groups.get((env, algo), [])
            if not runs:
                cells.append("–")
                continue
            mean, std = mean_and_std(np.array([r["final"] for r in runs]))
            mark = " †" if not runs[0]["pbrl"] else ""
            cells.append(f"{mean:.1f} ± {std:.1f} (n={len(runs)}){mark}")
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    if any(not r[0]["pbrl"] for r in groups.values()):
        lines += ["", "† not PbRL: trained on the true reward (the upper bound)."]
    return [*lines, ""]


def _matrix(groups: Mapping, envs: Sequence[str], algo: str, scale: bool) -> np.ndarray | None:
    """Final scores ``(runs, envs)`` of ``algo``, cut to the smallest seed count; ``None`` if missing."""
    columns = []
    for env in envs:
        runs = groups.get((env, algo), [])
        if not runs:
            return None
        factor = _normaliser(runs[0]) if scale else 1.0
        if factor is None:
            return None
        columns.append(np.array([r["final"] for r in runs]) / factor)
    n = min(len(c) for c in columns)
    return np.stack([c[:n] for c in columns], axis=1)


def _normaliser(record: Mapping[str, Any]) -> float | None:
    """What puts the metric in [0, 1]: 100 for success rates, the episode length for DMControl returns."""
    if is_success_metric(record["metric"]):
        return 100.0
    return float(record["episode_length"]) if record.get("suite") == "dm_control" else None


def _iqm_tables(
    groups: Mapping, envs: Sequence[str], algos: Sequence[str], rng, repetitions: int
) -> list[str]:
    lines = ["## IQM with 95% stratified-bootstrap intervals", "", "| env | " + " | ".join(algos) + " |",
             "|---|" + "---|" * len(algos)]  # fmt: skip
    for env in envs:
        cells = []
        for algo in algos:
            m = _matrix(groups, [env], algo, scale=False)
            if m is None:
                cells.append("–")
                continue
            ci = stratified_bootstrap(iqm, m, rng, repetitions)
            cells.append(f"{ci.estimate:.1f} [{ci.low:.1f}, {ci.high:.1f}]")
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    lines.append("")
    if len(envs) > 1:
        row = []
        for algo in algos:
            m = _matrix(groups, envs, algo, scale=True)
            ci = None if m is None else stratified_bootstrap(iqm, m, rng, repetitions)
            row.append("–" if ci is None else f"{ci.estimate:.3f} [{ci.low:.3f}, {ci.high:.3f}]")
        lines += ["Aggregated over all envs (normalised: DMControl return / episode length, success rate / "
                  "100; – where an env has no known scale or a cell is missing):", "",
                  "| | " + " | ".join(algos) + " |", "|---|" + "---|" * len(algos),
                  "| IQM (normalised) | " + " | ".join(row) + " |", ""]  # fmt: skip
        lines += _uneven_seeds_note(groups, envs, algos)
    return lines


def _uneven_seeds_note(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """Say which algorithms' runs an aggregate over several envs cut to their smallest seed count."""
    notes = []
    for algo in algos:
        counts = {env: len(groups[env, algo]) for env in envs if (env, algo) in groups}
        if len(set(counts.values())) > 1:
            listed = ", ".join(f"{env}: {n}" for env, n in counts.items())
            notes.append(f"- {algo} uses its first {min(counts.values())} runs of each env ({listed})")
    if not notes:
        return []
    return ["Uneven seed counts: aggregates over several envs take the same number of runs from each.",
            "", *notes, ""]  # fmt: skip


def _improvement_table(
    groups: Mapping, envs: Sequence[str], algos: Sequence[str], rng, repetitions: int
) -> list[str]:
    pbrl = [a for a in algos if all(r["pbrl"] for (e, b), rs in groups.items() if b == a for r in rs)]
    if len(pbrl) < 2:
        return []
    lines = ["## Probability of improvement P(X > Y), over the envs both ran, 95% intervals", "",
             "| X | Y | P(X > Y) | envs |", "|---|---|---|---|"]  # fmt: skip
    for x, y in itertools.permutations(pbrl, 2):
        shared = [e for e in envs if (e, x) in groups and (e, y) in groups]
        if not shared:
            continue
        mx, my = _matrix(groups, shared, x, False), _matrix(groups, shared, y, False)
        ci = probability_of_improvement_interval(mx, my, rng, repetitions)
        lines.append(f"| {x} | {y} | {ci.estimate:.2f} [{ci.low:.2f}, {ci.high:.2f}] | {len(shared)} |")
    return [*lines, "", *_uneven_seeds_note(groups, envs, pbrl)]


def _diagnostics_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    rows = []
    for env in envs:
        for algo in algos:
            sessions = [
                s
                for r in groups.get((env, algo), [])
                for s in (r.get("diagnostics") or {}).get("sessions", [])
            ]
            if not sessions:
                continue
            means = []
            for key in _DIAGNOSTICS:
                values = [s[key] for s in sessions if isinstance(s.get(key), (int, float))]
                means.append(f"{np.mean(values):.3f}" if values else "–")
            rows.append(f"| {env} | {algo} | {len(sessions)} | " + " | ".join(means) + " |")
    if not rows:
        return []
    return ["## Denoising diagnostics (mean over feedback sessions and seeds)", "",
            "Precision/recall: of the discriminator's trusted set against the truly clean labels; flip "
            "accuracy: share of flips that undid a real mistake (from the env's evaluation-only "
            "`feedback_log()`).", "",
            "| env | algo | sessions | " + " | ".join(_DIAGNOSTICS) + " |",
            "|---|---|---|" + "---|" * len(_DIAGNOSTICS), *rows, ""]  # fmt: skip


def _paper_table(groups: Mapping) -> list[str]:
    rows = []
    for (env, algo), runs in groups.items():
        found = paper_result(algo, runs[0]["task"], runs[0]["teacher"])
        if found is None:
            continue
        mean, std = mean_and_std(np.array([r["final"] for r in runs]))
        ours = (f"{mean:.1f} ± {std:.1f} ({len(runs)} seeds, preset {runs[0]['plan']['preset']}, "
                f"{runs[0]['steps']:,} steps)")  # fmt: skip
        paper = f"{found.mean:g} ± {found.std:g} ({found.runs} runs, {found.table})"
        rows.append(f"| {env} | {algo} | {ours} | {paper} |")
    if not rows:
        return []
    return ["## Next to the paper", "",
            "Not the same scale: the paper trains 2x1024 SAC networks (3x256 on Meta-World), batch 1024 "
            "(512), for 500k-1M env steps; a `cpu`-preset run is [256, 256], batch 256, 120k steps, with the "
            "same label budget compressed into fewer steps. Expect lower returns; compare the ordering. "
            "Meta-World tasks are v3 here and v2 in the paper (v3 changed some rewards and dynamics).", "",
            "| env | algo | ours | paper |", "|---|---|---|---|", *sorted(rows), ""]  # fmt: skip


def _paper_average_table(groups: Mapping) -> list[str]:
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
        mean, std = mean_and_std(np.array([r["final"] for r in runs]))
        teachers = sorted({r["teacher"].removeprefix("mistake") for r in runs}, key=float)
        ours = f"{mean:.1f} ± {std:.1f} ({len(runs)} runs; eps {', '.join(teachers)})"
        rows.append(f"| {task} | {algo} | {ours} | {found.mean:g} ± {found.std:g} ({found.runs} runs) |")
    if not rows:
        return []
    rates = ", ".join(f"{e:g}" for e in MAIN_TABLE_ERROR_RATES)
    return ["## Next to the paper's main table", "",
            f"The paper's main table pools each algorithm's final results over five error rates ({rates}) "
            "of the mistake teacher, 10 runs each; ours pools the mistake-teacher cells of this sweep, whose "
            "error rates are listed. Only the ordering is comparable: the error rates and the scale (see "
            "above) differ.", "",
            "| task | algo | ours | paper |", "|---|---|---|---|", *rows, ""]  # fmt: skip
