"""``pbrl-bench report DIR``: a Markdown report and PNG figures from a sweep's result records.

What it holds:

- the fairness checks, in words: a comparison whose algorithms' labels differ by more than
  :data:`BUDGET_TOLERANCE` on an env, a cell whose algorithm took more or fewer steps than asked, labels
  asked beyond the budget, cells of one env and seed that met different teacher seeds;
- the labels of every env and algorithm: budget, charged, asked, skipped, refused (mean over seeds);
- final performance per env and algorithm, mean ± std over seeds (as the paper reports it);
- IQM with a 95% stratified-bootstrap interval, per env and, where every env's metric has a known scale
  (DMControl returns / episode length, success rates / 100), aggregated over the envs;
- the probability of improvement between every pair of PbRL algorithms, with its interval (rliable's
  definitions, :mod:`pbrl_envs.benchmark.stats`), over the envs both ran, each env with all its runs
  whatever the other envs' seed counts, and per env;
- the denoising diagnostics of the algorithms that report them (mean over sessions and seeds);
- reward quality on held-out pairs: each PbRL algorithm's learned reward against the rational labels on
  pairs of its training history it never queried (all pairs and those with a clear return gap, mean over
  sessions and seeds and at the last measurement, the saturated share), next to its trained-on
  ``rational_agreement`` (:mod:`pbrl_envs.benchmark.heldout_table`);
- the last session's lower threshold ``tau_lower`` of every cell that reports one, next to the paper's
  convergence value (0.972 on Walker);
- the flips of the first feedback session, where the reward model is still the warm-started one, against
  the later sessions' (labels flipped, net labels corrected);
- where a cell's wall-clock goes: minutes per cell, the runner's evaluation, and the parts an algorithm
  reports in ``diagnostics()["seconds"]`` (rime_agent: SAC updates, reward training, env steps, queries, ...);
- given ``benchmarks/agent_overhead.py`` measurements, an agent's wall-clock against SAC's on the true
  reward, against the 1.25 target (:mod:`pbrl_envs.benchmark.overhead`);
- each PbRL algorithm's final score as a share of the true-reward upper bound (``sac``) of its task at
  the same step, beside the bound's untrained start (its step-0 evaluation: a bound not above it marks
  a task whose row measures a floor);
- the paper's numbers next to ours for the cells it reports, with the difference in scale spelled out;
- ``curves.png`` (a row per task, a column per teacher as in the paper's figures where every task ran
  the same teachers; :func:`~pbrl_envs.benchmark.figures.panel_layout`) and
  ``final_vs_error_rate.png``.

``sac`` (or any algorithm that trains on the true reward) is marked "not PbRL" everywhere.
"""

from __future__ import annotations

import itertools
import json
import zlib
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.benchmark.heldout_table import heldout_table
from pbrl_envs.benchmark.markdown import section
from pbrl_envs.benchmark.overhead import overhead_table, read_overhead
from pbrl_envs.benchmark.paper import (
    MAIN_TABLE_ERROR_RATES,
    paper_average,
    paper_result,
)
from pbrl_envs.benchmark.runs_table import runs_table
from pbrl_envs.benchmark.session_tables import (
    diagnostics_table,
    first_session_flips_table,
    threshold_table,
    timing_table,
)
from pbrl_envs.benchmark.settings import int_at_least
from pbrl_envs.benchmark.stats import (
    iqm,
    mean_and_std,
    probability_of_improvement_per_task_interval,
    stratified_bootstrap,
)
from pbrl_envs.benchmark.sweep import read_records
from pbrl_envs.evaluation import is_success_metric

BUDGET_TOLERANCE = 0.05
"""Two algorithms' labels on an env "differ" when the smaller mean is below ``1 - BUDGET_TOLERANCE`` times
the larger (means over seeds of the labels charged)."""

_UNEQUAL = "‡"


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


