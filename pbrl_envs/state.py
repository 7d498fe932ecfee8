"""Saving a run's teacher-side state to a pickle-free ``.npz`` file, reading it back, checking its fields."""

from __future__ import annotations

import os
import zipfile
import zlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from pbrl_envs.atomic import atomic_path

FORMAT = "pbrl_envs.state/1"
"""Written into every state file; a file of another format is refused."""

_UNREADABLE = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error)
"""What ``np.load`` raises for a truncated, empty, pickled or otherwise broken ``.npz``."""


class StateFile:
    """Nested dicts of arrays, numbers and strings, flattened into an ``.npz`` with ``/``-joined keys."""

    @staticmethod
    def write(path: str | os.PathLike[str], state: Mapping[str, Any]) -> None:
        """Write ``state`` atomically (:func:`pbrl_envs.atomic.atomic_path`): a kill never leaves half."""
        flat: dict[str, np.ndarray] = {"format": np.asarray(FORMAT)}
        _flatten(state, "", flat)
        with atomic_path(path) as temporary, temporary.open("wb") as handle:
            np.savez(handle, **flat)

    @staticmethod
    def read(path: str | os.PathLike[str]) -> dict[str, Any]:
        """Read a file written by :meth:`write` into the nested dict it came from.

        Raises:
            FileNotFoundError: There is no file at ``path``.
            ValueError: The file is not a state file (truncated, empty, a ``.npy``, not a zip, another
                format); the message names the file.
        """
        try:
            loaded = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise
        except _UNREADABLE as error:
            raise ValueError(f"{path} is not a pbrl_envs state file ({_reason(error)})") from None
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise ValueError(f"{path} is not a pbrl_envs state file (a .npy array, not an .npz archive)")
        try:
            with loaded as data:
                flat = {key: data[key] for key in data.files}
        except _UNREADABLE as error:
            raise ValueError(f"{path} is not a pbrl_envs state file ({_reason(error)})") from None
        found = str(flat.pop("format", ""))
        if found != FORMAT:
            raise ValueError(f"{path} is not a pbrl_envs state file (format {found!r}, expected {FORMAT!r})")
        nested: dict[str, Any] = {}
        for key, value in flat.items():
            *parents, leaf = key.split("/")
            node = nested
            for parent in parents:
                node = node.setdefault(parent, {})
            node[leaf] = value.item() if value.ndim == 0 else value
        return nested


def _reason(error: BaseException) -> str:
    if isinstance(error, EOFError):
        return "the file is empty or truncated"
    if isinstance(error, zipfile.BadZipFile | zlib.error):
        return f"a truncated or damaged .npz archive: {error}"
    return f"{type(error).__name__}: {error}"


def _flatten(state: Mapping[str, Any], prefix: str, out: dict[str, np.ndarray]) -> None:
    for key, value in state.items():
        if isinstance(value, Mapping):
            _flatten(value, f"{prefix}{key}/", out)
        else:
            out[f"{prefix}{key}"] = np.asarray(value)


# ----------------------------------------------------------------------- checking saved fields
def saved_field(state: Any, key: str, prefix: str = "") -> Any:
    """``state[key]``; a ``ValueError`` naming the field (``prefix/key``) when it is missing."""
    name = f"{prefix}{key}"
    if not isinstance(state, Mapping):
        where = f"{prefix.rstrip('/')} " if prefix else ""
        raise ValueError(f"saved state {where}must be a mapping of fields, got {type(state).__name__}")
    if key not in state:
        raise ValueError(f"saved state has no field {name!r}")
    return state[key]


def saved_int(value: Any, name: str, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int within ``[low, high]``; else a ``ValueError`` naming the field and the range."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ValueError(f"saved state field {name!r} must be an int, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        allowed = f"{'' if low is None else low}..{'' if high is None else high}"
        raise ValueError(f"saved state field {name!r} is {int(value)}, outside the allowed {allowed}")
    return int(value)


def saved_array(value: Any, name: str, kind: str, trailing: tuple[int, ...] = ()) -> np.ndarray:
    """``value`` as an array of shape ``(n, *trailing)`` and dtype kind ``kind``, floats finite.

    ``kind`` is ``"i"`` (integers), ``"f"`` (numbers) or ``"b"`` (booleans); anything else is a
    ``ValueError`` naming the field.
    """
    array = np.asarray(value)
    kinds = {"i": "iu", "f": "fiu", "b": "b"}[kind]
    if array.dtype.kind not in kinds:
        raise ValueError(f"saved state field {name!r} holds {array.dtype} values, not {_KIND_NAMES[kind]}")
    if array.ndim != 1 + len(trailing) or array.shape[1:] != trailing:
        expected = "(n" + "".join(f", {d}" for d in trailing) + ")"
        raise ValueError(f"saved state field {name!r} has shape {array.shape}, expected {expected}")
    if kind == "f" and array.size and not np.isfinite(array).all():
        raise ValueError(f"saved state field {name!r} holds non-finite values")
    return array


_KIND_NAMES = {"i": "integers", "f": "numbers", "b": "booleans"}
