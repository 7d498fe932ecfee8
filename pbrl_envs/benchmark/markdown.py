"""Markdown pieces of the report: a titled table section and a formatted mean."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def section(title: str, note: str, columns: Sequence[str], rows: Sequence[str]) -> list[str]:
    """A report section: heading, note and a Markdown table of ``rows`` (nothing at all without rows)."""
    if not rows:
        return []
    header = "| " + " | ".join(columns) + " |"
    return [f"## {title}", "", note, "", header, "|" + "---|" * len(columns), *rows, ""]


def mean_or_dash(values: Sequence[float], form: str) -> str:
    """The mean of ``values`` formatted by ``form``, or "–" for none."""
    return form.format(np.mean(values)) if values else "–"
