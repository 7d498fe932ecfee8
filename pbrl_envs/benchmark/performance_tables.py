"""The report's performance sections: final scores, IQM with bootstrap intervals, probability of improvement.

- final performance per env and algorithm, mean ± std over seeds (as the paper reports it);
- IQM with a 95% stratified-bootstrap interval, per env and, where every env's metric has a known scale
  (DMControl returns / episode length, success rates / 100), aggregated over the envs;
- the probability of improvement between every pair of PbRL algorithms, with its interval (rliable's
  definitions, :mod:`pbrl_envs.benchmark.stats`), over the envs both ran, each env with all its runs
  whatever the other envs' seed counts, and per env.

Each interval draws from its own generator (:func:`interval_rng`). An env or a pair whose budgets differ
is marked (:mod:`pbrl_envs.benchmark.fairness`).
"""

from __future__ import annotations

import itertools
import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pbrl_envs.benchmark.fairness import BUDGET_TOLERANCE, UNEQUAL, budgets_differ, pbrl_algos
from pbrl_envs.benchmark.markdown import mean_std, plural, section
from pbrl_envs.benchmark.stats import (
    iqm,
    probability_of_improvement_per_task_interval,
    stratified_bootstrap,
)
from pbrl_envs.evaluation import is_success_metric


def interval_rng(seed: int, *key: str) -> np.random.Generator:
    """The bootstrap generator of one interval, named by ``key`` (what it estimates: table, envs, algorithms).

    Each interval draws from its own generator, seeded by the report's seed and its key, so that an
    interval depends only on its own runs, the seed and the repetitions: adding a folder, an env or an
    algorithm to a report leaves every other row's interval as it was.

    Example:
        >>> walker = ("iqm", "PbRL/Walker-walk-mistake0.3-v0", "rime")
        >>> bool(interval_rng(0, *walker).random() == interval_rng(0, *walker).random())
        True
        >>> bool(interval_rng(0, *walker).random() == interval_rng(0, "iqm", "Hammer", "rime").random())
        False
    """
    return np.random.default_rng([seed, zlib.crc32("\x1f".join(key).encode())])


def final_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str], unequal: Mapping) -> list[str]:
    """Final score per env and algorithm, mean ± std over seeds (as the paper reports it)."""
    lines = ["## Final performance (mean ± std over seeds)", "", "| env | " + " | ".join(algos) + " |",
             "|---|" + "---|" * len(algos)]  # fmt: skip
    for env in envs:
        cells = []
        for algo in algos:
            runs = groups.get((env, algo), [])
            if not runs:
                cells.append("–")
                continue
            mark = " †" if not runs[0]["pbrl"] else ""
            cells.append(f"{mean_std([r['final'] for r in runs])} (n={len(runs)}){mark}")
        lines.append(f"| {env}{f' {UNEQUAL}' if env in unequal else ''} | " + " | ".join(cells) + " |")
    if any(not r[0]["pbrl"] for r in groups.values()):
        lines += ["", "† not PbRL: trained on the true reward (the upper bound)."]
    if unequal:
        lines += ["", f"{UNEQUAL} the PbRL algorithms' budgets on this env differ (see Fairness checks)."]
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


def iqm_tables(
    groups: Mapping, envs: Sequence[str], algos: Sequence[str], seed: int, repetitions: int
) -> list[str]:
    """IQM of the final scores with its interval per env, and normalised over the envs each algorithm ran."""
    lines = ["## IQM with 95% stratified-bootstrap intervals", "",
             "rliable's interquartile mean and percentile stratified-bootstrap intervals "
             "(`pbrl_envs.benchmark.stats`, checked against rliable 1.2.0 in `tests/benchmark/test_stats.py`"
             ").",
             "", "| env | " + " | ".join(algos) + " |", "|---|" + "---|" * len(algos)]  # fmt: skip
    for env in envs:
        cells = []
        for algo in algos:
            m = _matrix(groups, [env], algo, scale=False)
            if m is None:
                cells.append("–")
                continue
            ci = stratified_bootstrap(iqm, m, interval_rng(seed, "iqm", env, algo), repetitions)
            cells.append(f"{ci.estimate:.1f} [{ci.low:.1f}, {ci.high:.1f}]")
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    lines.append("")
    if len(envs) > 1:
        row, counts = [], []
        for algo in algos:
            ran = [env for env in envs if (env, algo) in groups]
            m = _matrix(groups, ran, algo, scale=True)
            rng = interval_rng(seed, "iqm", *ran, algo)
            ci = None if m is None else stratified_bootstrap(iqm, m, rng, repetitions)
            row.append("–" if ci is None else f"{ci.estimate:.3f} [{ci.low:.3f}, {ci.high:.3f}]")
            counts.append(str(len(ran)))
        lines += ["Aggregated over the envs each algorithm ran, counted in the `envs` row (normalised: "
                  "DMControl return / episode length, success rate / 100; – where one of them has no "
                  "known scale). Compare two algorithms here only where they ran the same envs:", "",
                  "| | " + " | ".join(algos) + " |", "|---|" + "---|" * len(algos),
                  "| IQM (normalised) | " + " | ".join(row) + " |",
                  "| envs | " + " | ".join(counts) + " |", ""]  # fmt: skip
        lines += _uneven_seeds_note(groups, envs, algos)
    return lines


