"""The reward track's report: ``report.md`` and ``agreement_vs_noise.png`` for a reward sweep folder.

Per task x teacher x learner over seeds (mean ± sample std, the seed count where it is not the same
everywhere): held-out agreement with the rational labels, on all pairs and on clear-gap pairs; the
Spearman correlation of predicted and true held-out returns; the corruption detection of the learners
that report it; the seconds per session. Then the RL track's statistics
(:mod:`pbrl_envs.benchmark.stats`) of held-out agreement, per teacher over the tasks: the IQM with a 95%
stratified-bootstrap interval, and P(X > Y) for each pair of learners with its interval, each interval
from its own generator (:func:`pbrl_envs.benchmark.report.interval_rng`). The figure:
:func:`pbrl_envs.reward_track.figure.plot_agreement_vs_noise`.

Records that are not good records (:func:`pbrl_envs.reward_track.records.read_records`) are left out and
named in the report.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.benchmark.markdown import section
from pbrl_envs.benchmark.report import display_names, interval_rng
from pbrl_envs.benchmark.settings import int_at_least
from pbrl_envs.benchmark.stats import iqm, probability_of_improvement_per_task_interval, stratified_bootstrap
from pbrl_envs.benchmark.sweep import read_definition
from pbrl_envs.reward_track.records import read_records

Groups = Mapping[tuple[str, str, str], Sequence[Mapping[str, Any]]]
"""Records by ``(task, teacher, learner)``, each list ordered by seed."""


def write_report(
    out: str | Path, seed: int = 0, repetitions: int = 2000, rl: Sequence[str | Path] = (),
    match: Mapping[str, str] | None = None,
) -> Path:  # fmt: skip
    """Write ``out/report.md`` and ``out/agreement_vs_noise.png``; returns the report's path.

    With ``rl`` (RL sweep folders), the report ends with the prediction analysis
    (:mod:`pbrl_envs.reward_track.predict`): the reward track's ranking of the learners against the RL
    track's final returns of their algorithms (``match``: learner -> algorithm, added to
    :data:`~pbrl_envs.reward_track.predict.DEFAULT_MATCH`).

    Raises:
        FileNotFoundError: ``out`` holds no finished reward cell.
        ValueError: ``seed`` is not an int >= 0 or ``repetitions`` not one >= 1, or an ``rl`` folder
            holds no RL sweep.
    """
    for name, value, low in (("seed", seed, 0), ("repetitions", repetitions, 1)):
        if (allowed := int_at_least(low)(value)) is not None:
            raise ValueError(f"the bootstrap's {name} must be {allowed}, got {value!r}")
    out = Path(out)
    records, left_out = read_records(out)
    if not records:
        raise FileNotFoundError(f"{out} holds no finished reward cell (cells/*/record.json)")
    prediction = _prediction(records, rl, match, seed, repetitions)
    names = display_names(_learner_order(out, records))
    records = [{**r, "cell": {**r["cell"], "learner": names[r["cell"]["learner"]]}} for r in records]
    groups = group(records)
    learners = list(names.values())
    rows = list(
        dict.fromkeys((t, teacher) for t, teacher, _ in sorted(groups, key=lambda k: _row_order(groups, k)))
    )
    lines = _header(out, records) + [
        f"`{short}` is `{full}`." for full, short in names.items() if short != full
    ]
    if left_out:
        listed = [f"- `{path.relative_to(out)}`: {why}" for path, why in left_out.items()]
        lines += ["", f"Left out: {len(left_out)} record(s) that are not good records (a rerun runs them "
                  "again):", "", *listed]  # fmt: skip
    lines.append("")
    for metric, title, note in METRIC_TABLES:
        lines += metric_table(groups, rows, learners, metric, title, note)
    lines += detection_table(groups, rows, learners)
    lines += seconds_table(groups, rows, learners)
    lines += iqm_table(groups, learners, seed, repetitions)
    lines += improvement_table(groups, learners, seed, repetitions)
    from pbrl_envs.reward_track.figure import plot_agreement_vs_noise

    plot_agreement_vs_noise(groups, learners, out / "agreement_vs_noise.png")
    lines += ["## Figure", "", "![held-out agreement against noise rate](agreement_vs_noise.png)", ""]
    lines += prediction
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def group(records: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str, str], list[Mapping[str, Any]]]:
    """Records by ``(task, teacher, learner)``, each list ordered by seed."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for r in sorted(records, key=lambda r: r["cell"]["seed"]):
        groups[(r["cell"]["task"], r["teacher"], r["cell"]["learner"])].append(r)
    return dict(groups)


