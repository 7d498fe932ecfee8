"""The report's reward-quality section: held-out agreement next to the trained-on ``rational_agreement``.

Each PbRL cell's record holds the runner's measurements of its learned reward on held-out pairs
(``record["heldout"]``, :mod:`pbrl_envs.benchmark.heldout`); an algorithm's ``rational_agreement``
(``diagnostics()["sessions"]``) is measured on the labels it trained on. Side by side they tell learning
from memorising the teacher's noise.

Example:
    >>> row = {"session": 1, "step": 266, "end": False, "pairs": 1000, "agreement": 0.6, "clear_pairs": 600,
    ...        "agreement_clear": 0.7, "saturated": None}
    >>> record = {"pbrl": True, "heldout": [row, {**row, "end": True, "agreement": 0.8}],
    ...           "diagnostics": {"sessions": [{"rational_agreement": 0.9}]}}
    >>> groups = {("E", "rime"): [record], ("E", "PrefSAC"): [{"pbrl": True, "heldout": None}]}
    >>> for line in heldout_table(groups, ["E"], ["rime", "PrefSAC"])[-3:-1]:
    ...     print(line)
    | E | rime | 1 | 1 | 0.900 | 0.600 | 0.700 | 0.800 | 0.700 | – |
    | E | PrefSAC | 0 | 0 | – | – | – | – | – | – |
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from pbrl_envs.benchmark.heldout import CLEAR_GAP
from pbrl_envs.benchmark.markdown import mean_or_dash, section
from pbrl_envs.benchmark.session_tables import sessions_of

COLUMNS = (
    "env", "algo", "cells", "sessions", "trained-on", "held-out", "held-out clear gap", "last",
    "last clear gap", "saturated",
)  # fmt: skip


def heldout_rows(record: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """A record's held-out measurements (none for an algorithm without a learned reward or an old record)."""
    return list(record.get("heldout") or [])


def heldout_table(groups: Mapping, envs: Sequence[str], algos: Sequence[str]) -> list[str]:
    """Per env and PbRL algorithm: held-out agreement, mean over sessions and seeds and at the last one.

    Nothing where no record holds a held-out measurement (reports of records from before the runner
    made them); "–" for the algorithms without a learned reward.
    """
    if not any(heldout_rows(r) for runs in groups.values() for r in runs):
        return []
    rows = []
    for env in envs:
        for algo in algos:
            runs = groups.get((env, algo), [])
            if not runs or not runs[0]["pbrl"]:
                continue
            measured = [m for m in map(heldout_rows, runs) if m]
            sessions = [row for m in measured for row in m if not row["end"]]
            last = [m[-1] for m in measured]
            trained = [s["rational_agreement"] for r in runs for s in sessions_of(r)
                       if _number(s.get("rational_agreement"))]  # fmt: skip
            means = [
                mean_or_dash([row[key] for row in part if _number(row[key])], "{:.3f}")
                for part, key in ((sessions, "agreement"), (sessions, "agreement_clear"), (last, "agreement"),
                                  (last, "agreement_clear"), (sessions, "saturated"))
            ]  # fmt: skip
            cells = [str(len(measured)), str(len(sessions)), mean_or_dash(trained, "{:.3f}"), *means]
            rows.append(f"| {env} | {algo} | " + " | ".join(cells) + " |")
    return section(
        "Reward quality on held-out pairs (mean over feedback sessions and seeds)",
        "The learned reward's agreement with the rational teacher on segment pairs of the cell's own "
        "training history that the algorithm never queried (at least 1,000 a session by default), measured "
        "by the runner after each feedback session and at the end (evaluation only); ties left out. "
        "`trained-on`: the algorithm's own `rational_agreement`, on the labels it trained on (a model that "
        "memorised the teacher's noise scores high there, not here). `clear gap`: pairs whose true returns "
        f"differ by at least {CLEAR_GAP:g} standard deviations of the history's segment returns. `last`: the "
        "run's last measurement (the end), mean over seeds. `saturated`: the share of saturated reward "
        "outputs, where the algorithm reports it. `cells`: those measured; \"–\": no learned `reward` "
        "method (or a record from before the runner measured it).",
        COLUMNS, rows,
    )  # fmt: skip


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