def _group(records: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], list[Mapping[str, Any]]]:
    """Records by (env id, algo), each list ordered by seed."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for record in sorted(records, key=lambda r: r["cell"]["seed"]):
        groups[(record["cell"]["env_id"], record["cell"]["algo"])].append(record)
    return dict(groups)


def write_report(
    out: str | Path,
    seed: int = 0,
    repetitions: int = 2000,
    include: Sequence[str | Path] = (),
    overhead: Sequence[str | Path] = (),
) -> Path:
    """Write ``out/report.md``, ``out/curves.png`` and ``out/final_vs_error_rate.png``; returns the report.

    Records that are not good records (:func:`pbrl_envs.benchmark.sweep.read_records`) are left out and
    named in the report.

    Args:
        out: The sweep's folder; the report is written there.
        seed: Seed of the bootstrap.
        repetitions: Bootstrap repetitions.
        include: Other sweep folders whose records join ``out``'s (a row run once and reused, such as
            Walker-walk's cells in a four-task grid), each ``DIR`` or ``TAG=DIR``. A tag names that folder's
            algorithms ``algo (TAG)``: two versions of an algorithm side by side, before and after a change.
        overhead: ``benchmarks/agent_overhead.py --out`` files, each ``FILE`` or ``TAG=FILE``, shown in the
            agent-overhead section (:mod:`pbrl_envs.benchmark.overhead`), named by their tag or file name.

    Raises:
        FileNotFoundError: If ``out`` holds no finished cell, or an included folder or overhead file does
            not exist.
        ValueError: If ``seed`` is not an int >= 0 or ``repetitions`` not one >= 1, if two folders hold a
            cell of the same algorithm, env and seed (tag one of them), or if an overhead file is not a
            measurement.
    """
    for name, value, low in (("seed", seed, 0), ("repetitions", repetitions, 1)):
        if (allowed := int_at_least(low)(value)) is not None:
            raise ValueError(f"the bootstrap's {name} must be {allowed}, got {value!r}")
    out = Path(out)
    overheads = _overheads(overhead)
    records, left_out, order, sources = _gather(out, include)
    if not records:
        raise FileNotFoundError(f"{out} holds no finished cell (cells/*/record.json)")
    names = display_names(order)
    records = [{**r, "cell": {**r["cell"], "algo": names[r["cell"]["algo"]]}} for r in records]
    groups = _group(records)
    envs = list(dict.fromkeys(r["cell"]["env_id"] for r in sorted(records, key=_env_order)))
    algos = list(names.values())
    lines = _header(out, records) + _sources_note(sources) + _left_out_note(out, left_out)
    lines += [f"`{short}` is `{full}`." for full, short in names.items() if short != full] + [""]
    unequal = unequal_budgets(groups, envs, algos)
    lines += _checks(groups, envs, algos, unequal)
    lines += _labels_table(groups, envs, algos)
    lines += runs_table(groups, envs, algos, [folder for folder, _, _ in sources])
    lines += _final_table(groups, envs, algos, unequal)
    lines += _iqm_tables(groups, envs, algos, seed, repetitions)
    lines += _improvement_table(groups, envs, algos, seed, repetitions, unequal)
    lines += diagnostics_table(groups, envs, algos)
    lines += heldout_table(groups, envs, algos)
    lines += threshold_table(groups, envs, algos)
    lines += first_session_flips_table(groups, envs, algos)
    lines += timing_table(groups, envs, algos)
    lines += overhead_table(overheads)
    lines += _upper_bound_table(groups, envs, algos)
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


def source(spec: str | Path) -> tuple[Path, str | None]:
    """``(folder, tag)`` of an ``include`` entry of :func:`write_report`: ``DIR`` or ``TAG=DIR``.

    Example:
        >>> source("before=.")  # the folder of an older sweep, its algorithms tagged "(before)"
        (PosixPath('.'), 'before')
        >>> source(".")
        (PosixPath('.'), None)

    Raises:
        FileNotFoundError: If the folder does not exist.
        ValueError: If the tag is empty.
    """
    folder, tag = _tagged(spec, "DIR")
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such sweep folder to include (give DIR or TAG=DIR)")
    return folder, tag


def _tagged(spec: str | Path, what: str) -> tuple[Path, str | None]:
    """``(path, tag)`` of ``PATH`` or ``TAG=PATH`` (a path that exists as written has no tag)."""
    text = str(spec)
    tag, path = (None, text) if "=" not in text or Path(text).exists() else text.split("=", 1)
    if tag is not None and not tag.strip():
        raise ValueError(f"empty tag in {text!r}; give {what} or TAG={what}")
    return Path(path), tag


def _overheads(specs: Sequence[str | Path]) -> list[tuple[str, dict[str, Any]]]:
    """``(name, measurement)`` of each ``FILE`` or ``TAG=FILE`` (named by its tag, else its file name)."""
    measurements = []
    for spec in specs:
        path, tag = _tagged(spec, "FILE")
        measurements.append((tag or path.name, read_overhead(path)))
    return measurements


def _gather(
    out: Path, include: Sequence[str | Path]
) -> tuple[list[dict[str, Any]], dict[Path, str], list[str], list[tuple[Path, str | None, int]]]:
    """The records of ``out`` and of the included folders, their algorithms tagged.

    Returns the records, the left-out ones, the algorithm order (each folder's sweep file order, folder by
    folder) and ``(folder, tag, record count)`` per folder.
    """
    sources = [(out, None), *map(source, include)]
    records: list[dict[str, Any]] = []
    left_out: dict[Path, str] = {}
    order: list[str] = []
    holder: dict[tuple[str, str, int], Path] = {}
    counts = []
    for folder, tag in sources:
        found, bad = read_records(folder)
        left_out.update(bad)
        name = (lambda a: a) if tag is None else (lambda a, t=tag: f"{a} ({t})")
        for record in found:
            cell = record["cell"]
            key = (cell["env_id"], name(cell["algo"]), cell["seed"])
            if key in holder:
                raise ValueError(
                    f"{holder[key]} and {folder} both hold {key[1]} on {key[0]}, seed {key[2]}; include "
                    "one of them as TAG=DIR to tell the two apart"
                )
            holder[key] = folder
            records.append({**record, "cell": {**cell, "algo": key[1]}})
        order += [name(a) for a in _algo_order(folder, found) if name(a) not in order]
        counts.append((folder, tag, len(found)))
    return records, left_out, order, counts


def _sources_note(sources: Sequence[tuple[Path, str | None, int]]) -> list[str]:
    """Where the records come from, when folders other than the report's own joined."""
    if len(sources) == 1:
        return []
    listed = [
        f"- `{folder}`: {n} cells" + ("" if tag is None else f", algorithms tagged `({tag})`")
        for folder, tag, n in sources
    ]
    return ["Records from several sweep folders:", "", *listed, ""]


