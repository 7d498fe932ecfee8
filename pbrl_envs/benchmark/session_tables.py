"""The report's sections from what each algorithm reports per feedback session and per part of its run.

The denoising diagnostics (``diagnostics()["sessions"]``), the lower threshold at the last session against
the paper's convergence value, the flips of the first session against the later ones, and where a cell's
wall-clock goes (``diagnostics()["seconds"]``). Each takes the report's records grouped by
``(env id, algo)`` and returns Markdown lines (none where no record reports what it shows).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pbrl_envs.benchmark.algorithm import DIAGNOSTIC_COLUMNS
from pbrl_envs.benchmark.markdown import mean_or_dash, section
from pbrl_envs.benchmark.paper import TAU_LOWER_CONVERGED

_DIAGNOSTICS = tuple(DIAGNOSTIC_COLUMNS)


def diagnostics_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """Each diagnostic column's mean over the feedback sessions and seeds, per env and algorithm."""
    rows = []
    for env in envs:
        for algo in algos:
            sessions = [s for r in groups.get((env, algo), []) for s in sessions_of(r)]
            if not sessions:
                continue
            means = [
                mean_or_dash([s[key] for s in sessions if isinstance(s.get(key), int | float)], "{:.3f}")
                for key in _DIAGNOSTICS
            ]
            rows.append(f"| {env} | {algo} | {len(sessions)} | " + " | ".join(means) + " |")
    return section(
        "Denoising diagnostics (mean over feedback sessions and seeds)",
        "Precision/recall: of the discriminator's trusted set against the truly clean labels; flip "
        "accuracy: share of flips that undid a real mistake (from the env's evaluation-only "
        "`feedback_log()`).",
        ["env", "algo", "sessions", *_DIAGNOSTICS], rows,
    )  # fmt: skip


