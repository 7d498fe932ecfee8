"""What a run shows while it trains: a line per feedback session and per evaluation, a bar on a terminal.

The lines go to whatever ``report`` the caller gives :class:`rime_agent.RIME` (``rime-train`` prints
them; the library and the benchmark runner stay quiet). The tqdm bar is drawn only when stderr is a
terminal (:func:`pbrl_envs.progress.bar_wanted`, which ``pbrl-bench run`` uses too).

Example:
    >>> print(session_line({"session": 2, "step": 5800, "asked": 100, "skipped": 0, "labels": 200,
    ...                     "tau_lower": 0.896, "trusted_frac": 0.805, "flipped_frac": 0.07,
    ...                     "train_accuracy": 0.99, "epochs": 12}))
    session 2, step 5800: 200 labels (+100, 0 skipped), train acc 99.0%, tau_lower 0.896, trusted 80.5%, ...
    >>> print(evaluation_line(10000, "return", 114.7, 5))
    eval at step 10000: return 114.7 (5 episodes)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


def session_line(row: Mapping[str, Any]) -> str:
    """One line of a feedback session's row (the discriminator's parts only where it is on)."""
    line = (
        f"session {row['session']}, step {row['step']}: {row['labels']} labels (+{row['asked']}, "
        f"{row['skipped']} skipped), train acc {_percent(row.get('train_accuracy'))}"
    )
    tau = row.get("tau_lower")
    if tau is not None and not math.isnan(tau):
        line += (
            f", tau_lower {tau:.3f}, trusted {_percent(row.get('trusted_frac'))}, "
            f"flipped {_percent(row.get('flipped_frac'))}"
        )
    return line


def evaluation_line(step: int, metric: str, value: float, episodes: int) -> str:
    """One line of an evaluation."""
    return f"eval at step {step}: {metric} {value:.1f} ({episodes} episodes)"


def _percent(value: Any) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{100 * value:.1f}%"
