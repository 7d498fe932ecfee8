"""Does the reward track predict the RL track? Rank correlation of the two on the same task and noise.

A reward-track learner is matched to the RL track's algorithm whose reward learning it is
(:data:`DEFAULT_MATCH`: ``pebble`` is ``pebble``, the track's ``rime``, RIME's discriminator without the
warm start, is ``rime-no-ws``, full RIME (``RimeWarmStart``) is ``rime``...; ``match`` adds or replaces
pairs). A *point*
is one learner on one ``(task, teacher)`` that both tracks ran: its reward-track metric (held-out
agreement by default) over the track's seeds, and its algorithm's final return (``final``: the RL
record's return or success rate) over the RL seeds.

Within each ``(task, teacher)`` group both tracks rank the group's learners (average ranks for ties).
The **pooled within-group Spearman** is the correlation of the two rankings, each centred on its group's
mean rank, over every point of every group: a group of two learners counts as one pair that the two
tracks order the same way (+) or not (-), a group whose RL returns are all equal adds nothing (the RL
track cannot tell its learners apart). Its 95% interval is a percentile bootstrap that resamples each
point's reward-track seeds and its RL seeds, independently and with replacement, from a seeded
``np.random.Generator``. Each group's own Spearman (three learners or more) and every pair of learners
the two tracks order differently (a *disagreement*) are listed too.

Example:
    >>> pebble, rime = ("Walker-walk", "mistake0.3", "pebble"), ("Walker-walk", "mistake0.3", "rime")
    >>> track = {pebble: [0.70, 0.72], rime: [0.75, 0.77]}
    >>> rl = {pebble: [300.0, 320.0], rime: [400.0, 380.0]}
    >>> found = correlate(track, rl, repetitions=200)
    >>> found.spearman, found.disagreements
    (1.0, ())
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_MATCH: Mapping[str, str] = {
    "pebble": "pebble", "rime": "rime-no-ws", "rime_agent.reward_learners:RimeWarmStart": "rime",
    "rime-ws": "rime", "adt": "pebble-adt", "mae": "pebble-mae", "tce": "pebble-tce", "ls": "pebble-ls",
}  # fmt: skip
"""Reward-track learner (its full name) -> the RL track's algorithm with that reward learning (full RIME,
``RimeWarmStart``, by its ``module:attr`` and the entry-point name ``rime-ws`` it would have)."""

Key = tuple[str, str, str]
"""``(task, teacher, learner)``."""


@dataclass(frozen=True)
class Group:
    """One ``(task, teacher)`` that both tracks ran, its learners in the reward track's order (best first).

    Attributes:
        task: The task.
        teacher: The teacher's canonical spec.
        learners: The learners, by the reward track's mean metric, best first.
        track: The reward track's mean metric of each learner.
        rl: The RL track's mean final return of each learner's algorithm.
        spearman: The group's Spearman of the two (``None``: under three learners, or a constant one).
    """

    task: str
    teacher: str
    learners: tuple[str, ...]
    track: tuple[float, ...]
    rl: tuple[float, ...]
    spearman: float | None


@dataclass(frozen=True)
class Prediction:
    """What :func:`correlate` found.

    Attributes:
        spearman: The pooled within-group Spearman (``None``: no group ranks two learners apart in both).
        low: Its bootstrap interval's lower end (``None`` with ``spearman``).
        high: Its upper end.
        groups: Every group, in task then teacher order.
        disagreements: ``(task, teacher, better by the track, worse by the track)`` for each pair the RL
            track orders the other way round (an RL tie is no disagreement).
        points: Points in all.
    """

    spearman: float | None
    low: float | None
    high: float | None
    groups: tuple[Group, ...]
    disagreements: tuple[tuple[str, str, str, str], ...]
    points: int


def _ranks(values: np.ndarray) -> np.ndarray:
    from pbrl_envs.reward_track.metrics import _ranks as ranks

    return ranks(values)


def pooled_spearman(groups: Sequence[tuple[np.ndarray, np.ndarray]]) -> float | None:
    """The correlation of within-group centred ranks over every group ``(track means, RL means)``.

    A group of one learner, or one that either side ties throughout, is left out; ``None`` if none is left.
    """
    a, b = [], []
    for track, rl in groups:
        if len(track) < 2 or np.all(track == track[0]) or np.all(rl == rl[0]):
            continue  # a side that ties the whole group cannot rank it
        ta, rb = _ranks(track), _ranks(rl)
        a.append(ta - ta.mean())
        b.append(rb - rb.mean())
    if not a:
        return None
    x, y = np.concatenate(a), np.concatenate(b)
    scale = float(np.sqrt((x * x).sum() * (y * y).sum()))
    return None if scale == 0 else float((x * y).sum() / scale)


def correlate(
    track: Mapping[Key, Sequence[float]], rl: Mapping[Key, Sequence[float]], seed: int = 0,
    repetitions: int = 2000,
) -> Prediction:  # fmt: skip
    """The pooled within-group Spearman of ``track`` and ``rl`` (per-seed values of matched points).

    Raises:
        ValueError: A point with no value on one side, or a value that is not finite (one line).
    """
    keys = sorted(set(track) & set(rl))
    for key in keys:
        for side, values in (("reward-track", track[key]), ("RL", rl[key])):
            array = np.asarray(values, np.float64)
            if array.size == 0 or not np.isfinite(array).all():
                raise ValueError(f"{key}: the {side} values must be finite and not empty, got {list(values)}")
    by_group: dict[tuple[str, str], list[Key]] = defaultdict(list)
    for key in keys:
        by_group[key[:2]].append(key)

    def means(draw: np.random.Generator | None) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for members in by_group.values():
            sides = []
            for source in (track, rl):
                rows = [np.asarray(source[k], np.float64) for k in members]
                pick = (lambda v: v) if draw is None else (lambda v: v[draw.integers(len(v), size=len(v))])
                sides.append(np.array([pick(v).mean() for v in rows]))
            out.append((sides[0], sides[1]))
        return out

    estimate = pooled_spearman(means(None))
    low = high = None
    if estimate is not None:
        rng = np.random.default_rng([seed, 0x5EA4])
        samples = [s for _ in range(repetitions) if (s := pooled_spearman(means(rng))) is not None]
        low, high = (float(q) for q in np.percentile(samples, [2.5, 97.5]))
    groups, disagreements = [], []
    for (task, teacher), members in by_group.items():
        t, r = means(None)[list(by_group).index((task, teacher))]
        order = np.argsort(-t, kind="stable")
        names = tuple(members[i][2] for i in order)
        group_rho = _group_spearman(t, r)
        groups.append(
            Group(task, teacher, names, tuple(t[order].tolist()), tuple(r[order].tolist()), group_rho)
        )
        for i, j in itertools.combinations(order, 2):
            if t[i] != t[j] and r[i] != r[j] and (t[i] > t[j]) != (r[i] > r[j]):
                disagreements.append((task, teacher, members[i][2], members[j][2]))
    return Prediction(estimate, low, high, tuple(groups), tuple(disagreements), len(keys))


def _group_spearman(track: np.ndarray, rl: np.ndarray) -> float | None:
    if len(track) < 3:
        return None
    from pbrl_envs.reward_track.metrics import spearman

    return spearman(track, rl)


def rl_finals(folders: Sequence[str | Path], match: Mapping[str, str]) -> dict[Key, list[float]]:
    """``(task, teacher, learner) -> final returns by seed`` of the RL sweep folders' matched algorithms.

    Raises:
        ValueError: A folder holds no RL sweep, or two folders hold the same algorithm, env and seed.
    """
    from pbrl_envs.benchmark.sweep import read_records

    out: dict[Key, list[float]] = defaultdict(list)
    seen: dict[tuple[str, str, int], Path] = {}
    for folder in map(Path, folders):
        if not (folder / "sweep.json").is_file():
            raise ValueError(f"--rl {folder}: no sweep.json; give the folder of a pbrl-bench run sweep")
        records, _ = read_records(folder)
        for record in records:
            cell = record["cell"]
            key = (cell["algo"], cell["env_id"], int(cell["seed"]))
            if key in seen:
                raise ValueError(
                    f"--rl {seen[key]} and {folder} both hold {key[0]} on {key[1]}, seed {key[2]}"
                )
            seen[key] = folder
            for learner, algo in match.items():
                if algo == cell["algo"] and record.get("pbrl", True):
                    out[(record["task"], record["teacher"], learner)].append(float(record["final"]))
    return dict(out)


def track_values(records: Sequence[Mapping[str, Any]], metric: str = "agreement") -> dict[Key, list[float]]:
    """``(task, teacher, learner) -> the metric by seed`` of reward-track records (``None`` left out)."""
    out: dict[Key, list[float]] = defaultdict(list)
    for record in sorted(records, key=lambda r: r["cell"]["seed"]):
        value = record["metrics"].get(metric)
        if value is not None:
            out[(record["cell"]["task"], record["teacher"], record["cell"]["learner"])].append(float(value))
    return dict(out)


def prediction_section(found: Prediction, folders: Sequence[str | Path], metric: str) -> list[str]:
    """The report's section: the pooled Spearman with its interval, each group, each disagreement."""
    lines = ["## Does it predict the RL track?", "",
             f"RL sweeps: {', '.join(f'`{f}`' for f in folders)}. Reward-track {metric} against the RL "
             "track's final return, learner by learner on the same task and teacher (see "
             "`pbrl_envs.reward_track.predict`).", ""]  # fmt: skip
    if found.spearman is None:
        return [*lines, f"No task and teacher ranks two learners apart in both tracks ({found.points} "
                "matched points): no correlation to report.", ""]  # fmt: skip
    groups = f"{len(found.groups)} group{'' if len(found.groups) == 1 else 's'}"
    lines += [f"**Pooled within-group Spearman: {found.spearman:.2f} [{found.low:.2f}, {found.high:.2f}]** "
              f"(95% bootstrap over both tracks' seeds; {found.points} points in {groups}).", "",
              "| task | teacher | learners, best first by the reward track | reward track | RL final | "
              "Spearman |", "|---|---|---|---|---|---|"]  # fmt: skip
    for g in found.groups:
        rho = "–" if g.spearman is None else f"{g.spearman:.2f}"
        lines.append(f"| {g.task} | {g.teacher} | {', '.join(g.learners)} | "
                     f"{', '.join(f'{v:.3f}' for v in g.track)} | {', '.join(f'{v:.3g}' for v in g.rl)} | "
                     f"{rho} |")  # fmt: skip
    lines.append("")
    if found.disagreements:
        listed = [f"- {t}, {teacher}: {a} vs {b}" for t, teacher, a, b in found.disagreements]
        lines += ["Where they disagree (the reward track puts the first learner ahead, the RL track the "
                  "second):", "", *listed]  # fmt: skip
    else:
        lines.append("The two tracks order every pair of learners the same way (or the RL track ties them).")
    return [*lines, ""]
