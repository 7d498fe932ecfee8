"""Export a run's preferences, from a live env or a run directory, with the transitions in Minari."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym

from pbrl_envs.datasets.minari_export import write_minari
from pbrl_envs.datasets.pairs import pair_arrays
from pbrl_envs.datasets.runs import RunData, run_from_dir, run_from_env
from pbrl_envs.datasets.schema import write_dataset


def export_preferences(
    source: Any,
    path: str | Path,
    *,
    include_truth: bool = False,
    minari_root: str | Path | None = None,
    dataset_id: str | None = None,
    episodes: Literal["pairs", "all"] = "pairs",
) -> Path:
    """Write the preferences of ``source`` to ``path`` in the shared format; optionally its transitions.

    Args:
        source: A live :class:`pbrl_envs.PbRLEnv` (or a wrapper of one), a :class:`RunData`, or a run
            directory (``rime-train``'s, or a ``pbrl-bench`` cell's ``work/``).
        path: The ``.npz`` to write.
        include_truth: Add the evaluation-only keys (rational labels, corrupted flags) and true rewards in
            the Minari dataset. Off by default: a benchmark user opts in.
        minari_root: Also write the transitions behind the pairs as a Minari dataset in this folder (its
            ``MINARI_DATASETS_PATH``), and index the pairs into it.
        dataset_id: The Minari dataset's id (default ``pbrl/{task}/{run}-v0``).
        episodes: ``"pairs"``: only the episodes the pairs' segments lie in; ``"all"`` held episodes.

    Returns:
        The path written.

    Example:
        >>> import gymnasium as gym, pbrl_envs, tempfile, os
        >>> from pbrl_envs.datasets import load_dataset
        >>> env = gym.make("PbRL/Reacher-mistake0.3-v0")
        >>> _ = env.reset(seed=0)
        >>> for _ in range(100):
        ...     *_, terminated, truncated, _ = env.step(env.action_space.sample())
        ...     if terminated or truncated:
        ...         _ = env.reset()
        >>> _ = env.unwrapped.query([0, 50], [25, 75])
        >>> path = env.unwrapped.export_preferences(os.path.join(tempfile.mkdtemp(), "prefs.npz"))
        >>> data = load_dataset(path)
        >>> data["observations0"].shape, data["labels"].shape, "eval_corrupted" in data
        ((2, 25, 10), (2,), False)
    """
    env = None
    if isinstance(source, RunData):
        run = source
    elif isinstance(source, (str, Path)):
        run = run_from_dir(source)
    else:
        env, run = source, run_from_env(source)
    arrays = pair_arrays(run, include_truth=include_truth)
    if minari_root is not None:
        dataset_id = dataset_id or default_dataset_id(run)
        spec = _json_spec(env) if env is not None else None
        arrays.update(
            write_minari(
                run, arrays, minari_root, dataset_id, episodes=episodes, include_truth=include_truth,
                env_spec=spec,
            )
        )  # fmt: skip
    return write_dataset(path, arrays)


def default_dataset_id(run: RunData) -> str:
    """``pbrl/{task}/{run}-v0``, with characters Minari refuses in a name replaced by ``_``.

    The one naming rule of both paths: the namespace is the task alone (Minari's convention: the
    environment, then the data's source), the name is the run's. ``pbrl-envs export`` names a run by its
    directory (``rime-train``'s names hold the env id, so its teacher) or, for a live env, its run name;
    :func:`pbrl_envs.datasets.generate` names its run ``{policy}-{teacher}-s{seed}``. Ids written before this
    rule (``pbrl/{task}-{teacher}/{run}-v0`` by export) stay loadable: a preference file keeps its dataset's
    id in ``minari_dataset``.

    Example:
        >>> from pbrl_envs.datasets.runs import RunData
        >>> run = RunData("PbRL/Walker-walk-mistake0.3-v0", "mistake0.3", "random-mistake0.3-s0", {}, 50,
        ...               None, None)
        >>> default_dataset_id(run)
        'pbrl/Walker-walk/random-mistake0_3-s0-v0'
    """
    return f"pbrl/{_safe(task_of(run.env_id))}/{_safe(run.run)}-v0"


def task_of(env_id: str) -> str:
    """The task of a ``PbRL/{task}-{teacher}-v{N}`` id (the longest task name it starts with).

    Example:
        >>> task_of("PbRL/Hopper-backflip-equal0.1_mistake0.3-v0"), task_of("PbRL/Walker-walk-human-v0")
        ('Hopper-backflip', 'Walker-walk')
    """
    from pbrl_envs.suites import TASKS

    name = env_id.removeprefix("PbRL/")
    found = [task for task in TASKS if name.startswith(f"{task}-")]
    return max(found, key=len) if found else name.rsplit("-v", 1)[0]


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", name)


def _json_spec(env: Any) -> gym.envs.registration.EnvSpec | None:
    """The env's own spec (its ``gym.make`` kwargs included) where Minari can store it as JSON."""
    spec = getattr(env, "spec", None)
    if spec is None:
        return None
    try:
        spec.to_json()
    except (ValueError, TypeError):  # e.g. a TeacherConfig among the kwargs: the registered spec then
        return gym.spec(spec.id)
    return spec