def sessions_of(record: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The per-session diagnostics of a record (none for an algorithm that reports none)."""
    return list((record.get("diagnostics") or {}).get("sessions", []))


def last_tau_lower(record: Mapping[str, Any]) -> float | None:
    """The ``tau_lower`` of the last feedback session of a record that reports one (else ``None``).

    Example:
        >>> last_tau_lower({"diagnostics": {"sessions": [{"tau_lower": 2.1}, {"tau_lower": 0.9}]}})
        0.9
        >>> last_tau_lower({"diagnostics": {"sessions": [{"tau_lower": None}]}}) is None
        True
    """
    values = [s["tau_lower"] for s in sessions_of(record) if isinstance(s.get("tau_lower"), (int, float))]
    return float(values[-1]) if values else None


def threshold_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """The last session's tau_lower of every cell with a lower bound, per seed, against the paper's."""
    rows = []
    for env in envs:
        for algo in algos:
            runs = groups.get((env, algo), [])
            values = [v for v in (last_tau_lower(r) for r in runs) if v is not None]
            if not values:
                continue
            paper = TAU_LOWER_CONVERGED.get(runs[0]["task"])
            seeds = ", ".join(f"{v:.3f}" for v in values)
            rows.append(f"| {env} | {algo} | {np.median(values):.3f} | {seeds} | "
                        f"{'–' if paper is None else f'{paper:g}'} |")  # fmt: skip
    return section(
        "Lower threshold tau_lower at the last feedback session",
        "Per seed (in seed order) and their median; the paper's convergence value is from its "
        "fixed-lower-bound comparison (0.972 Walker, 0.711 Button Press).",
        ["env", "algo", "median", "per seed", "paper"], rows,
    )  # fmt: skip


def session_flips(session: Mapping[str, Any]) -> tuple[float, float] | None:
    """``(labels flipped, net labels corrected)`` of one session's diagnostics; ``None`` if it has none.

    A flip of a wrong label corrects it, a flip of a right one makes it wrong: the net is
    ``flipped * (2 * flip_accuracy - 1)``.

    Example:
        >>> session_flips({"labels": 100, "flipped_frac": 0.21, "flip_accuracy": 2 / 3})
        (21.0, 7.0)
        >>> session_flips({"labels": 100, "flipped_frac": 0.0, "flip_accuracy": None})
        (0.0, 0.0)
    """
    labels, share = session.get("labels"), session.get("flipped_frac")
    if not isinstance(labels, int | float) or not isinstance(share, int | float):
        return None
    flipped = round(float(labels) * float(share), 6)
    accuracy = session.get("flip_accuracy")
    if not flipped or not isinstance(accuracy, int | float):
        return flipped, 0.0
    return flipped, round(flipped * (2 * float(accuracy) - 1), 6)


def first_session_flips_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """Flips of the first session (the warm-started reward model) against the later ones, per cell mean."""
    rows = []
    for env in envs:
        for algo in algos:
            first, later = [], []
            for record in groups.get((env, algo), []):
                flips = [session_flips(s) for s in sessions_of(record)]
                if not flips or flips[0] is None:
                    continue
                first.append(flips[0])
                rest = [f for f in flips[1:] if f is not None]
                later += [tuple(np.mean(rest, axis=0))] if rest else []
            if not any(f[0] for f in first + later):  # an algorithm that never flips
                continue
            cells = [f"{np.mean([f[i] for f in part]):.1f}" if part else "–" for part in (first, later)
                     for i in (0, 1)]  # fmt: skip
            rows.append(f"| {env} | {algo} | {len(first)} | " + " | ".join(cells) + " |")
    return section(
        "Flips of the first feedback session (the warm-started reward model)",
        "Labels flipped and net labels corrected (flips of wrong labels minus flips of right ones, from the "
        "env's evaluation-only `feedback_log()`), mean over cells; later sessions: the mean per session. "
        "Algorithms that never flip are left out.",
        ["env", "algo", "cells", "session 1 flipped", "session 1 net corrected", "later flipped",
         "later net corrected"], rows,
    )  # fmt: skip


def timing_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """Minutes per cell and the share of each part of it (means over seeds), per env and algorithm."""
    parts = list(dict.fromkeys(
        name for runs in groups.values() for r in runs for name, v in _reported_seconds(r).items() if v > 0
    ))  # fmt: skip
    columns = [*parts, "other", "runner eval"] if parts else ["runner eval"]
    rows = []
    for env in envs:
        for algo in algos:
            runs = [r for r in groups.get((env, algo), []) if (r.get("seconds") or {}).get("total")]
            if not runs:
                continue
            shares = [
                mean_or_dash([100 * v for r in runs if (v := _share(r, name)) is not None], "{:.0f}%")
                for name in columns
            ]
            minutes = np.mean([r["seconds"]["total"] for r in runs]) / 60
            rows.append(f"| {env} | {algo} | {len(runs)} | {minutes:.1f} | " + " | ".join(shares) + " |")
    return section(
        "Where a cell's time goes",
        "Wall-clock minutes per cell (mean over seeds) and the share of them each part took (mean over "
        "seeds): the parts the algorithm reports in `diagnostics()[\"seconds\"]` (each second in one "
        "part; parts no cell spent time in are left out), `other` what they leave out (the loop, "
        "logging), and `runner eval`, the runner's evaluation episodes and held-out reward measurements, "
        "which run inside the training env's steps (rime_agent counts them in its `env_steps`). \"–\": "
        "the algorithm reports no parts "
        "(or its cells are from a commit before they were recorded). Minutes depend on the machine that "
        "ran a cell, which may differ between sessions: compare the shares, or cells run side by side.",
        ["env", "algo", "cells", "minutes", *columns], rows,
    )  # fmt: skip


def _reported_seconds(record: Mapping[str, Any]) -> dict[str, float]:
    """The algorithm's own seconds per part (``diagnostics()["seconds"]``), numbers only."""
    seconds = (record.get("diagnostics") or {}).get("seconds") or {}
    return {k: float(v) for k, v in seconds.items() if isinstance(v, int | float) and not isinstance(v, bool)}


def _share(record: Mapping[str, Any], name: str) -> float | None:
    """The share of the record's wall-clock that ``name`` took (``other``: what no part accounts for)."""
    total = record["seconds"]["total"]
    if name == "runner eval":
        return (record["seconds"].get("eval", 0.0) + record["seconds"].get("heldout", 0.0)) / total
    parts = _reported_seconds(record)
    if not parts:
        return None
    if name == "other":
        return max(0.0, total - sum(parts.values())) / total
    return parts.get(name, 0.0) / total
