"""The one file format for preference datasets, whoever the teacher was: its keys, writer and checked reader.

Format ``pbrl_envs.preferences/2``: one NumPy ``.npz`` (no pickle), ``N`` pairs of ``H``-step segments.

======================== ============================ ==================================================
key                      dtype, shape                 meaning
======================== ============================ ==================================================
``observations0``        float32 ``(N, H, obs_dim)``  the first segment's observations (each one the
                                                      action was taken in)
``actions0``             float32 ``(N, H, act_dim)``  its actions
``observations1``        float32 ``(N, H, obs_dim)``  the second segment's observations
``actions1``             float32 ``(N, H, act_dim)``  its actions
``labels``               float32 ``(N,)``             0 first preferred, 1 second, 0.5 equal, NaN
                                                      skipped (or not answered yet: ``labelled`` False)
``labelled``             bool ``(N,)``                answered (a skip is an answer)
``start0``, ``start1``   int64 ``(N,)``               the segments' step ids in their run
``session``              int64 ``(N,)``               the run's feedback session, from 1 (scripted teachers:
                                                      the queries asked at one env step)
``env_step``             int64 ``(N,)``               steps the run had taken when it asked (-1: not
                                                      recorded)
``query_id``             int64 ``(N,)``               the pair's row in the run's feedback log (-1: not
                                                      recorded)
``run``                  str ``(N,)``                 the run that asked
``env_id``               str ``(N,)``                 its env
``teacher``              str ``(N,)``                 ``"human"``, or the scripted teacher's or crowd's
                                                      spec (``"mistake0.3"``, ``"crowdmixed_k3"``)
``labeller``             str ``(N,)``                 who answered: a person's name, a crowd member's id
                                                      (``"0:mistake0.05"``; one row per member label),
                                                      ``""`` for a single scripted teacher
``labelled_at``          float64 ``(N,)``             when, in Unix seconds (NaN for a scripted teacher)
``run_info``             str ``(N,)``                 JSON notes of the run (e.g. the algorithm)
``pair_id``              str ``(N,)``                 the labelling store's pair id (``""`` if scripted)
``format``               str ``()``                   ``"pbrl_envs.preferences/2"``
======================== ============================ ==================================================

With the transitions exported as a Minari dataset (:mod:`pbrl_envs.datasets.minari_export`), these keys
index into it, all or none of them:

======================== ============================ ==================================================
``minari_dataset``       str ``()``                   the Minari dataset id
``episode0``             int64 ``(N,)``               the first segment's episode in that dataset (-1: its
                                                      transitions were no longer held by the run)
``offset0``              int64 ``(N,)``               its first step's index in that episode (-1 with -1)
``episode1``, ``offset1`` int64 ``(N,)``              the same for the second segment
======================== ============================ ==================================================

So with ``ep = dataset[episode0[i]]``, ``ep.observations[offset0[i] : offset0[i] + H]`` is
``observations0[i]``.

Evaluation-only truth, written only when asked for (``include_truth=True``) and returned by
:func:`load_dataset` only when asked for, so that an algorithm cannot see it by accident:

======================== ============================ ==================================================
``eval_rational_labels`` float32 ``(N,)``             the oracle's label on the true returns, before
                                                      any noise (0, 1, 0.5 tie)
``eval_corrupted``       bool ``(N,)``                answered, and the label differs from the
                                                      rational one
======================== ============================ ==================================================

Example:
    >>> import numpy as np, tempfile, os
    >>> from pbrl_envs.datasets import empty_arrays, load_dataset, write_dataset
    >>> path = write_dataset(os.path.join(tempfile.mkdtemp(), "prefs.npz"), empty_arrays(50, 17, 6))
    >>> data = load_dataset(path)
    >>> data["observations0"].shape, data["labels"].dtype, str(data["format"])
    ((0, 50, 17), dtype('float32'), 'pbrl_envs.preferences/2')
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.atomic import atomic_path
from pbrl_envs.state import read_npz

FORMAT = "pbrl_envs.preferences/2"
"""Written into every file."""
LEGACY_FORMAT = "pbrl_envs.preferences/1"
"""The human labels' first format (``pbrl-label export`` before the shared schema): read and filled in."""


@dataclass(frozen=True)
class Key:
    """One key of the format: its dtype, its shape (dimensions ``N``, ``H``, ``obs``, ``act``), its group."""

    name: str
    dtype: str
    """``"float32"``, ``"float64"``, ``"int64"``, ``"bool"`` or ``"str"``."""
    shape: tuple[str, ...]
    group: str = "pairs"
    """``"pairs"`` (always there), ``"minari"`` (all or none) or ``"truth"`` (evaluation only, opt-in)."""


