"""Preference datasets: one file format for every teacher, Minari for the transitions, offline generation.

- :mod:`pbrl_envs.datasets.schema`: the format (every key, dtype and shape), :func:`write_dataset` and the
  checked :func:`load_dataset`.
- :func:`export_preferences`: a live env's or a run directory's pairs (``pbrl-envs export RUN_DIR``,
  ``env.unwrapped.export_preferences(path)``), with the transitions behind them as a Minari dataset.
- :func:`generate`: offline datasets with known noise, task x policy x teacher x pairs, from a seed
  (``pbrl-envs generate``).

The evaluation-only truth (rational labels, corrupted flags; true rewards in the Minari dataset) is written
and read only when asked for (``include_truth=True``). Importing this package imports neither Minari nor
a simulator.
"""

from __future__ import annotations

from pbrl_envs.datasets.crowd import LabellerRows, aggregate_dataset, labeller_rows
from pbrl_envs.datasets.export import default_dataset_id, export_preferences
from pbrl_envs.datasets.generator import Generated, OfflineSpec, draw_pairs, generate
from pbrl_envs.datasets.runs import RunData, run_from_dir, run_from_env
from pbrl_envs.datasets.schema import (
    FORMAT,
    KEYS,
    TRUTH_KEYS,
    empty_arrays,
    load_dataset,
    validate,
    write_dataset,
)

__all__ = [
    "FORMAT",
    "KEYS",
    "TRUTH_KEYS",
    "Generated",
    "LabellerRows",
    "OfflineSpec",
    "RunData",
    "aggregate_dataset",
    "default_dataset_id",
    "draw_pairs",
    "empty_arrays",
    "export_preferences",
    "generate",
    "labeller_rows",
    "load_dataset",
    "run_from_dir",
    "run_from_env",
    "validate",
    "write_dataset",
]