def _left_out_note(out: Path, left_out: Mapping[Path, str]) -> list[str]:
    """Name each record the report could not use, and why (``pbrl-bench run`` runs those cells again)."""
    if not left_out:
        return []
    listed = [
        f"- `{path.relative_to(out) if path.is_relative_to(out) else path}`: {problem}"
        for path, problem in left_out.items()
    ]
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


def labels(record: Mapping[str, Any]) -> dict[str, int | None]:
    """A record's ``budget``, ``charged``, ``asked``, ``skipped`` and ``refused`` labels.

    A record written before the runner counted them has ``None`` for the counts it lacks.
    """
    found = record.get("labels")
    if found:
        return dict(found)
    old = {"budget": record.get("feedback_budget"), "charged": record.get("feedback_used")}
    return {**old, "asked": None, "skipped": None, "refused": None}


def _pbrl_algos(groups: Mapping, algos: Sequence[str]) -> list[str]:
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
            for a in _pbrl_algos(groups, algos) if (env, a) in groups
        }  # fmt: skip
        if len(used) > 1 and min(used.values()) < (1 - BUDGET_TOLERANCE) * max(used.values()):
            out[env] = used
    return out


def _checks(groups: Mapping, envs: Sequence[str], algos: Sequence[str], unequal: Mapping) -> list[str]:
    """The fairness checks, in words."""
    lines = []
    for env, used in unequal.items():
        listed = ", ".join(f"{a} {n:,.0f}" for a, n in used.items())
        lines.append(
            f"- {_UNEQUAL} **Unequal budgets on {env}**: the labels charged (mean over seeds) are {listed}, "
            f"more than {BUDGET_TOLERANCE:.0%} apart. These algorithms' results on this env are not a "
            "comparison at equal feedback; the tables mark it with " + _UNEQUAL + "."
        )
    compared = [e for e in envs if sum((e, a) in groups for a in _pbrl_algos(groups, algos)) > 1]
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
    for algo in _pbrl_algos(groups, algos):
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


def _labels_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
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


def _header(out: Path, records: Sequence[Mapping[str, Any]]) -> list[str]:
    presets = ", ".join(f"`{p}`" for p in sorted({str(r["plan"]["preset"]) for r in records}))
    steps = sorted({r.get("total_steps", r["steps"]) for r in records})
    commits = sorted({str(r["environment"].get("git_commit"))[:10] for r in records})
    protocol = records[0]["protocol"]
    return [
        f"# Benchmark report: {out.name}",
        "",
        f"{len(records)} finished cells. Preset {presets}, {', '.join(map(str, steps))} env steps "
        f"per run, evaluation every {protocol['eval_every']} steps over {protocol['eval_episodes']} "
        f"deterministic episodes on a separate env; the final score is the last evaluation. "
        f"Git commit(s): {', '.join(commits)}.",
        "",
    ]


