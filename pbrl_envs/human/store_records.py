"""What the labelling store reads and writes: pairs, answers, names and segments, and their checks.

A run hands the store :class:`NewPair` rows; the store hands back :class:`StoredLabel` (where a pair
stands), :class:`PendingPair` (what a labeller's page may show: no run, no algorithm) and
:class:`WaitingRun` (a run by its number, never its name). Pair ids are random (:func:`new_pair_id`),
labeller and run names match :data:`NAME_PATTERN`, answers are the keys of :data:`LABEL_VALUES`, and a
segment is kept as the bytes of an ``.npz`` (:func:`segment_blob`, read back by :func:`blob_segment`).

Example:
    >>> parse_label("equal"), parse_label("skip") is None
    (0.5, True)
    >>> check_name("alice@lab", "labeller name")
    'alice@lab'
    >>> bool(PAIR_ID_PATTERN.fullmatch(new_pair_id()))
    True
"""

from __future__ import annotations

import io
import re
import secrets
from dataclasses import dataclass
from typing import Any

import numpy as np

LABEL_VALUES: dict[str, float | None] = {"left": 0.0, "right": 1.0, "equal": 0.5, "skip": None}
"""The answers a labeller can give, and the stored label of each (``None``: skipped, NaN in a query)."""

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@+-]{0,63}")
"""Allowed labeller and run names."""

PAIR_ID_PATTERN = re.compile(r"[0-9a-f]{32}")
"""Every pair id is 32 lowercase hex digits."""

LABEL_COLUMNS = "pair_id, start0, start1, labelled, label, labeller, labelled_at, swapped"
"""The columns a :class:`StoredLabel` is made from, in its fields' order."""


@dataclass(frozen=True)
class NewPair:
    """A segment pair a run asks about, with its clips already written under ``clips/``.

    Attributes:
        pair_id: 32 random hex digits (:func:`new_pair_id`); also names the clips.
        start0: Step id of the first segment.
        start1: Step id of the second segment.
        clip0: File name of the first segment's clip, inside ``clips/``.
        clip1: File name of the second segment's clip.
        observations0: float32 ``(H, obs_dim)`` of the first segment (kept for export).
        actions0: float32 ``(H, act_dim)``.
        observations1: float32 ``(H, obs_dim)`` of the second segment.
        actions1: float32 ``(H, act_dim)``.
        swapped: Show the second segment on the left (answers are turned back into the run's order).
    """

    pair_id: str
    start0: int
    start1: int
    clip0: str
    clip1: str
    observations0: np.ndarray
    actions0: np.ndarray
    observations1: np.ndarray
    actions1: np.ndarray
    swapped: bool = False


@dataclass(frozen=True)
class StoredLabel:
    """Where one pair stands.

    Attributes:
        pair_id: The pair.
        start0: Step id of its first segment.
        start1: Step id of its second segment.
        labelled: Whether an answer was given (a skip is an answer).
        label: 0.0 left, 1.0 right, 0.5 equal, NaN skipped or not yet labelled.
        labeller: Who answered, or ``None``.
        labelled_at: Unix time of the answer, or ``None``.
        swapped: The page showed the second segment on the left (``label`` is in the run's order).
    """

    pair_id: str
    start0: int
    start1: int
    labelled: bool
    label: float
    labeller: str | None
    labelled_at: float | None
    swapped: bool = False


@dataclass(frozen=True)
class PendingPair:
    """The next pair a labeller should see: only what the page may know (no run, no algorithm).

    Attributes:
        pair_id: The pair's random id.
        clip0: Clip file name of the segment shown on the left.
        clip1: Clip file name of the segment shown on the right.
    """

    pair_id: str
    clip0: str
    clip1: str


@dataclass(frozen=True)
class WaitingRun:
    """A run that has unlabelled pairs, as the page may show it (its number, never its name).

    Attributes:
        number: 1, 2, ... in the order runs attached to the directory.
        session: The newest feedback session with unlabelled pairs.
        pending: Unlabelled pairs of the run that this labeller may answer.
    """

    number: int
    session: int
    pending: int


def new_pair_id() -> str:
    """A fresh random pair id (32 hex digits); random by design, so it carries no run information."""
    return secrets.token_hex(16)


def check_name(name: Any, what: str) -> str:
    """Return ``name`` if it is a valid labeller or run name, else raise ``ValueError`` naming it."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ValueError(
            f"{what} {name!r} is not allowed: use 1-64 letters, digits or '_.@+-', starting with a "
            "letter or digit"
        )
    return name


def parse_label(value: Any) -> float | None:
    """The stored label of an answer name (``left``, ``right``, ``equal``, ``skip``); else ``ValueError``."""
    if not isinstance(value, str) or value not in LABEL_VALUES:
        raise ValueError(f"label {value!r} is not one of {sorted(LABEL_VALUES)}")
    return LABEL_VALUES[value]


def stored_label(row: tuple[Any, ...] | None) -> StoredLabel | None:
    """The :class:`StoredLabel` of a row of :data:`LABEL_COLUMNS`, or ``None`` for no row."""
    if row is None:
        return None
    pair_id, start0, start1, labelled, label, labeller, labelled_at, swapped = row
    return StoredLabel(
        pair_id=pair_id,
        start0=int(start0),
        start1=int(start1),
        labelled=bool(labelled),
        label=float("nan") if label is None else float(label),
        labeller=labeller,
        labelled_at=labelled_at,
        swapped=bool(swapped),
    )


def segment_blob(**arrays: np.ndarray) -> bytes:
    """A segment's arrays as the bytes of an ``.npz`` (a ``pairs`` row keeps each segment so, for export)."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def blob_segment(blob: bytes) -> dict[str, np.ndarray]:
    """The arrays of a segment kept by :func:`segment_blob` (read without pickle)."""
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        return {key: data[key] for key in data.files}
