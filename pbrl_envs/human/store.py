"""The labelling directory: a SQLite database of runs, segment pairs and labels, next to a clip folder.

One directory serves every run and every labeller of an experiment. Training processes write pairs into
it (through :class:`pbrl_envs.human.HumanTeacher`), ``pbrl-label serve`` reads pairs from it and writes
labels, and ``pbrl-label export`` reads it all back. Every write is one committed SQLite transaction in
WAL mode with ``synchronous=FULL``, so a killed process loses nothing that was acknowledged, and any
number of processes may use the directory at once.

Layout::

    LABEL_DIR/labels.sqlite    runs, labellers (token hashes only), pairs with their labels
    LABEL_DIR/clips/           one clip per segment (ID-0.webm, ID-1.webm; .webp in older directories)

Pair ids are random (``secrets``), never derived from the run, so neither a pair id nor its order (pairs
are served by a random key across all runs) tells a labeller which run or algorithm asked.

Several people can label one experiment at once: a pair shown to one labeller is leased to them for
``lease_s`` seconds and shown to nobody else meanwhile (:mod:`pbrl_envs.human.store_leases`). The labelling
server enforces the lease (``record_label(..., holder_only=True)``): an answer to a pair leased to someone
else is refused (:class:`PairLeased`, a 409); and if two answer a free pair, the first answer stands. The
directory is the experimenter's alone (``0700``, ``labels.sqlite`` ``0600``), since it holds every label
and the token hashes.

This module holds :class:`LabelStore`, the operations the rest of the package calls (labellers, runs,
pairs, labels, clips); the tables, their upgrades and the transactions are in
:mod:`pbrl_envs.human.store_schema`, the rows and their checks in :mod:`pbrl_envs.human.store_records`,
the export's reading in :mod:`pbrl_envs.human.store_export`. Their public names import from here too.

Example:
    >>> import tempfile
    >>> store = LabelStore(tempfile.mkdtemp())
    >>> token = store.add_labeller("alice")
    >>> store.labeller_for_token(token)
    'alice'
    >>> store.labeller_for_token("not-a-token") is None
    True
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import secrets
import sqlite3
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_envs.human.store_export import dataset, export_rows
from pbrl_envs.human.store_leases import (
    LEASE_SECONDS,
    PairLeased,
    check_lease_seconds,
    lease_next,
    refuse_if_leased,
)
from pbrl_envs.human.store_records import (
    LABEL_COLUMNS,
    LABEL_VALUES,
    NAME_PATTERN,
    PAIR_ID_PATTERN,
    NewPair,
    PendingPair,
    StoredLabel,
    WaitingRun,
    check_name,
    new_pair_id,
    parse_label,
    segment_blob,
    stored_label,
)
from pbrl_envs.human.store_schema import PENDING_FOR_LABELLER, SCHEMA_VERSION, open_database, transaction

__all__ = [
    "LABEL_VALUES",
    "LEASE_SECONDS",
    "NAME_PATTERN",
    "PAIR_ID_PATTERN",
    "SCHEMA_VERSION",
    "LabelStore",
    "NewPair",
    "PairLeased",
    "PendingPair",
    "StoredLabel",
    "WaitingRun",
    "check_name",
    "new_pair_id",
    "parse_label",
]


def _token_hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8", errors="surrogatepass")).hexdigest()


class LabelStore:
    """A labelling directory (created if missing); safe to use from several threads and processes.

    Args:
        directory: The labelling directory.
        create: Create it when missing; with ``False`` a missing directory is an error (the server and
            the exporter use this, so that a typo does not silently start an empty experiment).
        lease_s: How long a pair shown to one labeller (:meth:`next_pair`) is kept from the others.
        clock: The time in seconds that leases and answers are stamped with (``time.time``; a test may
            pass its own to step leases deterministically).

    Raises:
        FileNotFoundError: ``create=False`` and there is no database in ``directory``.
        ValueError: The database has another schema version, or ``lease_s`` is not positive.
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        create: bool = True,
        lease_s: float = LEASE_SECONDS,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.lease_s = check_lease_seconds(lease_s)
        self.clock = clock
        self.directory = Path(directory).resolve()
        self.clip_dir = self.directory / "clips"
        """Where the clips are; the server serves nothing outside it."""
        self.database = self.directory / "labels.sqlite"
        open_database(self.database, self.clip_dir, create=create)

    def _transaction(self, write: bool = False) -> contextlib.AbstractContextManager[sqlite3.Connection]:
        """One transaction on the directory's database (:func:`~pbrl_envs.human.store_schema.transaction`)."""
        return transaction(self.database, write)

    # ----------------------------------------------------------------------------- labellers
    def add_labeller(self, name: str) -> str:
        """Register a labeller and return their new token (only its hash is stored; show it once).

        Raises:
            ValueError: The name is not allowed or is taken.
        """
        check_name(name, "labeller name")
        token = secrets.token_urlsafe(24)
        with self._transaction(write=True) as db:
            if db.execute("SELECT 1 FROM labellers WHERE name = ?", (name,)).fetchone():
                raise ValueError(f"labeller {name!r} already exists in {self.directory}")
            db.execute("INSERT INTO labellers VALUES (?, ?, ?)", (name, _token_hash(token), self.clock()))
        return token

    def labellers(self) -> list[str]:
        """Every labeller's name, in the order they were added."""
        with self._transaction() as db:
            return [row[0] for row in db.execute("SELECT name FROM labellers ORDER BY created, name")]

    def labeller_for_token(self, token: Any) -> str | None:
        """The labeller whose token this is, or ``None`` for anything else (any type, any length)."""
        if not isinstance(token, str) or not 0 < len(token) <= 256:
            return None
        with self._transaction() as db:
            row = db.execute("SELECT name FROM labellers WHERE token_sha256 = ?", (_token_hash(token),))
            found = row.fetchone()
        return None if found is None else str(found[0])

    # ---------------------------------------------------------------------------------- runs
    def open_run(
        self, run: str, env_id: str, *, labeller: str | None = None, info: dict[str, Any] | None = None
    ) -> int:
        """Attach a run (or find it again after a restart) and return its number (1, 2, ...).

        Args:
            run: The run's name, unique in the directory.
            env_id: The env it trains on (kept for export).
            labeller: Only this labeller is shown the run's pairs (the paper's one-run-per-labeller
                protocol); ``None`` lets any labeller answer.
            info: JSON-ready notes kept for export (for example the algorithm); never shown on the page.

        Raises:
            ValueError: A bad name, or the run exists with another env or labeller.
        """
        check_name(run, "run name")
        if labeller is not None:
            check_name(labeller, "labeller name")
        with self._transaction(write=True) as db:
            row = db.execute("SELECT number, env_id, labeller FROM runs WHERE run = ?", (run,)).fetchone()
            if row is not None:
                if (row[1], row[2]) != (env_id, labeller):
                    raise ValueError(
                        f"run {run!r} already exists in {self.directory} with env {row[1]!r} and labeller "
                        f"{row[2]!r}, not {env_id!r} and {labeller!r}: pick another run name"
                    )
                return int(row[0])
            number = db.execute("SELECT COALESCE(MAX(number), 0) + 1 FROM runs").fetchone()[0]
            db.execute(
                "INSERT INTO runs VALUES (?, ?, ?, ?, ?, ?)",
                (run, number, env_id, labeller, self.clock(), json.dumps(info or {}, sort_keys=True)),
            )
        return int(number)

    def runs(self) -> list[dict[str, Any]]:
        """Every run with its number, env, labeller, info, and how many of its pairs are answered."""
        with self._transaction() as db:
            rows = db.execute(
                "SELECT r.run, r.number, r.env_id, r.labeller, r.info, COUNT(p.pair_id), "
                "COALESCE(SUM(p.labelled), 0), COALESCE(MAX(p.session), 0) "
                "FROM runs r LEFT JOIN pairs p ON p.run = r.run GROUP BY r.run ORDER BY r.number"
            ).fetchall()
        keys = ("run", "number", "env_id", "labeller", "info", "pairs", "labelled", "sessions")
        return [{**dict(zip(keys, row, strict=True)), "info": json.loads(row[4])} for row in rows]

    # --------------------------------------------------------------------------------- pairs
    def find_pairs(
        self, run: str, starts0: Sequence[int], starts1: Sequence[int]
    ) -> list[StoredLabel | None]:
        """Each (start0, start1) pair the run already asked about, or ``None`` where it is new."""
        with self._transaction() as db:
            return [
                stored_label(
                    db.execute(
                        f"SELECT {LABEL_COLUMNS} FROM pairs WHERE run = ? AND start0 = ? AND start1 = ?",
                        (run, int(a), int(b)),
                    ).fetchone()
                )
                for a, b in zip(starts0, starts1, strict=True)
            ]

    def add_pairs(self, run: str, session: int, pairs: Sequence[NewPair]) -> None:
        """Queue ``pairs`` of one feedback session of ``run`` for labelling, all in one transaction."""
        now = self.clock()
        with self._transaction(write=True) as db:
            if db.execute("SELECT 1 FROM runs WHERE run = ?", (run,)).fetchone() is None:
                raise ValueError(f"run {run!r} is not attached to {self.directory}: call open_run first")
            first = db.execute("SELECT COUNT(*) FROM pairs WHERE run = ?", (run,)).fetchone()[0]
            for offset, pair in enumerate(pairs):
                if not PAIR_ID_PATTERN.fullmatch(pair.pair_id):
                    raise ValueError(f"pair id {pair.pair_id!r} is not 32 hex digits")
                db.execute(
                    "INSERT INTO pairs (pair_id, run, session, position, start0, start1, clip0, clip1, "
                    "shuffle_key, created, segment0, segment1, swapped) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        pair.pair_id,
                        run,
                        int(session),
                        first + offset,
                        int(pair.start0),
                        int(pair.start1),
                        pair.clip0,
                        pair.clip1,
                        secrets.token_hex(8),
                        now,
                        segment_blob(observations=pair.observations0, actions=pair.actions0),
                        segment_blob(observations=pair.observations1, actions=pair.actions1),
                        int(bool(pair.swapped)),
                    ),
                )

    def last_session(self, run: str) -> int:
        """The newest feedback session of ``run`` with pairs in the store (0 before its first)."""
        with self._transaction() as db:
            row = db.execute("SELECT COALESCE(MAX(session), 0) FROM pairs WHERE run = ?", (run,)).fetchone()
        return int(row[0])

    def labels(self, pair_ids: Sequence[str]) -> list[StoredLabel]:
        """Where each pair stands, in the order given.

        Raises:
            KeyError: A pair id that is not in the store.
        """
        with self._transaction() as db:
            rows = [
                db.execute(
                    f"SELECT {LABEL_COLUMNS} FROM pairs WHERE pair_id = ?",
                    (pair_id,),
                ).fetchone()
                for pair_id in pair_ids
            ]
        missing = [pair_id for pair_id, row in zip(pair_ids, rows, strict=True) if row is None]
        if missing:
            raise KeyError(f"pair ids not in {self.database}: {missing[:3]}")
        return [stored_label(row) for row in rows]  # type: ignore[misc]

    def next_pair(self, labeller: str) -> PendingPair | None:
        """The unlabelled pair ``labeller`` should see next, leased to them for :attr:`lease_s` seconds.

        The pair they already hold comes first (a reloaded page shows the same pair, and its lease is
        renewed); otherwise the first pair by a random key across every run that nobody else holds.
        ``None`` when every pair they may answer is answered or held by someone else.
        """
        now = self.clock()
        with self._transaction(write=True) as db:
            row = lease_next(db, labeller, now, self.lease_s)
        if row is None:
            return None
        pair_id, clip0, clip1, swapped = row
        return PendingPair(pair_id, clip1, clip0) if swapped else PendingPair(pair_id, clip0, clip1)

    def record_label(self, pair_id: Any, answer: Any, labeller: str, *, holder_only: bool = False) -> bool:
        """Store ``labeller``'s answer (``left``, ``right``, ``equal`` or ``skip``) to a pair, durably.

        ``left`` and ``right`` are the sides the page showed; a pair shown swapped is stored in the
        run's order (``left`` then means the second segment, label 1.0).

        Args:
            pair_id: The pair.
            answer: The answer's name.
            labeller: Who answers.
            holder_only: Enforce the lease: refuse the answer when the pair is leased to another labeller
                whose lease has not run out. The labelling server always passes ``True``; the default
                lets the experimenter's own scripts record answers regardless of who is looking.

        Returns:
            ``True`` if stored; ``False`` if the pair had been answered already (the first answer stands).

        Raises:
            ValueError: A malformed pair id or answer.
            KeyError: An unknown pair id, or one this labeller may not answer.
            PairLeased: ``holder_only`` and the pair is leased to someone else.
        """
        if not isinstance(pair_id, str) or not PAIR_ID_PATTERN.fullmatch(pair_id):
            raise ValueError(f"pair id {pair_id!r} is not 32 hex digits")
        label = parse_label(answer)
        now = self.clock()
        with self._transaction(write=True) as db:
            row = db.execute(
                "SELECT p.labelled, r.labeller, p.swapped, p.leased_by, p.lease_until "
                "FROM pairs p JOIN runs r ON r.run = p.run WHERE pair_id = ?",
                (pair_id,),
            ).fetchone()
            if row is None or row[1] not in (None, labeller):
                raise KeyError(f"no pair {pair_id} for labeller {labeller!r}")
            if row[0]:
                return False
            if holder_only:
                refuse_if_leased(pair_id, row[3], row[4], labeller, now)
            if row[2] and label in (0.0, 1.0):
                label = 1.0 - label
            db.execute(
                "UPDATE pairs SET labelled = 1, label = ?, labeller = ?, labelled_at = ? WHERE pair_id = ?",
                (label, labeller, now, pair_id),
            )
        return True

    def clip_file(self, clip_name: str) -> Path:
        """The path of a clip named in the store, checked to lie inside :attr:`clip_dir`.

        Raises:
            ValueError: The name would leave the clip folder.
        """
        path = (self.clip_dir / clip_name).resolve()
        if path.parent != self.clip_dir:
            raise ValueError(f"clip name {clip_name!r} leaves the clip folder")
        return path

    def clip_for(self, pair_id: str, side: int, labeller: str) -> Path | None:
        """The clip shown on side 0 (left) or 1 (right) of a pair this labeller may see, or ``None``."""
        if not isinstance(pair_id, str) or not PAIR_ID_PATTERN.fullmatch(pair_id) or side not in (0, 1):
            return None
        with self._transaction() as db:
            row = db.execute(
                "SELECT p.clip0, p.clip1, r.labeller, p.swapped FROM pairs p JOIN runs r ON r.run = p.run "
                "WHERE pair_id = ?",
                (pair_id,),
            ).fetchone()
        if row is None or row[2] not in (None, labeller):
            return None
        return self.clip_file(row[1 - side if row[3] else side])

    def waiting_runs(self, labeller: str) -> list[WaitingRun]:
        """The runs with pairs this labeller may answer, by number."""
        with self._transaction() as db:
            rows = db.execute(
                f"SELECT r.number, MAX(p.session), COUNT(*) {PENDING_FOR_LABELLER} "
                "GROUP BY r.number ORDER BY r.number",
                (labeller,),
            ).fetchall()
        return [WaitingRun(int(n), int(s), int(c)) for n, s, c in rows]

    def answered_by(self, labeller: str) -> int:
        """How many pairs ``labeller`` has answered."""
        with self._transaction() as db:
            return int(db.execute("SELECT COUNT(*) FROM pairs WHERE labeller = ?", (labeller,)).fetchone()[0])

    def export(self, run: str | None = None, *, include_unlabelled: bool = False) -> dict[str, np.ndarray]:
        """The collected preferences as arrays (see :func:`pbrl_envs.human.export.write_dataset`).

        Args:
            run: Only this run; ``None`` for every run.
            include_unlabelled: Keep pairs nobody answered yet (label NaN, labeller ``""``).
        """
        with self._transaction() as db:
            rows = export_rows(db, run, include_unlabelled)
        return dataset(rows)
