"""Markdown pieces of the report: a titled table section, formatted means and a counted noun."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pbrl_envs.benchmark.stats import mean_and_std


def section(title: str, note: str, columns: Sequence[str], rows: Sequence[str]) -> list[str]:
    """A report section: heading, note and a Markdown table of ``rows`` (nothing at all without rows)."""
    if not rows:
        return []
    header = "| " + " | ".join(columns) + " |"
    return [f"## {title}", "", note, "", header, "|" + "---|" * len(columns), *rows, ""]


def mean_or_dash(values: Sequence[float], form: str) -> str:
    """The mean of ``values`` formatted by ``form``, or "–" for none."""
    return form.format(np.mean(values)) if values else "–"


def mean_std(values: Sequence[float]) -> str:
    """``"mean ± std"`` to one decimal; the mean alone for one value, whose spread is unknown, not 0."""
    mean, std = mean_and_std(np.asarray(values, dtype=float))
    return f"{mean:.1f}" if len(values) == 1 else f"{mean:.1f} ± {std:.1f}"


def plural(n: int, noun: str) -> str:
    """``"1 seed"``, ``"3 seeds"``."""
    return f"{n} {noun}" + ("s" if n != 1 else "")