KEYS: tuple[Key, ...] = (
    Key("observations0", "float32", ("N", "H", "obs")),
    Key("actions0", "float32", ("N", "H", "act")),
    Key("observations1", "float32", ("N", "H", "obs")),
    Key("actions1", "float32", ("N", "H", "act")),
    Key("labels", "float32", ("N",)),
    Key("labelled", "bool", ("N",)),
    Key("start0", "int64", ("N",)),
    Key("start1", "int64", ("N",)),
    Key("session", "int64", ("N",)),
    Key("env_step", "int64", ("N",)),
    Key("query_id", "int64", ("N",)),
    Key("run", "str", ("N",)),
    Key("env_id", "str", ("N",)),
    Key("teacher", "str", ("N",)),
    Key("labeller", "str", ("N",)),
    Key("labelled_at", "float64", ("N",)),
    Key("run_info", "str", ("N",)),
    Key("pair_id", "str", ("N",)),
    Key("format", "str", ()),
    Key("minari_dataset", "str", (), "minari"),
    Key("episode0", "int64", ("N",), "minari"),
    Key("offset0", "int64", ("N",), "minari"),
    Key("episode1", "int64", ("N",), "minari"),
    Key("offset1", "int64", ("N",), "minari"),
    Key("eval_rational_labels", "float32", ("N",), "truth"),
    Key("eval_corrupted", "bool", ("N",), "truth"),
)
"""Every key of the format, in the order of the tables above."""

BY_NAME = {key.name: key for key in KEYS}
TRUTH_KEYS = tuple(k.name for k in KEYS if k.group == "truth")
MINARI_KEYS = tuple(k.name for k in KEYS if k.group == "minari")
_LABEL_VALUES = np.array([0.0, 0.5, 1.0], dtype=np.float32)


def empty_arrays(segment_length: int, obs_dim: int, act_dim: int) -> dict[str, np.ndarray]:
    """The arrays of a dataset with no pairs (segments of the given shape), without ``format``."""
    sizes = {"N": 0, "H": segment_length, "obs": obs_dim, "act": act_dim}
    return {
        key.name: np.zeros(tuple(sizes[d] for d in key.shape), dtype=_numpy_dtype(key.dtype))
        for key in KEYS
        if key.group == "pairs" and key.name != "format"
    }


def validate(arrays: Mapping[str, Any], source: str = "the dataset") -> dict[str, np.ndarray]:
    """Check every key's presence, dtype and shape, the counts against each other and the label values.

    Returns the arrays as NumPy arrays (with ``format``). Raises ``ValueError`` naming the key.
    """
    data = {name: np.asarray(value) for name, value in arrays.items()}
    data.setdefault("format", np.asarray(FORMAT))
    unknown = sorted(set(data) - set(BY_NAME))
    if unknown:
        raise ValueError(f"{source}: unknown key {unknown[0]!r}; the format's keys are {', '.join(BY_NAME)}")
    for key in KEYS:
        if key.group == "pairs" and key.name not in data:
            raise ValueError(f"{source}: key {key.name!r} is missing")
    present = [name for name in MINARI_KEYS if name in data]
    if present and len(present) != len(MINARI_KEYS):
        absent = next(name for name in MINARI_KEYS if name not in data)
        raise ValueError(f"{source}: key {absent!r} is missing (the Minari index keys come all together)")
    if str(data["format"]) != FORMAT:
        raise ValueError(f"{source}: key 'format' is {str(data['format'])!r}, expected {FORMAT!r}")
    present = [key for key in KEYS if key.name in data]
    for key in present:
        name, array = key.name, data[key.name]
        if not _dtype_matches(array.dtype, key.dtype):
            raise ValueError(f"{source}: key {name!r} has dtype {array.dtype}, the format needs {key.dtype}")
        if array.ndim != len(key.shape):
            raise ValueError(
                f"{source}: key {name!r} has shape {array.shape}, the format needs "
                f"({', '.join(key.shape)}{',' if len(key.shape) == 1 else ''})"
            )
    _check_sizes(data, present, source)
    _check_values(data, source)
    return data


_DIMENSIONS = {"N": "pairs", "H": "steps a segment", "obs": "observation entries", "act": "action entries"}


