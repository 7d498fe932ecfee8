"""Saving a run's teacher-side state to a pickle-free ``.npz`` file and reading it back."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from typing import Any

import numpy as np

FORMAT = "pbrl_envs.state/1"
"""Written into every state file; a file of another format is refused."""


class StateFile:
    """Nested dicts of arrays, numbers and strings, flattened into an ``.npz`` with ``/``-joined keys."""

    @staticmethod
    def write(path: str | os.PathLike[str], state: Mapping[str, Any]) -> None:
        """Write ``state`` atomically (a temporary file renamed over ``path``): a kill never leaves half."""
        flat: dict[str, np.ndarray] = {"format": np.asarray(FORMAT)}
        _flatten(state, "", flat)
        directory = os.path.dirname(os.path.abspath(path))
        with tempfile.NamedTemporaryFile(dir=directory, suffix=".npz", delete=False) as handle:
            np.savez(handle, **flat)
            temporary = handle.name
        os.replace(temporary, path)

    @staticmethod
    def read(path: str | os.PathLike[str]) -> dict[str, Any]:
        """Read a file written by :meth:`write` into the nested dict it came from."""
        with np.load(path, allow_pickle=False) as data:
            flat = {key: data[key] for key in data.files}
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


def _flatten(state: Mapping[str, Any], prefix: str, out: dict[str, np.ndarray]) -> None:
    for key, value in state.items():
        if isinstance(value, Mapping):
            _flatten(value, f"{prefix}{key}/", out)
        else:
            out[f"{prefix}{key}"] = np.asarray(value)
