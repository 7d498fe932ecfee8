"""The report's "what ran" section: which variant each rime_agent cell is, read from its resolved config.

Issue 40 changed what the names run: ``rime``'s warm start became the official code's (``warm_start.target
official``, the raw k-NN distance) where it was the paper's (old records have no ``warm_start.target`` and
``pretrain.log_distance true``), ``pebble`` became ``train_PEBBLE.py`` (0.97 stop, no minimum, no lr
warm-up) where it was RIME's schedule with the components off (now ``rime-components-off``), and both take
100 SAC updates after pre-training (``pretrain.updates_after_pretraining``; absent: 1). So a report that
joins folders of both times says, per env and algorithm, what its cells ran: the variant in words, the
k-NN reward, the stop rule, the lr warm-up and its regime (the session whose epochs first train at the
full rate, and the new labels' share of that session's data), the labels, the updates after pre-training
and the reward-training epochs at loss ln 2 (every logit 0: a collapsed ensemble) in each cell's
``work/epochs.csv`` (:func:`epoch_losses`, shared with ``benchmarks/reward_saturation.py``). Cells of one
row that differ are listed as "mixed", with their seeds. Only records with rime_agent's resolved config
(its ``warm_start`` and ``reward`` sections) have a row.

Example:
    >>> config = {"algo": "pebble", "pretrain": {"log_distance": True}, "warm_start": {"enabled": False},
    ...           "denoise": {"lower_bound": False, "upper_bound": False},
    ...           "reward": {"stop_accuracy": 0.98, "min_epochs": 7, "max_epochs": 10, "warmup_epochs": 17},
    ...           "feedback": {"total": 300, "per_session": 100}}
    >>> sessions = [{"session": k, "epochs": 10, "labels": 100 * k} for k in (1, 2, 3)]
    >>> record = {"cell": {"algo": "pebble", "env_id": "E", "seed": 0}, "resolved_config": config,
    ...           "diagnostics": {"sessions": sessions}}
    >>> row = runs_table({("E", "pebble"): [record]}, ["E"], ["pebble"], [])[-2].strip("| ").split(" | ")
    >>> row[3:6]
    ["RIME's schedule, components off (pebble before issue 40)", 'log', '0.98, 7–10']
    >>> row[6:]
    ['17', 'session 2, new labels 50%', '300 (100 × 3)', '1', '–']
    >>> regime(35, [10, 10, 10, 10, 10])  # epochs 0-34 warm up: epoch 35 is session 4's sixth
    4
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pbrl_envs.benchmark.cell import Cell
from pbrl_envs.benchmark.markdown import section
from pbrl_envs.benchmark.session_tables import sessions_of

LN2_TOLERANCE = 1e-3
"""An epoch whose loss is within this of ln 2 trained a collapsed ensemble (every preference logit 0)."""

COLUMNS = (
    "env", "algo", "cells", "variant", "k-NN reward", "stop (accuracy, epochs)", "lr warm-up",
    "full lr from", "labels (per session × sessions)", "SAC updates after pre-training", "epochs at ln 2",
)  # fmt: skip


def epoch_losses(cell: Path) -> dict[int, float]:
    """A rime_agent cell's reward-training losses by run-wide epoch (``cell/work/epochs.csv``).

    Raises:
        FileNotFoundError: If the cell has no ``work/epochs.csv``.
    """
    with open(Path(cell) / "work" / "epochs.csv", newline="") as f:
        return {int(row["epoch"]): float(row["loss"]) for row in csv.DictReader(f)}


def epochs_at_ln2(losses: Iterable[float]) -> int:
    """How many of ``losses`` are within :data:`LN2_TOLERANCE` of ln 2."""
    return sum(abs(loss - math.log(2)) < LN2_TOLERANCE for loss in losses)


def rime_config(record: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """A record's resolved rime_agent config (``None`` for another algorithm's or a record without one)."""
    config = record.get("resolved_config")
    if (
        isinstance(config, Mapping)
        and isinstance(config.get("warm_start"), Mapping)
        and isinstance(config.get("reward"), Mapping)
    ):
        return config
    return None


def variant(config: Mapping[str, Any]) -> str:
    """What a resolved config runs, in words (the README's algorithm table).

    A config without ``warm_start.target`` predates issue 40: it ran the paper's warm start, and a PEBBLE
    name then meant RIME's reward schedule with the components off.
    """
    ws, denoise, reward = config["warm_start"], config.get("denoise", {}), config["reward"]
    old = "target" not in ws
    switches = (bool(ws.get("enabled")), bool(denoise.get("lower_bound")), bool(denoise.get("upper_bound")))
    warm = "official warm start" if ws.get("target", "paper") == "official" else "paper's warm start"
    algo = config.get("algo", "?")
    if all(switches):
        base = f"RIME, {warm}"
    elif not any(switches):
        if _pebble_schedule(reward):
            base = "PEBBLE (train_PEBBLE.py: 0.97 stop, no warm-up)"
        elif algo == "rime-components-off":
            base = "RIME's schedule, components off"
        else:
            base = f"RIME's schedule, components off ({algo}" + (
                " before issue 40)" if old else ", overridden)"
            )
    else:
        parts = [warm, "tau_lower", "tau_upper"]
        base = "RIME ablation: " + " + ".join(p for p, on in zip(parts, switches, strict=True) if on)
    if all(switches) and old and algo == "rime":
        base += " (rime before issue 40)"
    extras = [name for key, name in (("surf", "SURF"), ("rune", "RUNE"), ("mrn", "MRN"))
              if (config.get(key) or {}).get("enabled")]  # fmt: skip
    if denoise.get("adt"):
        extras.append("ADT")
    if reward.get("loss", "ce") != "ce":
        extras.append({"mae": "MAE", "tce": "t-CE", "label_smoothing": "label smoothing"}.get(
            reward["loss"], reward["loss"]))  # fmt: skip
    if denoise.get("semantics", "official") != "official":
        extras.append(f"{denoise['semantics']} denoising semantics")
    if reward.get("reset_dead_members"):
        extras.append("dead-member resets")
    return " + ".join([base, *extras])


def regime(warmup_epochs: int, epochs: Sequence[int]) -> int | None:
    """The session (from 1) whose epochs first train at the full learning rate; ``None`` if none does.

    The warm-up is linear from 0 over ``warmup_epochs`` epochs counted over the run (README deviation
    12): the epoch of run-wide index ``warmup_epochs`` (from 0) is the first at the full rate. ``epochs``:
    each session's epoch count, in order.
    """
    done = 0
    for session, count in enumerate(epochs, start=1):
        done += count
        if done > warmup_epochs:
            return session
    return None


def runs_table(
    groups: Mapping, envs: Sequence[str], algos: Sequence[str], folders: Sequence[str | Path]
) -> list[str]:
    """Per env and rime_agent algorithm: what its cells ran (nothing where no record has such a config).

    Args:
        groups: The report's records by ``(env id, algo)``.
        envs: The report's envs, in order.
        algos: The report's algorithms, in order.
        folders: The sweep folders the records came from, searched for each cell's ``work/epochs.csv``.
    """
    rows = []
    for env in envs:
        for algo in algos:
            runs = [r for r in groups.get((env, algo), []) if rime_config(r) is not None]
            if not runs:
                continue
            cells = [_mixed(runs, column) for column in _COLUMNS] + [_ln2(runs, folders)]
            rows.append(f"| {env} | {algo} | {len(runs)} | " + " | ".join(cells) + " |")
    return section(
        "What each algorithm ran (rime_agent cells)",
        "Read from each cell's resolved config (issue 40 changed what `rime` and `pebble` run; "
        "`rime_agent/README.md`, the algorithm table and deviations 12-17). `variant`: a record without "
        "`warm_start.target` predates issue 40 (the paper's warm start; a PEBBLE name then ran RIME's "
        "schedule with the components off, today's `rime-components-off`). `k-NN reward`: the pre-training "
        "reward, the raw k-NN distance or its log. `stop`: a session stops at the first epoch whose "
        "training accuracy exceeds the threshold, after the fewest and at most the most epochs. `lr "
        "warm-up`: epochs of the reward model's linear learning-rate warm-up, counted over the run. `full "
        "lr from`: the session whose epochs first train at the full rate (mean over seeds) and the share "
        "of that session's labels that were new: a small budget reaches it early, with the new labels a "
        "large share; the paper's 200 sessions after tens of sessions, at a few percent. `labels`: the "
        "budget, per session, and the sessions run. `epochs at ln 2`: reward-training epochs whose loss "
        f"is within {LN2_TOLERANCE:g} of ln 2 (a collapsed ensemble) in the cells' `work/epochs.csv`, of "
        "all their epochs, and the cells with any (– without the file). `mixed`: the row's cells differ; "
        "each version with its seeds.",
        COLUMNS, rows,
    )  # fmt: skip


def _pebble_schedule(reward: Mapping[str, Any]) -> bool:
    return (
        reward.get("stop_accuracy") == 0.97
        and reward.get("min_epochs") == 1
        and not reward.get("warmup_epochs")
    )


def _knn(config: Mapping[str, Any]) -> str:
    log = config.get("pretrain", {}).get("log_distance")
    if log is None:  # unresolved: the log only with the paper's warm start (rime_agent.presets)
        log = config["warm_start"].get("target", "paper") == "paper"
    return "log" if log else "raw"


def _stop(config: Mapping[str, Any]) -> str:
    surf = config.get("surf") or {}
    if surf.get("enabled") and "budget_epochs" in surf:  # SURF took the stop rule before its fixed budget
        return f"SURF's fixed budget: {surf['budget_epochs']} × labels / 128 minibatches"
    reward = config["reward"]
    low, high = reward.get("min_epochs"), reward.get("max_epochs")
    return f"{reward.get('stop_accuracy'):g}, " + (f"{high}" if low == high else f"{low}–{high}")


def _warmup(config: Mapping[str, Any]) -> int | None:
    """``reward.warmup_epochs``: 0 for a config from before the warm-up (2026-12-15); ``None`` unresolved."""
    value = config["reward"].get("warmup_epochs", 0)
    return None if value is None else int(value)


def _warmup_text(config: Mapping[str, Any]) -> str:
    if "warmup_epochs" not in config["reward"]:
        return "none (predates it)"
    value = _warmup(config)
    return "–" if value is None else "none" if value == 0 else str(value)


def _labels(record: Mapping[str, Any]) -> str:
    feedback = rime_config(record).get("feedback", {})  # type: ignore[union-attr]
    total, per = feedback.get("total"), feedback.get("per_session")
    sessions = len(sessions_of(record))
    total_text = "?" if total is None else f"{total:,}"
    return f"{total_text} ({per} × {sessions})"


def _updates(config: Mapping[str, Any]) -> str:
    return str(config.get("pretrain", {}).get("updates_after_pretraining", 1))


def _full_rate(record: Mapping[str, Any]) -> tuple[int | None, float | None, int]:
    """(session reaching the full rate, the new labels' share of its data, the run's epochs)."""
    warmup = _warmup(rime_config(record))  # type: ignore[arg-type]
    sessions = sessions_of(record)
    epochs = [int(s.get("epochs") or 0) for s in sessions]
    at = regime(warmup or 0, epochs)
    if at is None:
        return None, None, sum(epochs)
    labels = [s.get("labels") for s in sessions]
    now, before = labels[at - 1], labels[at - 2] if at > 1 else 0
    share = None if now is None or before is None or not now else (now - before) / now
    return int(sessions[at - 1].get("session", at)), share, sum(epochs)


def _regime_key(record: Mapping[str, Any]) -> tuple[Any, ...]:
    warmup = _warmup(rime_config(record))  # type: ignore[arg-type]
    if not warmup:
        return ("none" if warmup == 0 else "–",)
    if not any("epochs" in s for s in sessions_of(record)):
        return ("–",)
    return (warmup, _full_rate(record)[0] is not None)


def _regime_text(runs: Sequence[Mapping[str, Any]]) -> str:
    key = _regime_key(runs[0])
    if len(key) == 1:
        return key[0]
    measured = [_full_rate(r) for r in runs]
    if not key[1]:
        return f"not reached ({_range([m[2] for m in measured])} epochs)"
    text = f"session {_range([m[0] for m in measured])}"
    shares = [m[1] for m in measured if m[1] is not None]
    return text + (f", new labels {sum(shares) / len(shares):.0%}" if shares else "")


_Column = tuple[Callable[[Mapping[str, Any]], Any], Callable[[Sequence[Mapping[str, Any]]], str]]


def _by_config(render: Callable[[Mapping[str, Any]], Any]) -> _Column:
    key = lambda record: render(rime_config(record))  # noqa: E731
    return key, lambda runs: str(key(runs[0]))


_COLUMNS: tuple[_Column, ...] = (
    _by_config(variant),
    _by_config(_knn),
    _by_config(_stop),
    _by_config(_warmup_text),
    (_regime_key, _regime_text),
    (_labels, lambda runs: _labels(runs[0])),
    _by_config(_updates),
)
"""Each column's (key of a record: cells with equal keys are one version, text of such a version)."""


def _mixed(runs: Sequence[Mapping[str, Any]], column: _Column) -> str:
    """The column's text for the row's cells: one version's, or each version's with its seeds."""
    key, text = column
    versions: dict[Any, list[Mapping[str, Any]]] = {}
    for record in runs:
        versions.setdefault(key(record), []).append(record)
    if len(versions) == 1:
        return text(runs)
    return "mixed: " + "; ".join(f"{text(part)} ({_seeds(part)})" for part in versions.values())


def _ln2(runs: Sequence[Mapping[str, Any]], folders: Sequence[str | Path]) -> str:
    """Epochs at ln 2 of all the cells' epochs, and the cells with any; "–" where no cell has the file."""
    counted = []
    for record in runs:
        cell = cell_folder(record, folders)
        if cell is not None and (cell / "work" / "epochs.csv").is_file():
            losses = epoch_losses(cell).values()
            counted.append((epochs_at_ln2(losses), len(losses)))
    if not counted:
        return "–"
    text = (f"{sum(n for n, _ in counted):,} of {sum(t for _, t in counted):,} "
            f"({sum(n > 0 for n, _ in counted)} of {len(counted)} cells)")  # fmt: skip
    missing = len(runs) - len(counted)
    return text + (f"; {missing} without epochs.csv" if missing else "")


def cell_folder(record: Mapping[str, Any], folders: Sequence[str | Path]) -> Path | None:
    """The folder of a record's cell among the sweep ``folders`` (``None`` where none holds it).

    Its name is that of the runner's ``work_dir`` (``algorithm_config``), else the cell's key; where
    several folders hold a cell of that name (a folder included beside its older version), the one whose
    ``record.json`` started and finished when this record did.
    """
    if not folders:
        return None
    work = (record.get("algorithm_config") or {}).get("work_dir")
    if work:
        name = Path(work).parent.name
    else:
        cell, config = record["cell"], rime_config(record) or {}
        name = Cell(algo=config.get("algo", cell["algo"]), env_id=cell["env_id"], seed=cell["seed"]).key
    found = [
        Path(f) / "cells" / name for f in folders if (Path(f) / "cells" / name / "record.json").is_file()
    ]
    if len(found) > 1:
        when = (record.get("started"), record.get("finished"))
        found = [c for c in found if _when(json.loads((c / "record.json").read_text())) == when]
    return found[0] if len(found) == 1 else None


def _when(record: Mapping[str, Any]) -> tuple[Any, Any]:
    return record.get("started"), record.get("finished")


def _range(values: Sequence[float]) -> str:
    low, high = min(values), max(values)
    if low == high:
        return f"{low:g}"
    return f"{sum(values) / len(values):.1f} ({low:g}–{high:g})"


def _seeds(runs: Sequence[Mapping[str, Any]]) -> str:
    seeds = [str(r["cell"]["seed"]) for r in runs]
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(seeds)
