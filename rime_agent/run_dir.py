"""A run's directory: config, CSV logs, TensorBoard, checkpoints, summary and learning curve.

Layout::

    RUN_DIR/
      config.json        the resolved config, env id and seed (what --resume rebuilds the agent from)
      metrics.csv        training metrics every run.log_every steps
      evaluations.csv    the evaluation metric every run.eval_every steps
      sessions.csv       per-session diagnostics
      epochs.csv         per reward-training epoch: the discriminator's threshold trajectory
      tb/                TensorBoard event files
      checkpoint/        the latest checkpoint (written to checkpoint.tmp/, then swapped in)
      model.pt           the final agent (RIME.load)
      summary.json       final results and where the time went
      curve.png          the learning curve
      restart-N/         what a run restarted from step 0 (``--restart``) had written before, set aside
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pbrl_envs import atomic_path, is_success_metric

METRIC_COLUMNS = (
    "step", "phase", "episodes", "steps_per_second", "feedback_used", "labels", "train/episode_return",
    "train/actor_loss", "train/critic_loss", "train/ent_coef", "train/warm_start_loss",
    "train/mrn_outer_loss",
)  # fmt: skip
EVAL_COLUMNS = ("step", "metric", "value")
SESSION_COLUMNS = (
    "session", "step", "asked", "skipped", "labels", "sampling", "epochs", "loss", "train_accuracy",
    "tau_lower", "tau_lower_first", "rho", "uncertainty", "s_kl", "kl_var", "beta", "learning_rate",
    "adt_drop", "trusted_frac", "flipped_frac", "rational_agreement", "label_noise", "trust_precision",
    "trust_recall", "flip_accuracy", "surf_confident", "surf_unlabelled", "rune_beta", "member_resets",
    "reward_seconds", "relabel_seconds",
)  # fmt: skip
EPOCH_COLUMNS = (
    "session", "step", "epoch", "tau_lower", "rho", "uncertainty", "beta", "learning_rate", "trusted",
    "flipped", "accuracy", "loss", "batches",
)  # fmt: skip
CHECKPOINT = "checkpoint"
OUTPUTS = (
    "metrics.csv", "evaluations.csv", "sessions.csv", "epochs.csv", "tb", CHECKPOINT, f"{CHECKPOINT}.tmp",
    f"{CHECKPOINT}.old", "model.pt", "summary.json", "curve.png",
)  # fmt: skip
"""What a run writes besides ``config.json``: what a restart sets aside."""


def latest_checkpoint(path: str | Path) -> Path | None:
    """The run directory's latest complete checkpoint folder (one with its ``COMPLETE`` marker), if any."""
    for suffix in ("", ".old"):
        folder = Path(path) / f"{CHECKPOINT}{suffix}"
        if (folder / "COMPLETE").exists():
            return folder
    return None


def set_aside_outputs(path: str | Path) -> Path | None:
    """Move everything a run wrote but its ``config.json`` into a new ``restart-N/``; returns it.

    ``None`` (and nothing made) when there is nothing to move. A restarted run then starts with empty
    logs, and the old ones stay readable.
    """
    path = Path(path)
    present = [path / name for name in OUTPUTS if (path / name).exists()]
    if not present:
        return None
    numbers = [p.name.removeprefix("restart-") for p in path.glob("restart-*")]
    folder = path / f"restart-{max((int(n) for n in numbers if n.isdigit()), default=0) + 1}"
    folder.mkdir()
    for item in present:
        item.replace(folder / item.name)
    return folder


