"""The report's figures: learning curves laid out like the paper's, and final performance against error rate.

Both take the report's records grouped by ``(env id, algo)`` and write a PNG (matplotlib, Agg backend).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.benchmark.stats import mean_and_std
from pbrl_envs.evaluation import is_success_metric
from pbrl_envs.extras import require

Groups = Mapping[tuple[str, str], Sequence[Mapping[str, Any]]]


def _pyplot():
    require("bench", ("matplotlib",), "pbrl-bench report's figures")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _name(algo: str, runs: Sequence[Mapping[str, Any]]) -> str:
    return f"{algo} (true reward, not PbRL)" if not runs[0]["pbrl"] else algo


def _colours(algos: Sequence[str]) -> dict[str, Any]:
    cmap = _pyplot().get_cmap("tab10")
    return {a: cmap(i % 10) for i, a in enumerate(algos)}


@dataclass(frozen=True)
class Curve:
    """One line of a learning-curve panel: mean and std over seeds at each evaluation step.

    ``steps``, ``mean`` and ``std`` have shape ``(evaluations,)``.
    """

    algo: str
    label: str
    steps: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    pbrl: bool


def curve_panels(groups: Groups) -> dict[tuple[str, str], list[Curve]]:
    """The lines of each ``(task, teacher)`` panel of :func:`plot_curves`.

    A run on the true reward (``sac``, the upper bound) is drawn in every panel of its task that has PbRL
    runs, as in the paper's figures, cut to their last step (its teacher does not matter: it never asks
    one); in its own panel only where its task has no PbRL runs.
    """
    panels: dict[tuple[str, str], list[Curve]] = {}
    upper: list[tuple[tuple[str, str], Curve]] = []
    for (_, algo), runs in groups.items():
        r0 = runs[0]
        steps = np.array([p["step"] for p in r0["curve"]])
        values = np.array([[p["value"] for p in r["curve"]] for r in runs if len(r["curve"]) == len(steps)])
        std = values.std(axis=0, ddof=1) if len(values) > 1 else np.zeros(len(steps))  # as the tables
        curve = Curve(algo, _name(algo, runs), steps, values.mean(axis=0), std, bool(r0["pbrl"]))
        if curve.pbrl:
            panels.setdefault((r0["task"], r0["teacher"]), []).append(curve)
        else:
            upper.append(((r0["task"], r0["teacher"]), curve))
    ends = {key: max(int(c.steps.max()) for c in curves) for key, curves in panels.items()}
    for own, curve in upper:
        for key in [key for key in ends if key[0] == own[0]] or [own]:
            keep = curve.steps <= ends.get(key, curve.steps.max())
            if curve.algo not in [c.algo for c in panels.get(key, [])]:
                cut = replace(curve, steps=curve.steps[keep], mean=curve.mean[keep], std=curve.std[keep])
                panels.setdefault(key, []).append(cut)
    return panels


def panel_layout(
    keys: Sequence[tuple[str, str]], eps: Mapping[str, float]
) -> dict[tuple[str, str], tuple[int, int]]:
    """Where each ``(task, teacher)`` panel of :func:`plot_curves` goes: ``(row, column)``.

    A row per task, in the order the tasks first appear, holding its task's panels from the left in the
    order of the teacher's mistake rate ``eps[teacher]``. Where every task has the same teachers that is
    a column per teacher, as in the paper's figures; a grid whose tasks each ran other teachers leaves
    no empty column between them.

    >>> eps = {"oracle": 0.0, "mistake0.2": 0.2, "mistake0.3": 0.3}
    >>> panel_layout([("Walker", "mistake0.3"), ("Hammer", "mistake0.2"), ("Walker", "oracle")], eps)
    {('Walker', 'oracle'): (0, 0), ('Walker', 'mistake0.3'): (0, 1), ('Hammer', 'mistake0.2'): (1, 0)}
    >>> panel_layout([("Walker", "mistake0.3"), ("Hammer", "mistake0.2"), ("Walker", "mistake0.2"),
    ...               ("Hammer", "mistake0.3")], eps)[("Hammer", "mistake0.3")]
    (1, 1)
    """
    tasks = list(dict.fromkeys(task for task, _ in keys))
    teachers = {task: sorted({t for k, t in keys if k == task}, key=lambda t: (eps[t], t)) for task in tasks}
    return {
        (task, teacher): (row, teachers[task].index(teacher))
        for row, task in enumerate(tasks)
        for teacher in teachers[task]
    }


def plot_curves(groups: Groups, path: Path) -> None:
    """Write :func:`curve_figure` of ``groups`` to ``path``."""
    fig, axes = curve_figure(groups)
    save_with_legend_below(fig, axes, path)
    _pyplot().close(fig)


def curve_figure(groups: Groups) -> tuple[Any, np.ndarray]:
    """Mean ± std of the evaluation curve over seeds, a panel per ``(task, teacher)``: ``(figure, axes)``.

    What each panel holds is :func:`curve_panels`'s, where it goes :func:`panel_layout`'s (``axes`` has
    shape ``(rows, columns)``; a place no panel takes is hidden). A success rate's band is clipped to
    0-100%, the range the rate can take.
    """
    plt = _pyplot()
    first = {env: runs[0] for (env, _), runs in groups.items()}
    eps = {r["teacher"]: r["eps_mistake"] for r in first.values()}
    colours = _colours(list(dict.fromkeys(a for _, a in groups)))
    metrics = {r["task"]: r["metric"] for r in first.values()}
    panels = curve_panels(groups)
    order = [(r["task"], r["teacher"]) for r in first.values() if (r["task"], r["teacher"]) in panels]
    layout = panel_layout(list(dict.fromkeys(order)), eps)
    rows, columns = (1 + max(p[i] for p in layout.values()) for i in (0, 1))
    fig, axes = plt.subplots(rows, columns, figsize=(3.6 * columns, 2.8 * rows), squeeze=False)
    for (task, teacher), curves in panels.items():
        ax = axes[layout[task, teacher]]
        success = is_success_metric(metrics[task])
        for c in curves:
            low, high = c.mean - c.std, c.mean + c.std
            if success:
                low, high = np.clip(low, 0.0, 100.0), np.clip(high, 0.0, 100.0)
            ax.plot(c.steps, c.mean, "-" if c.pbrl else "--", color=colours[c.algo], label=c.label)
            ax.fill_between(c.steps, low, high, color=colours[c.algo], alpha=0.15)
        ax.set_title(f"{task}, {teacher}", fontsize=9)
        ax.set_xlabel("env steps", fontsize=8)
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:g}k" if x else "0")  # no run-together ticks
        ax.set_ylabel("success rate (%)" if success else "episode return", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.flat:
        if not ax.lines:
            ax.set_visible(False)
    return fig, axes


def plot_final_vs_error_rate(groups: Groups, path: Path) -> None:
    """Final performance (mean ± std over seeds) against the teacher's mistake rate, one panel per task.

    Only the mistake teachers (and the oracle, at rate 0) lie on this axis; cells of other teachers
    (skip, equal, myopic, stochastic, mixes) are left out rather than drawn at rate 0.
    """
    plt = _pyplot()
    tasks = list(dict.fromkeys(runs[0]["task"] for runs in groups.values()))
    algos = list(dict.fromkeys(a for _, a in groups))
    colours = _colours(algos)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.2), squeeze=False)
    for algo in algos:
        for t, task in enumerate(tasks):
            points = sorted(
                (runs[0]["eps_mistake"], *mean_and_std(np.array([r["final"] for r in runs])))
                for (_, a), runs in groups.items()
                if a == algo and runs[0]["task"] == task and _on_mistake_axis(runs[0]["teacher"])
            )
            if not points:
                continue
            eps, mean, std = map(np.array, zip(*points, strict=True))
            runs = next(rs for (_, a), rs in groups.items() if a == algo)
            style = "--" if not runs[0]["pbrl"] else "-"
            axes[0, t].errorbar(
                eps, mean, yerr=std, marker="o", capsize=3, color=colours[algo], linestyle=style,
                label=_name(algo, runs),
            )  # fmt: skip
            axes[0, t].set_title(task, fontsize=9)
            axes[0, t].set_xlabel("mistake rate eps", fontsize=8)
            axes[0, t].grid(alpha=0.3)
    axes[0, 0].set_ylabel("final performance", fontsize=8)
    save_with_legend_below(fig, axes, path)
    plt.close(fig)


def _on_mistake_axis(teacher: str) -> bool:
    """Whether a teacher differs from the oracle in its mistake rate alone."""
    return teacher == "oracle" or (teacher.startswith("mistake") and "_" not in teacher)


def save_with_legend_below(fig: Any, axes: np.ndarray, path: Path, max_columns: int = 5) -> None:
    """Write ``fig`` to ``path`` with one legend of every axis' lines, ``max_columns`` a row, under the axes.

    The legend hangs below the figure's bottom edge and ``bbox_inches="tight"`` grows the canvas to
    hold it, so however many rows the labels take it never covers an axis, its ticks or its label.

    >>> import tempfile
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> fig, axes = plt.subplots(1, 2, squeeze=False)
    >>> for ax in axes.flat:
    ...     _ = ax.plot([0, 1], [0, 1], label="rime")
    >>> path = Path(tempfile.mkdtemp()) / "figure.png"
    >>> save_with_legend_below(fig, axes, path)
    >>> path.stat().st_size > 0, len(fig.legends[0].get_texts())
    (True, 1)
    >>> plt.close(fig)
    """
    fig.tight_layout()
    handles, labels = _legend(axes)
    if labels:  # nothing drawn (e.g. no teacher on the mistake axis): no legend, Matplotlib refuses ncol=0
        columns = min(len(labels), max_columns)
        fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=columns, fontsize=8,
                   frameon=False)  # fmt: skip
    fig.savefig(path, dpi=110, bbox_inches="tight")


def _legend(axes: np.ndarray) -> tuple[list, list[str]]:
    handles, labels = [], []
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    return handles, labels
