"""The transitions behind a run's pairs as a Minari dataset, and the index from pairs into it.

Each episode of the run that the history still holds becomes one Minari episode: its held steps (an
episode whose first steps were evicted starts where the history does), with

- ``observations`` float32 ``(T + 1, obs_dim)``: the observation of every step, then the one the last step
  led to;
- ``actions`` float32 ``(T, act_dim)``;
- ``rewards`` float64 ``(T,)``: the **true** rewards with ``include_truth=True``, else zeros (the reward is
  what a preference learner must not see);
- ``terminations``, ``truncations`` bool ``(T,)``: as the env ended the episode. An episode still open
  (a live env) is closed at the current observation and marked truncated; one still open in a saved state
  (whose current observation is not saved) loses its last step and is marked truncated;
- ``infos["step_id"]`` int64 ``(T,)``: each step's id in the run.

Minari is asked to write only, into a folder given here (``root``, by setting ``MINARI_DATASETS_PATH``
for the duration of the call): nothing is downloaded. Read it back with
``MINARI_DATASETS_PATH=root`` and ``minari.load_dataset(dataset_id)``, or ``minari.MinariDataset(root /
dataset_id / "data")``.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from pbrl_envs.datasets.runs import RunData
from pbrl_envs.extras import require


@dataclass(frozen=True)
class Fragment:
    """The held steps ``first .. first + length - 1`` of one run episode, and how they close."""

    episode: int
    first: int
    length: int
    final_observation: np.ndarray
    terminated: bool


def fragments(run: RunData) -> list[Fragment]:
    """The held episodes of ``run`` as Minari can store them (see the module docstring)."""
    history = run.history
    ids = np.arange(history.oldest_id, history.num_steps)
    if len(ids) == 0:
        return []
    episodes = history.episodes[ids % history.capacity]
    cuts = np.flatnonzero(np.diff(episodes)) + 1
    found = []
    for block in np.split(np.arange(len(ids)), cuts):
        first, length, episode = int(ids[block[0]]), len(block), int(episodes[block[0]])
        ending = history.ending(episode)
        if ending is not None:
            found.append(Fragment(episode, first, length, ending[0], ending[1]))
        elif block[-1] == len(ids) - 1 and run.open_observation is not None:
            open_at = np.asarray(run.open_observation, np.float32)
            found.append(Fragment(episode, first, length, open_at, False))
        elif length > 1:  # open, with its current observation unknown: the last step closes it
            last = history.observations[(first + length - 1) % history.capacity]
            found.append(Fragment(episode, first, length - 1, last.copy(), False))
    return found


def index_pairs(
    arrays: dict[str, np.ndarray], kept: list[Fragment], segment_length: int
) -> dict[str, np.ndarray]:
    """``episode0/1`` and ``offset0/1`` of every pair in ``kept`` (the Minari episodes, in order)."""
    firsts = np.array([f.first for f in kept], dtype=np.int64)
    ends = firsts + np.array([f.length for f in kept], dtype=np.int64)
    index = {}
    for side in "01":
        starts = arrays["start" + side]
        position = np.searchsorted(firsts, starts, side="right") - 1
        inside = (position >= 0) & (starts + segment_length <= ends[np.maximum(position, 0)])
        index["episode" + side] = np.where(inside, position, -1).astype(np.int64)
        offsets = starts - firsts[np.maximum(position, 0)]
        index["offset" + side] = np.where(inside, offsets, -1).astype(np.int64)
    return index


def write_minari(
    run: RunData,
    arrays: dict[str, np.ndarray],
    root: str | Path,
    dataset_id: str,
    *,
    episodes: Literal["pairs", "all"] = "pairs",
    include_truth: bool = False,
    description: str = "",
    env_spec: gym.envs.registration.EnvSpec | None = None,
) -> dict[str, np.ndarray]:
    """Write the run's held transitions as Minari dataset ``dataset_id`` under ``root``.

    Args:
        run: The run.
        arrays: Its pairs (:func:`pbrl_envs.datasets.pairs.pair_arrays`); with ``episodes="pairs"`` only
            the episodes their segments lie in are written.
        root: The folder Minari writes into (its ``MINARI_DATASETS_PATH``).
        dataset_id: ``namespace/name-vN`` style, as Minari requires (e.g. ``pbrl/Walker-walk/run-v0``).
        episodes: ``"pairs"`` or ``"all"`` held episodes.
        include_truth: True rewards instead of zeros.
        description: The dataset's description.
        env_spec: The env's spec, stored so ``dataset.recover_environment()`` remakes it (default: the
            registered spec of ``run.env_id``).

    Returns:
        The index keys to add to the pairs (``minari_dataset``, ``episode0/1``, ``offset0/1``).

    Raises:
        pbrl_envs.extras.MissingExtra: Minari is not installed.
        ValueError: ``dataset_id`` already exists under ``root``, or ``episodes`` is neither choice.
    """
    require("minari", None, "exporting transitions as a Minari dataset")
    if episodes not in ("pairs", "all"):
        raise ValueError(f"episodes must be 'pairs' or 'all', got {episodes!r}")
    import minari
    from minari.data_collector import EpisodeBuffer

    held = fragments(run)
    h = run.segment_length
    if episodes == "pairs":
        index = index_pairs(arrays, held, h)
        used = set(index["episode0"].tolist()) | set(index["episode1"].tolist())
        held = [f for i, f in enumerate(held) if i in used]
    index = index_pairs(arrays, held, h)
    buffers = [_episode_buffer(EpisodeBuffer, i, f, run, include_truth) for i, f in enumerate(held)]
    with _datasets_path(root), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is set to None.*", category=UserWarning)
        minari.create_dataset_from_buffers(
            dataset_id, buffers, env=env_spec or gym.spec(run.env_id),
            algorithm_name=str(run.info.get("algorithm") or run.info.get("policy") or "unknown"),
            author="pbrl-envs", data_format="hdf5",
            description=description or f"Transitions of {run.env_id} behind the preference pairs of run "
            f"{run.run} (pbrl_envs)",
        )  # fmt: skip
    return {"minari_dataset": np.asarray(dataset_id), **index}


def _episode_buffer(cls: Any, number: int, fragment: Fragment, run: RunData, include_truth: bool) -> Any:
    history = run.history
    slots = np.arange(fragment.first, fragment.first + fragment.length) % history.capacity
    observations = np.concatenate([history.observations[slots], fragment.final_observation[None]])
    rewards = history.rewards[slots] if include_truth else np.zeros(fragment.length)
    ends = np.zeros(fragment.length, dtype=bool)
    terminations, truncations = ends.copy(), ends.copy()
    (terminations if fragment.terminated else truncations)[-1] = True
    return cls(
        id=number, observations=observations.astype(np.float32), actions=history.actions[slots].copy(),
        rewards=rewards.astype(np.float64), terminations=terminations, truncations=truncations,
        infos={"step_id": np.arange(fragment.first, fragment.first + fragment.length, dtype=np.int64)},
    )  # fmt: skip


@contextlib.contextmanager
def _datasets_path(root: str | Path) -> Iterator[None]:
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if before is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = before