def _uneven_seeds_note(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """Say which algorithms' runs an aggregate over several envs cut to their smallest seed count."""
    notes = []
    for algo in algos:
        counts = {env: len(groups[env, algo]) for env in envs if (env, algo) in groups}
        if len(set(counts.values())) > 1:
            listed = ", ".join(f"{env}: {n}" for env, n in counts.items())
            first = plural(min(counts.values()), "run")
            notes.append(f"- {algo} uses its first {first} of each env ({listed})")
    if not notes:
        return []
    return ["Uneven seed counts: aggregates over several envs take the same number of runs from each.",
            "", *notes, ""]  # fmt: skip


def improvement_table(
    groups: Mapping, envs: Sequence[str], algos: Sequence[str], seed: int, repetitions: int, unequal: Mapping
) -> list[str]:
    """P(X > Y) of every ordered pair of PbRL algorithms over the envs both ran, then per env."""
    pbrl = pbrl_algos(groups, algos)
    if len(pbrl) < 2:
        return []
    lines = ["## Probability of improvement P(X > Y), over the envs both ran, 95% intervals", "",
             "Per env, the chance a run of X beats one of Y (ties count half), averaged over the envs; every "
             "run of each env counts (envs with different seed counts keep them all).", "",
             "| X | Y | P(X > Y) | envs |", "|---|---|---|---|"]  # fmt: skip
    for x, y in itertools.permutations(pbrl, 2):
        shared = [e for e in envs if (e, x) in groups and (e, y) in groups]
        if not shared:
            continue
        lines.append(f"| {x} | {y} | {_improvement(groups, shared, x, y, seed, repetitions, unequal)} | "
                     f"{len(shared)} |")  # fmt: skip
    if any(UNEQUAL in line for line in lines[4:]):
        lines += ["", f"{UNEQUAL} X and Y used budgets more than {BUDGET_TOLERANCE:.0%} apart on at least "
                  "one of these envs: not a comparison at equal feedback."]  # fmt: skip
    return [*lines, ""] + _improvement_per_env(groups, envs, pbrl, seed, repetitions, unequal)


def _improvement(
    groups: Mapping, envs: Sequence[str], x: str, y: str, seed: int, repetitions: int, unequal: Mapping
) -> str:
    """P(X > Y) over ``envs`` with its interval, every run of each env, marked if the budgets differ."""
    finals = [[np.array([r["final"] for r in groups[env, algo]]) for env in envs] for algo in (x, y)]
    rng = interval_rng(seed, "improvement", *envs, x, y)
    ci = probability_of_improvement_per_task_interval(*finals, rng, repetitions)
    mark = f" {UNEQUAL}" if budgets_differ(unequal, envs, x, y) else ""
    return f"{ci.estimate:.2f} [{ci.low:.2f}, {ci.high:.2f}]{mark}"


def _improvement_per_env(
    groups: Mapping, envs: Sequence[str], pbrl: Sequence[str], seed: int, repetitions: int, unequal: Mapping
) -> list[str]:
    """P(X > Y) on each env alone, for each pair once (P(Y > X) is 1 - P(X > Y)); only with several envs."""
    rows = []
    for env in envs if len(envs) > 1 else ():
        for x, y in itertools.combinations(pbrl, 2):
            if (env, x) not in groups or (env, y) not in groups:
                continue
            p = _improvement(groups, [env], x, y, seed, repetitions, unequal)
            rows.append(f"| {env} | {x} | {y} | {p} | {len(groups[env, x])} / {len(groups[env, y])} |")
    return section(
        "Probability of improvement per env, 95% intervals",
        "Each pair once, in the report's algorithm order; P(Y > X) = 1 - P(X > Y).",
        ["env", "X", "Y", "P(X > Y)", "runs X / Y"], rows,
    )  # fmt: skip
