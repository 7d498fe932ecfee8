"""``pbrl-bench report DIR``: a Markdown report and PNG figures from a sweep's result records.

This module gathers the records (of the sweep's folder and of the folders that join it, their algorithms
tagged and given short names), writes the header and the notes on where the records come from and which
were left out, and orders the sections, each of which lives in a module of its own:

- :mod:`~pbrl_envs.benchmark.fairness`: the fairness checks, in words (a comparison whose algorithms'
  labels differ by more than :data:`BUDGET_TOLERANCE` on an env, a cell whose algorithm took more or fewer
  steps than asked, labels asked beyond the budget, cells of one env and seed that met different teacher
  seeds), and the labels of every env and algorithm: budget, charged, asked, skipped, refused (mean over
  seeds);
- :mod:`~pbrl_envs.benchmark.runs_table`: what each rime_agent row ran, read from its resolved config;
- :mod:`~pbrl_envs.benchmark.performance_tables`: final performance per env and algorithm, mean ± std over
  seeds (as the paper reports it); IQM with a 95% stratified-bootstrap interval, per env and, where every
  env's metric has a known scale (DMControl returns / episode length, success rates / 100), aggregated
  over the envs; the probability of improvement between every pair of PbRL algorithms, with its interval
  (rliable's definitions, :mod:`pbrl_envs.benchmark.stats`), over the envs both ran, each env with all its
  runs whatever the other envs' seed counts, and per env;
- :mod:`~pbrl_envs.benchmark.session_tables`: the denoising diagnostics of the algorithms that report them
  (mean over sessions and seeds); the last session's lower threshold ``tau_lower`` of every cell that
  reports one, next to the paper's convergence value (0.972 on Walker); the flips of the first feedback
  session, where the reward model is still the warm-started one, against the later sessions' (labels
  flipped, net labels corrected); where a cell's wall-clock goes: minutes per cell, the runner's
  evaluation, and the parts an algorithm reports in ``diagnostics()["seconds"]`` (rime_agent: SAC updates,
  reward training, env steps, queries, ...);
- :mod:`~pbrl_envs.benchmark.heldout_table`: reward quality on held-out pairs: each PbRL algorithm's
  learned reward against the rational labels on pairs of its training history it never queried (all
  pairs and those with a clear return gap, mean over sessions and seeds and at the last measurement, the
  saturated share), next to its trained-on ``rational_agreement``;
- :mod:`~pbrl_envs.benchmark.overhead`: given ``benchmarks/agent_overhead.py`` measurements, an agent's
  wall-clock against SAC's on the true reward, against the 1.25 target;
- :mod:`~pbrl_envs.benchmark.reference_tables`: each PbRL algorithm's final score as a share of the
  true-reward upper bound (``sac``) of its task at the same step, beside the bound's untrained start (its
  step-0 evaluation: a bound not above it marks a task whose row measures a floor); the paper's numbers
  next to ours for the cells it reports, with the difference in scale spelled out;
- :mod:`~pbrl_envs.benchmark.figures`: ``curves.png`` (a row per task, a column per teacher as in the
  paper's figures where every task ran the same teachers; :func:`~pbrl_envs.benchmark.figures.panel_layout`)
  and ``final_vs_error_rate.png``.

``sac`` (or any algorithm that trains on the true reward) is marked "not PbRL" everywhere.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.fairness import (
    BUDGET_TOLERANCE,
    fairness_checks,
    labels,
    labels_table,
    unequal_budgets,
)
from pbrl_envs.benchmark.heldout_table import heldout_table
from pbrl_envs.benchmark.overhead import overhead_table, read_overhead
from pbrl_envs.benchmark.performance_tables import final_table, improvement_table, interval_rng, iqm_tables
from pbrl_envs.benchmark.reference_tables import paper_average_table, paper_table, upper_bound_table, value_at
from pbrl_envs.benchmark.runs_table import runs_table
from pbrl_envs.benchmark.session_tables import (
    diagnostics_table,
    first_session_flips_table,
    threshold_table,
    timing_table,
)
from pbrl_envs.benchmark.settings import int_at_least
from pbrl_envs.benchmark.sweep import read_records

__all__ = [
    "BUDGET_TOLERANCE",
    "display_names",
    "interval_rng",
    "labels",
    "source",
    "unequal_budgets",
    "value_at",
    "write_report",
]

__test__ = {"interval_rng": interval_rng, "unequal_budgets": unequal_budgets, "value_at": value_at}
"""The examples of the names this module re-exports from the section modules, so that the tests that run
this module's examples (``doctest.testmod(report)``) run theirs as before."""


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
    lines += fairness_checks(groups, envs, algos, unequal)
    lines += labels_table(groups, envs, algos)
    lines += runs_table(groups, envs, algos, [folder for folder, _, _ in sources])
    lines += final_table(groups, envs, algos, unequal)
    lines += iqm_tables(groups, envs, algos, seed, repetitions)
    lines += improvement_table(groups, envs, algos, seed, repetitions, unequal)
    lines += diagnostics_table(groups, envs, algos)
    lines += heldout_table(groups, envs, algos)
    lines += threshold_table(groups, envs, algos)
    lines += first_session_flips_table(groups, envs, algos)
    lines += timing_table(groups, envs, algos)
    lines += overhead_table(overheads)
    lines += upper_bound_table(groups, envs, algos)
    lines += paper_table(groups)
    lines += paper_average_table(groups)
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