def _check_sizes(data: dict[str, np.ndarray], present: list[Key], source: str) -> None:
    """Each dimension's size, the same in every key; the key that differs from the most keys is named.

    So a shortened ``observations0`` is blamed, not the ``actions0`` after it. Where as many keys have one
    size as the other (``obs``: the two observation keys), the message names both.
    """
    for dim, what in _DIMENSIONS.items():
        sizes = {key.name: data[key.name].shape[key.shape.index(dim)] for key in present if dim in key.shape}
        counts: dict[int, int] = {}
        for size in sizes.values():
            counts[size] = counts.get(size, 0) + 1
        if len(counts) < 2:
            continue
        expected = max(counts, key=lambda size: counts[size])  # the first such size on a tie: KEYS order
        name = next(name for name, size in sizes.items() if size != expected)
        agreeing = [other for other, size in sizes.items() if size == expected]
        others = "the other keys have" if len(agreeing) > 1 else f"key {agreeing[0]!r} has"
        raise ValueError(
            f"{source}: key {name!r} has {sizes[name]} {what} (shape {data[name].shape}), {others} {expected}"
        )


def _check_values(data: dict[str, np.ndarray], source: str) -> None:
    labels = data["labels"]
    answered = ~np.isnan(labels)
    bad = answered & ~np.isin(labels, _LABEL_VALUES)
    if bad.any():
        raise ValueError(f"{source}: key 'labels' holds {float(labels[bad][0])!r}; allowed: 0, 0.5, 1, NaN")
    if (answered & ~data["labelled"]).any():
        raise ValueError(f"{source}: key 'labelled' is False for a pair that has a label")
    if "eval_rational_labels" in data:
        rational = data["eval_rational_labels"]
        if (~np.isin(rational, _LABEL_VALUES)).any():
            raise ValueError(f"{source}: key 'eval_rational_labels' must hold 0, 0.5 or 1")
    for side in "01":
        if "episode" + side in data:
            episode, offset = data["episode" + side], data["offset" + side]
            if ((episode < -1) | ((episode >= 0) != (offset >= 0))).any():
                raise ValueError(
                    f"{source}: key 'offset{side}' must be >= 0 where 'episode{side}' is, and -1 where it is"
                )


def write_dataset(path: str | Path, arrays: Mapping[str, Any]) -> Path:
    """Validate ``arrays`` and write them to ``path`` atomically (compressed ``.npz``); returns the path.

    Raises:
        ValueError: ``arrays`` do not fit the format (the message names the key); nothing is written.
    """
    data = validate(arrays, "the arrays to write")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as temporary, temporary.open("wb") as handle:
        np.savez_compressed(handle, **data)
    return path


def load_dataset(path: str | Path, *, include_truth: bool = False) -> dict[str, np.ndarray]:
    """Read and check a preference file (no pickle); files of the human labels' first format are upgraded.

    Args:
        path: The ``.npz`` file.
        include_truth: Also return the evaluation-only keys (``eval_rational_labels``, ``eval_corrupted``),
            when the file has them. Off by default, so that a learner does not see them by accident.

    Raises:
        FileNotFoundError: There is no file at ``path``.
        ValueError: One line naming the file: it is not a preference file (empty, truncated, a ``.npy``,
            not an ``.npz``, pickled objects, another format: as :meth:`pbrl_envs.PbRLEnv.load_state`
            says of state files), or it does not fit the format, naming the key.
    """
    data = read_npz(path, "a pbrl_envs preference file")
    if str(data.get("format", "")) == LEGACY_FORMAT:
        data = _upgrade_legacy(data)
    refused = f"{path} is not a pbrl_envs preference file"
    if "format" not in data:
        keys = ", ".join(sorted(data)[:5]) + (", ..." if len(data) > 5 else "")
        raise ValueError(f"{refused} (no key 'format'; its keys: {keys or 'none'})")
    if data["format"].ndim != 0 or str(data["format"]) != FORMAT:
        raise ValueError(f"{refused} (format {str(data['format'])!r}, expected {FORMAT!r})")
    data = validate(data, str(path))
    if not include_truth:
        for name in TRUTH_KEYS:
            data.pop(name, None)
    return data


def _upgrade_legacy(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Format 1 held human labels only, without ``teacher``, ``env_step`` and ``query_id``."""
    n = len(data.get("labels", ()))
    return {
        **data,
        "format": np.asarray(FORMAT),
        "teacher": np.full(n, "human"),
        "env_step": np.full(n, -1, dtype=np.int64),
        "query_id": np.full(n, -1, dtype=np.int64),
    }


def _numpy_dtype(kind: str) -> Any:
    return str if kind == "str" else np.dtype(kind)


def _dtype_matches(dtype: np.dtype, kind: str) -> bool:
    if kind == "str":
        return dtype.kind == "U"
    return dtype == np.dtype(kind)
