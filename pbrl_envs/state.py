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

_DAMAGED = (EOFError, zipfile.BadZipFile, zlib.error)
"""What ``np.load`` raises for a truncated or damaged ``.npz`` archive, on opening it or on reading a key."""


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
        flat = read_npz(path, "a pbrl_envs state file")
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


def read_npz(path: str | os.PathLike[str], what: str) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive at ``path``, read without pickle.

    The state files and the preference datasets (:func:`pbrl_envs.datasets.load_dataset`) are read with
    it, so that a damaged or foreign file is one line, ``{path} is not {what} ({reason})``, whatever NumPy
    raises for it (a ``BadZipFile``, an ``EOFError``, "pickled (object) data" for a text file...).

    Raises:
        FileNotFoundError: There is no file at ``path``.
        ValueError: The file is not an ``.npz`` archive NumPy reads without pickle: empty, a ``.npy``
            array, not a zip archive, truncated or damaged, or holding an object array.
    """

    def refused(reason: str) -> ValueError:
        return ValueError(f"{path} is not {what} ({reason})")

    try:
        with open(path, "rb") as handle:
            head = handle.read(8)
    except FileNotFoundError:
        raise
    except OSError as error:  # a directory, no permission...
        raise refused(f"{type(error).__name__}: {error.strerror or error}") from None
    if not head:
        raise refused("the file is empty")
    if head.startswith(b"\x93NUMPY"):
        raise refused("a .npy array, not an .npz archive")
    if not head.startswith((b"PK\x03\x04", b"PK\x05\x06")):  # what np.load takes for a zip archive
        raise refused(f"not an .npz archive: it begins {head!r}")
    arrays: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as data:
            for key in data.files:
                try:
                    value = data[key]
                except ValueError as error:  # _DAMAGED is not a ValueError
                    if "Object arrays cannot be loaded" in str(error):
                        raise refused(f"key {key!r} holds Python objects, which only pickle reads") from None
                    raise refused(f"key {key!r} is not a NumPy array: {error}") from None
                if not isinstance(value, np.ndarray):  # a zip member that is no .npy file
                    raise refused(f"its member {key!r} is not a NumPy array")
                arrays[key] = value
    except _DAMAGED as error:
        reason = "cut short" if isinstance(error, EOFError) else str(error)
        raise refused(f"a truncated or damaged .npz archive: {reason}") from None
    return arrays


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