def _prediction(
    records: Sequence[Mapping[str, Any]], rl: Sequence[str | Path], match: Mapping[str, str] | None,
    seed: int, repetitions: int,
) -> list[str]:  # fmt: skip
    """The prediction section's lines (none without ``rl``), on the learners' full names."""
    if not rl:
        return []
    from pbrl_envs.reward_track import predict

    matched = {**predict.DEFAULT_MATCH, **(match or {})}
    finals = predict.rl_finals(rl, matched)
    found = predict.correlate(predict.track_values(records), finals, seed, repetitions)
    return predict.prediction_section(found, rl, "held-out agreement")


def _learner_order(out: Path, records: Sequence[Mapping[str, Any]]) -> list[str]:
    """The sweep file's learner order, then any others sorted; only learners with records."""
    present = {r["cell"]["learner"] for r in records}
    order = (read_definition(out) or {}).get("learners", [])
    return [lr for lr in order if lr in present] + sorted(present - set(order))


def _row_order(groups: Groups, key: tuple[str, str, str]) -> tuple[str, float, str]:
    return key[0], float(groups[key][0]["eps_mistake"]), key[1]


def _header(out: Path, records: Sequence[Mapping[str, Any]]) -> list[str]:
    plan = records[0]["plan"]
    commits = sorted({str(r["environment"].get("git_commit"))[:10] for r in records if "environment" in r})
    pools = {r["pool"]["id"]: r["pool"] for r in records}
    lines = [
        f"# Reward-learning track report: {out.name}", "",
        f"{len(records)} finished cells. Each learner gets {plan['labels']} labels in sessions of "
        f"{plan['per_session']} from the track's uniform sampler (the same pairs and teacher noise for "
        f"every learner of a seed), and is scored on up to {plan['heldout_pairs']} held-out pairs of "
        f"held-out episodes against the rational labels; clear-gap pairs are at least {plan['clear_gap']:g} "
        "held-out return stds apart. Git commit(s): " + ", ".join(commits) + ".", "",
        "| pool | content hash | policies | train / held-out segments |", "|---|---|---|---|",
    ]  # fmt: skip
    for pool_id, pool in pools.items():
        policies = ", ".join(pool["spec"]["policies"])
        lines.append(f"| {pool_id} | `{pool['content_hash'][:16]}` | {policies} | "
                     f"{pool['train_segments']} / {pool['heldout_segments']} |")  # fmt: skip
    return [*lines, ""]


def _values(runs: Sequence[Mapping[str, Any]], get: Callable[[Mapping[str, Any]], Any]) -> list[float]:
    return [float(v) for v in (get(r) for r in runs) if v is not None]


def _mean_std(values: Sequence[float], runs: int, form: str = "{:.3f}") -> str:
    """``mean ± std`` (sample std), the mean alone for one value; ``(n)`` where some runs had none."""
    if not values:
        return "–"
    text = form.format(np.mean(values))
    if len(values) > 1:
        text += " ± " + form.format(np.std(values, ddof=1))
    return text + (f" ({len(values)} of {runs})" if len(values) != runs else "")


METRIC_TABLES = (
    ("agreement", "Held-out agreement with the rational labels",
     "Share of held-out pairs (ties left out) the learned reward orders as the true returns do; mean ± std "
     "over seeds."),
    ("agreement_clear", "Held-out agreement on clear-gap pairs",
     "The same on the held-out pairs whose true returns are a clear gap apart."),
    ("spearman", "Spearman correlation of predicted and true held-out returns",
     "Over every held-out segment; – where a learner predicts one value for all."),
)  # fmt: skip


def metric_table(
    groups: Groups,
    rows: Sequence[tuple[str, str]],
    learners: Sequence[str],
    metric: str,
    title: str,
    note: str,
) -> list[str]:
    """One metric, a row per ``(task, teacher)`` and a column per learner."""
    lines = []
    for task, teacher in rows:
        cells = [_mean_std(_values(groups.get((task, teacher, lr), []), lambda r: r["metrics"][metric]),
                           len(groups.get((task, teacher, lr), []))) for lr in learners]  # fmt: skip
        lines.append(f"| {task} | {teacher} | " + " | ".join(cells) + " |")
    return section(title, note, ["task", "teacher", *learners], lines)


def detection_table(groups: Groups, rows: Sequence[tuple[str, str]], learners: Sequence[str]) -> list[str]:
    """Flagged share, precision and recall of the learners with the ``trusted``/``flipped`` hooks."""
    lines = []
    for task, teacher in rows:
        for learner in learners:
            runs = groups.get((task, teacher, learner), [])
            if not any(r["metrics"]["flagged"] is not None for r in runs):
                continue
            cells = [_mean_std(_values(runs, lambda r, k=k: r["metrics"][k]), len(runs))
                     for k in ("flagged", "detect_precision", "detect_recall")]  # fmt: skip
            noise = _mean_std(_values(runs, lambda r: r["labels"]["corrupted"]), len(runs))
            lines.append(f"| {task} | {teacher} | {learner} | {noise} | " + " | ".join(cells) + " |")
    return section(
        "Corruption detection (last session)",
        "Over the labels given so far: flagged = not trained on with the label as given; precision = "
        "corrupted among flagged, recall = flagged among corrupted; corrupted = the teacher's share.",
        ["task", "teacher", "learner", "corrupted", "flagged", "precision", "recall"], lines,
    )  # fmt: skip


