"""The reward track's figure: held-out agreement against the teacher's noise rate, a panel per task.

Only the teachers that differ from the oracle in their mistake rate alone lie on this axis (the oracle at
0); cells of other teachers (skip, equal, myopic, stochastic, mixes) are left out of the figure, as in
the RL track's final-against-error-rate figure, and are in the report's tables.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.benchmark.figures import _on_mistake_axis, _pyplot, save_with_legend_below


def plot_agreement_vs_noise(
    groups: Mapping[tuple[str, str, str], Sequence[Mapping[str, Any]]], learners: Sequence[str], path: Path
) -> None:
    """Mean ± std over seeds of held-out agreement against eps, a line per learner, a panel per task."""
    plt = _pyplot()
    tasks = list(dict.fromkeys(task for task, _, _ in groups))
    cmap = plt.get_cmap("tab10")
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.8 * len(tasks), 3.2), squeeze=False)
    for i, learner in enumerate(learners):
        for t, task in enumerate(tasks):
            points = []
            for (task_, teacher, learner_), runs in groups.items():
                values = [r["metrics"]["agreement"] for r in runs if r["metrics"]["agreement"] is not None]
                if (task_, learner_) == (task, learner) and _on_mistake_axis(teacher) and values:
                    std = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
                    points.append((float(runs[0]["eps_mistake"]), float(np.mean(values)), std))
            if not points:
                continue
            eps, mean, std = map(np.array, zip(*sorted(points), strict=True))
            axes[0, t].errorbar(eps, mean, yerr=std, marker="o", capsize=3, color=cmap(i % 10), label=learner)
    for t, task in enumerate(tasks):
        ax = axes[0, t]
        ax.set_title(task, fontsize=9)
        ax.set_xlabel("mistake rate eps", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("held-out agreement", fontsize=8)
    save_with_legend_below(fig, axes, path, max_columns=4)
    plt.close(fig)