class CsvLog:
    """An append-only CSV file with fixed columns that can be cut back to a step (for resume)."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path, self.columns = path, tuple(columns)
        if not path.exists():
            with path.open("w", newline="") as f:
                csv.writer(f).writerow(self.columns)

    def append(self, row: Mapping[str, Any]) -> None:
        """Write one row (missing columns empty, floats with 6 significant digits)."""
        values = [_format(row.get(c, "")) for c in self.columns]
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow(values)

    def rows(self) -> list[dict[str, str]]:
        """Every row as strings."""
        with self.path.open(newline="") as f:
            return list(csv.DictReader(f))

    def truncate(self, step: int) -> None:
        """Drop the rows logged after ``step`` (a resumed run logs them again)."""
        kept = [r for r in self.rows() if r.get("step") and int(float(r["step"])) <= step]
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.columns)
            writer.writeheader()
            writer.writerows(kept)


def _format(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


class RunDir:
    """The files of one run.

    Args:
        path: The run directory (created if missing).
        tensorboard: Also write TensorBoard events.
        resume_step: When resuming, the checkpoint's step: later CSV rows and TensorBoard events are dropped.
    """

    def __init__(self, path: str | Path, tensorboard: bool = True, resume_step: int | None = None) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.metrics = CsvLog(self.path / "metrics.csv", METRIC_COLUMNS)
        self.evaluations = CsvLog(self.path / "evaluations.csv", EVAL_COLUMNS)
        self.sessions = CsvLog(self.path / "sessions.csv", SESSION_COLUMNS)
        self.epochs = CsvLog(self.path / "epochs.csv", EPOCH_COLUMNS)
        if resume_step is not None:
            for log in (self.metrics, self.evaluations, self.sessions, self.epochs):
                log.truncate(resume_step)
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            # The checkpoint's own step was logged before the checkpoint: keep it, as the CSVs do.
            purge = None if resume_step is None else resume_step + 1
            self.writer = SummaryWriter(str(self.path / "tb"), purge_step=purge)

    def scalars(self, prefix: str, step: int, values: Mapping[str, Any]) -> None:
        """Write numeric ``values`` to TensorBoard under ``prefix/``."""
        if self.writer is None:
            return
        for name, value in values.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
                tag = name if "/" in name else f"{prefix}/{name}"
                self.writer.add_scalar(tag, value, step)

    def write_json(self, name: str, data: Mapping[str, Any]) -> None:
        """Write ``data`` to ``name`` atomically (:func:`pbrl_envs.atomic.atomic_path`)."""
        with atomic_path(self.path / name) as temporary:
            temporary.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")

    def read_json(self, name: str) -> dict[str, Any]:
        """Read a JSON file of the run."""
        return json.loads((self.path / name).read_text())

    # ------------------------------------------------------------------------------- checkpoints
    def save_checkpoint(self, write: Callable[[Path], None]) -> None:
        """``write(folder)`` into a fresh folder, then swap it in as the checkpoint (a kill keeps the old)."""
        tmp, final, old = (self.path / f"{CHECKPOINT}{s}" for s in (".tmp", "", ".old"))
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        write(tmp)
        (tmp / "COMPLETE").touch()
        if final.exists():
            shutil.rmtree(old, ignore_errors=True)
            final.replace(old)
        tmp.replace(final)
        shutil.rmtree(old, ignore_errors=True)

    def checkpoint(self) -> Path | None:
        """The latest complete checkpoint folder, if any."""
        return latest_checkpoint(self.path)

    # ----------------------------------------------------------------------------------- results
    def plot_curve(self, title: str, metric: str) -> Path | None:
        """Draw ``evaluations.csv`` to ``curve.png``; None if there is nothing to draw."""
        rows = self.evaluations.rows()
        if not rows:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        steps = [int(r["step"]) for r in rows]
        values = [float(r["value"]) if r["value"] else math.nan for r in rows]
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(steps, values, marker="o")
        ax.set_xlabel("env steps")
        ax.set_ylabel("success rate (%)" if is_success_metric(metric) else "episode return (true)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        out = self.path / "curve.png"
        fig.savefig(out, dpi=100)
        plt.close(fig)
        return out

    def close(self) -> None:
        """Flush TensorBoard."""
        if self.writer is not None:
            self.writer.close()


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (tuple, set)):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