def seconds_table(groups: Groups, rows: Sequence[tuple[str, str]], learners: Sequence[str]) -> list[str]:
    """Seconds per session (``fit_session`` alone) and per cell, by task, over teachers and seeds."""
    lines = []
    for task in dict.fromkeys(t for t, _ in rows):
        cells = []
        for learner in learners:
            runs = [r for (t, _, lr), rs in groups.items() if t == task and lr == learner for r in rs]
            per = _values(runs, lambda r: r["seconds"]["per_session"])
            total = _values(runs, lambda r: r["seconds"]["total"])
            cells.append("–" if not per else f"{np.mean(per):.2f} / {np.mean(total):.1f}")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return section(
        "Seconds per session / per cell",
        "Wall-clock seconds of `fit_session` per session, and of a whole cell (pool read, sampling, "
        "training, scoring), means over teachers and seeds; on a shared machine they vary.",
        ["task", *learners], lines,
    )  # fmt: skip


def _teachers(groups: Groups) -> list[str]:
    """The teachers of ``groups`` by mistake rate, then name."""
    eps = {teacher: float(runs[0]["eps_mistake"]) for (_, teacher, _), runs in groups.items()}
    return sorted(eps, key=lambda t: (eps[t], t))


def _scores(groups: Groups, teacher: str, tasks: Sequence[str], learner: str) -> list[np.ndarray]:
    """Per task, the learner's held-out agreements (the runs that have one)."""
    return [np.array(_values(groups.get((t, teacher, learner), []), lambda r: r["metrics"]["agreement"]))
            for t in tasks]  # fmt: skip


def iqm_table(groups: Groups, learners: Sequence[str], seed: int, repetitions: int) -> list[str]:
    """Per teacher and learner, the IQM of held-out agreement over its tasks with a 95% interval."""
    lines = []
    for teacher in _teachers(groups):
        cells = []
        for learner in learners:
            tasks = [t for t, th, lr in groups if th == teacher and lr == learner]
            columns = [c for c in _scores(groups, teacher, tasks, learner) if len(c)]
            if not columns:
                cells.append("–")
                continue
            n = min(len(c) for c in columns)  # the stratified bootstrap needs a (runs, tasks) matrix
            matrix = np.stack([c[:n] for c in columns], axis=1)
            rng = interval_rng(seed, "reward-iqm", teacher, *tasks, learner)
            ci = stratified_bootstrap(iqm, matrix, rng, repetitions)
            tasks_ran = f"{len(columns)} task" + ("s" if len(columns) != 1 else "")
            cells.append(f"{ci.estimate:.3f} [{ci.low:.3f}, {ci.high:.3f}] ({tasks_ran})")
        lines.append(f"| {teacher} | " + " | ".join(cells) + " |")
    return section(
        "IQM of held-out agreement, 95% stratified-bootstrap intervals",
        "rliable's interquartile mean over the runs of every task the learner ran under the teacher "
        "(runs cut to the smallest seed count), seeds resampled within each task.",
        ["teacher", *learners], lines,
    )  # fmt: skip


def improvement_table(groups: Groups, learners: Sequence[str], seed: int, repetitions: int) -> list[str]:
    """P(X > Y) of held-out agreement per teacher, over the tasks both ran, each pair of learners once."""
    lines = []
    for teacher in _teachers(groups):
        for x, y in itertools.combinations(learners, 2):
            tasks = [t for t in dict.fromkeys(k[0] for k in groups)
                     if all(len(c) for lr in (x, y) for c in _scores(groups, teacher, [t], lr))]  # fmt: skip
            if not tasks:
                continue
            rng = interval_rng(seed, "reward-improvement", teacher, *tasks, x, y)
            ci = probability_of_improvement_per_task_interval(
                _scores(groups, teacher, tasks, x), _scores(groups, teacher, tasks, y), rng, repetitions
            )
            lines.append(
                f"| {teacher} | {x} | {y} | {ci.estimate:.2f} [{ci.low:.2f}, {ci.high:.2f}] | {len(tasks)} |"
            )
    return section(
        "Probability of improvement P(X > Y) in held-out agreement, 95% intervals",
        "Per task, the chance a run of X beats one of Y (ties count half), averaged over the tasks both ran "
        "under the teacher; P(Y > X) = 1 - P(X > Y).",
        ["teacher", "X", "Y", "P(X > Y)", "tasks"], lines,
    )  # fmt: skip