def _mean_std(values: Sequence[float]) -> str:
    """``"mean ± std"`` to one decimal; the mean alone for one value, whose spread is unknown, not 0."""
    mean, std = mean_and_std(np.asarray(values, dtype=float))
    return f"{mean:.1f}" if len(values) == 1 else f"{mean:.1f} ± {std:.1f}"


def _plural(n: int, noun: str) -> str:
    """``"1 seed"``, ``"3 seeds"``."""
    return f"{n} {noun}" + ("s" if n != 1 else "")


def _final_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str], unequal: Mapping) -> list[str]:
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
            cells.append(f"{_mean_std([r['final'] for r in runs])} (n={len(runs)}){mark}")
        lines.append(f"| {env}{f' {_UNEQUAL}' if env in unequal else ''} | " + " | ".join(cells) + " |")
    if any(not r[0]["pbrl"] for r in groups.values()):
        lines += ["", "† not PbRL: trained on the true reward (the upper bound)."]
    if unequal:
        lines += ["", f"{_UNEQUAL} the PbRL algorithms' budgets on this env differ (see Fairness checks)."]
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
    groups: Mapping, envs: Sequence[str], algos: Sequence[str], seed: int, repetitions: int
) -> list[str]:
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
            first = _plural(min(counts.values()), "run")
            notes.append(f"- {algo} uses its first {first} of each env ({listed})")
    if not notes:
        return []
    return ["Uneven seed counts: aggregates over several envs take the same number of runs from each.",
            "", *notes, ""]  # fmt: skip


def _improvement_table(
    groups: Mapping, envs: Sequence[str], algos: Sequence[str], seed: int, repetitions: int, unequal: Mapping
) -> list[str]:
    pbrl = _pbrl_algos(groups, algos)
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
    if any(_UNEQUAL in line for line in lines[4:]):
        lines += ["", f"{_UNEQUAL} X and Y used budgets more than {BUDGET_TOLERANCE:.0%} apart on at least "
                  "one of these envs: not a comparison at equal feedback."]  # fmt: skip
    return [*lines, ""] + _improvement_per_env(groups, envs, pbrl, seed, repetitions, unequal)


def _improvement(
    groups: Mapping, envs: Sequence[str], x: str, y: str, seed: int, repetitions: int, unequal: Mapping
) -> str:
    """P(X > Y) over ``envs`` with its interval, every run of each env, marked if the budgets differ."""
    finals = [[np.array([r["final"] for r in groups[env, algo]]) for env in envs] for algo in (x, y)]
    rng = interval_rng(seed, "improvement", *envs, x, y)
    ci = probability_of_improvement_per_task_interval(*finals, rng, repetitions)
    mark = f" {_UNEQUAL}" if _differ(unequal, envs, x, y) else ""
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


def _differ(unequal: Mapping[str, Mapping[str, float]], envs: Sequence[str], x: str, y: str) -> bool:
    """Whether ``x`` and ``y`` themselves are more than the tolerance apart on one of ``envs``."""
    for env in envs:
        used = unequal.get(env, {})
        if x in used and y in used and min(used[x], used[y]) < (1 - BUDGET_TOLERANCE) * max(used[x], used[y]):
            return True
    return False


def value_at(record: Mapping[str, Any], step: int) -> float | None:
    """A record's evaluation at ``step`` (its last one at or before it), or ``None`` if it has none.

    Example:
        >>> value_at({"curve": [{"step": 0, "value": 1.0}, {"step": 10, "value": 5.0}]}, 12)
        5.0
    """
    before = [p["value"] for p in record["curve"] if p["step"] <= step]
    return float(before[-1]) if before else None


def _upper_bound_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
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
            rows.append(f"| {env} | {algo} | {ours:.1f} | {name} {_mean_std(values)} (n={len(values)}) at "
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


def _paper_table(groups: Mapping) -> list[str]:
    rows = []
    for (env, algo), runs in groups.items():
        found = paper_result(algo, runs[0]["task"], runs[0]["teacher"])
        if found is None:
            continue
        ours = (f"{_mean_std([r['final'] for r in runs])} ({_plural(len(runs), 'seed')}, "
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
        teachers = sorted({r["teacher"].removeprefix("mistake") for r in runs}, key=float)
        pooled_runs = _plural(len(runs), "run")
        ours = f"{_mean_std([r['final'] for r in runs])} ({pooled_runs}; eps {', '.join(teachers)})"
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
