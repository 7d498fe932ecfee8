"""Leases: a pair shown to one labeller is kept from the others for a while.

Several people can label one experiment at once: a pair shown to one labeller is leased to them for
``lease_s`` seconds (renewed each time it is shown again), and nobody else is shown it meanwhile, so no
one's time goes into an answer that would be refused. A lease that runs out (the person left) frees the
pair for the others. The labelling server enforces the lease: an answer to a pair leased to someone else is
refused (:class:`PairLeased`, a 409), so the person holding it can always answer it.

A lease is two columns of ``pairs`` (``leased_by``, ``lease_until``; :mod:`pbrl_envs.human.store_schema`);
the functions here run inside the store's transactions.

Example:
    >>> check_lease_seconds(30)
    30.0
    >>> refuse_if_leased("0" * 32, "bob", 130.0, "bob", now=100.0)  # bob holds it: his answer is taken
    >>> try:
    ...     refuse_if_leased("0" * 32, "bob", 130.0, "alice", now=100.0)
    ... except PairLeased as error:
    ...     print("their lease runs 30 s more" in str(error))
    True
"""

from __future__ import annotations

import sqlite3
from typing import Any

from pbrl_envs.human.store_schema import PENDING_FOR_LABELLER

LEASE_SECONDS = 300.0
"""How long a pair shown to a labeller is kept from the others, by default."""


class PairLeased(Exception):
    """An answer to a pair that is leased to another labeller (shown on their page); nothing was stored."""


def check_lease_seconds(lease_s: Any) -> float:
    """``lease_s`` as a float if it is a positive number of seconds, else ``ValueError``."""
    if isinstance(lease_s, bool) or not isinstance(lease_s, int | float) or not lease_s > 0:
        raise ValueError(f"lease_s must be a positive number of seconds, got {lease_s!r}")
    return float(lease_s)


def lease_next(
    db: sqlite3.Connection, labeller: str, now: float, lease_s: float
) -> tuple[str, str, str, int] | None:
    """``(pair_id, clip0, clip1, swapped)`` of the pair ``labeller`` should see next, now leased to them.

    The pair they already hold comes first (its lease is renewed); otherwise the first pair by a random key
    across every run that nobody else holds. ``None`` when every pair they may answer is answered or held
    by someone else. Runs inside a write transaction.
    """
    row = db.execute(
        f"SELECT p.pair_id, p.clip0, p.clip1, p.swapped {PENDING_FOR_LABELLER} "
        "AND (p.leased_by IS NULL OR p.leased_by = ? OR p.lease_until <= ?) "
        "ORDER BY (p.leased_by IS ? AND p.lease_until > ?) DESC, p.shuffle_key LIMIT 1",
        (labeller, labeller, now, labeller, now),
    ).fetchone()
    if row is None:
        return None
    db.execute(
        "UPDATE pairs SET leased_by = ?, lease_until = ? WHERE pair_id = ?",
        (labeller, now + lease_s, row[0]),
    )
    return row


def refuse_if_leased(
    pair_id: str, leased_by: str | None, lease_until: float, labeller: str, now: float
) -> None:
    """Raise :class:`PairLeased` if the pair is leased to another than ``labeller`` until after ``now``."""
    if leased_by not in (None, labeller) and lease_until > now:
        raise PairLeased(
            f"pair {pair_id} is being labelled by another labeller (their lease runs "
            f"{lease_until - now:.0f} s more); nothing was stored"
        )
