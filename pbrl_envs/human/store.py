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
``lease_s`` seconds (renewed each time it is shown again), and nobody else is shown it meanwhile, so no
one's time goes into an answer that would be refused. A lease that runs out (the person left) frees the
pair for the others. The labelling server enforces the lease (``record_label(..., holder_only=True)``):
an answer to a pair leased to someone else is refused (:class:`PairLeased`, a 409), so the person
holding it can always answer it; and if two answer a free pair, the first answer stands.

The directory is the experimenter's alone: it is created ``0700`` and ``labels.sqlite`` ``0600``
(SQLite gives its WAL files the database's mode), since it holds every label and the token hashes.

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
import io
import json
import os
import re
import secrets
import sqlite3
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA_VERSION = "2"
"""Stored in the database; a directory of another version is refused (version 1, without leases, is
upgraded in place when opened)."""

LEASE_SECONDS = 300.0
"""How long a pair shown to a labeller is kept from the others, by default."""

LABEL_VALUES: dict[str, float | None] = {"left": 0.0, "right": 1.0, "equal": 0.5, "skip": None}
"""The answers a labeller can give, and the stored label of each (``None``: skipped, NaN in a query)."""

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@+-]{0,63}")
"""Allowed labeller and run names."""

PAIR_ID_PATTERN = re.compile(r"[0-9a-f]{32}")
"""Every pair id is 32 lowercase hex digits."""

_LEASE_COLUMNS = ("leased_by TEXT", "lease_until REAL NOT NULL DEFAULT 0")
"""The columns schema version 2 added to ``pairs`` (an upgrade from version 1 adds them)."""

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS labellers (
    name TEXT PRIMARY KEY, token_sha256 TEXT UNIQUE NOT NULL, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run TEXT PRIMARY KEY, number INTEGER UNIQUE NOT NULL, env_id TEXT NOT NULL, labeller TEXT,
    created REAL NOT NULL, info TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS pairs (
    pair_id TEXT PRIMARY KEY, run TEXT NOT NULL REFERENCES runs(run), session INTEGER NOT NULL,
    position INTEGER NOT NULL, start0 INTEGER NOT NULL, start1 INTEGER NOT NULL,
    clip0 TEXT NOT NULL, clip1 TEXT NOT NULL, shuffle_key TEXT NOT NULL, created REAL NOT NULL,
    segment0 BLOB NOT NULL, segment1 BLOB NOT NULL, swapped INTEGER NOT NULL,
    labelled INTEGER NOT NULL DEFAULT 0, label REAL, labeller TEXT, labelled_at REAL,
    {", ".join(_LEASE_COLUMNS)},
    UNIQUE (run, start0, start1));
CREATE INDEX IF NOT EXISTS pending ON pairs (labelled, shuffle_key);
"""

_PENDING_FOR_LABELLER = (
    "FROM pairs p JOIN runs r ON r.run = p.run "
    "WHERE p.labelled = 0 AND (r.labeller IS NULL OR r.labeller = ?)"
)
"""The unlabelled pairs one labeller may answer (the parameter is the labeller's name)."""

_LABEL_COLUMNS = "pair_id, start0, start1, labelled, label, labeller, labelled_at, swapped"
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


class PairLeased(Exception):
    """An answer to a pair that is leased to another labeller (shown on their page); nothing was stored."""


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


def _token_hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8", errors="surrogatepass")).hexdigest()


def _array_bytes(**arrays: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _bytes_arrays(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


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
        if isinstance(lease_s, bool) or not isinstance(lease_s, int | float) or not lease_s > 0:
            raise ValueError(f"lease_s must be a positive number of seconds, got {lease_s!r}")
        self.lease_s = float(lease_s)
        self.clock = clock
        self.directory = Path(directory).resolve()
        self.clip_dir = self.directory / "clips"
        """Where the clips are; the server serves nothing outside it."""
        self.database = self.directory / "labels.sqlite"
        if not create and not self.database.exists():
            raise FileNotFoundError(
                f"{self.directory} is not a labelling directory (no labels.sqlite); it is created by the "
                "first query of a run with the human teacher, or by 'pbrl-label add-labeller'"
            )
        _private_directory(self.directory)
        _private_directory(self.clip_dir)
        try:  # SQLite would create it world-readable (umask 022); its WAL files copy this mode
            os.close(os.open(self.database, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        except FileExistsError:
            pass
        with self._transaction(write=True) as db:
            for statement in filter(str.strip, _SCHEMA.split(";")):
                db.execute(statement)
            db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (SCHEMA_VERSION,))
            found = db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()[0]
            if found == "1":
                for column in _LEASE_COLUMNS:
                    db.execute(f"ALTER TABLE pairs ADD COLUMN {column}")
                db.execute("UPDATE meta SET value = ? WHERE key = 'schema'", (SCHEMA_VERSION,))
                found = SCHEMA_VERSION
        if found != SCHEMA_VERSION:
            raise ValueError(f"{self.database} has schema version {found}, this code reads {SCHEMA_VERSION}")

    @contextlib.contextmanager
    def _transaction(self, write: bool = False) -> Iterator[sqlite3.Connection]:
        """A fresh connection whose statements commit together (or not at all) when the block ends.

        Writers take SQLite's write lock at the start (``BEGIN IMMEDIATE``), so two writers never
        deadlock; readers see one consistent snapshot and never block anyone (WAL).
        """
        db = sqlite3.connect(self.database, timeout=60.0, isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode = WAL")
            db.execute("PRAGMA synchronous = FULL")
            db.execute("BEGIN IMMEDIATE" if write else "BEGIN")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")
        finally:
            db.close()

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
                _stored(
                    db.execute(
                        f"SELECT {_LABEL_COLUMNS} FROM pairs WHERE run = ? AND start0 = ? AND start1 = ?",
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
                        _array_bytes(observations=pair.observations0, actions=pair.actions0),
                        _array_bytes(observations=pair.observations1, actions=pair.actions1),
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
                    f"SELECT {_LABEL_COLUMNS} FROM pairs WHERE pair_id = ?",
                    (pair_id,),
                ).fetchone()
                for pair_id in pair_ids
            ]
        missing = [pair_id for pair_id, row in zip(pair_ids, rows, strict=True) if row is None]
        if missing:
            raise KeyError(f"pair ids not in {self.database}: {missing[:3]}")
        return [_stored(row) for row in rows]  # type: ignore[misc]

    def next_pair(self, labeller: str) -> PendingPair | None:
        """The unlabelled pair ``labeller`` should see next, leased to them for :attr:`lease_s` seconds.

        The pair they already hold comes first (a reloaded page shows the same pair, and its lease is
        renewed); otherwise the first pair by a random key across every run that nobody else holds.
        ``None`` when every pair they may answer is answered or held by someone else.
        """
        now = self.clock()
        with self._transaction(write=True) as db:
            row = db.execute(
                f"SELECT p.pair_id, p.clip0, p.clip1, p.swapped {_PENDING_FOR_LABELLER} "
                "AND (p.leased_by IS NULL OR p.leased_by = ? OR p.lease_until <= ?) "
                "ORDER BY (p.leased_by IS ? AND p.lease_until > ?) DESC, p.shuffle_key LIMIT 1",
                (labeller, labeller, now, labeller, now),
            ).fetchone()
            if row is None:
                return None
            db.execute(
                "UPDATE pairs SET leased_by = ?, lease_until = ? WHERE pair_id = ?",
                (labeller, now + self.lease_s, row[0]),
            )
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
            if holder_only and row[3] not in (None, labeller) and row[4] > now:
                raise PairLeased(
                    f"pair {pair_id} is being labelled by another labeller (their lease runs "
                    f"{row[4] - now:.0f} s more); nothing was stored"
                )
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
                f"SELECT r.number, MAX(p.session), COUNT(*) {_PENDING_FOR_LABELLER} "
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
        query = (
            "SELECT p.run, r.env_id, r.info, p.session, p.start0, p.start1, p.segment0, p.segment1, "
            "p.labelled, p.label, p.labeller, p.labelled_at, p.pair_id "
            "FROM pairs p JOIN runs r ON r.run = p.run"
        )
        conditions, arguments = [], []
        if run is not None:
            conditions.append("p.run = ?")
            arguments.append(run)
        if not include_unlabelled:
            conditions.append("p.labelled = 1")
        if conditions:
            query += " WHERE " + " AND ".join(conditions)
        with self._transaction() as db:
            rows = db.execute(query + " ORDER BY r.number, p.position", arguments).fetchall()
        return _dataset(rows)


def _private_directory(path: Path) -> None:
    """Make ``path`` (and missing parents) with mode 0700 for the folder itself, whatever the umask."""
    if not path.is_dir():
        path.mkdir(parents=True, exist_ok=True)
        path.chmod(0o700)


def _stored(row: tuple[Any, ...] | None) -> StoredLabel | None:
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


def _dataset(rows: list[tuple[Any, ...]]) -> dict[str, np.ndarray]:
    segments0 = [_bytes_arrays(row[6]) for row in rows]
    segments1 = [_bytes_arrays(row[7]) for row in rows]
    runs_by_shape: dict[tuple, set[str]] = {}
    for row, *pair in zip(rows, segments0, segments1, strict=True):
        for segment in pair:
            shape = (segment["observations"].shape, segment["actions"].shape)
            runs_by_shape.setdefault(shape, set()).add(row[0])
    if len(runs_by_shape) > 1:
        listed = "; ".join(
            f"obs {obs}, actions {act}: {', '.join(sorted(names))}"
            for (obs, act), names in runs_by_shape.items()
        )
        raise ValueError(
            f"these runs hold segments of different shapes ({listed}): export one run at a time (--run RUN)"
        )

    def stack(segments: list[dict[str, np.ndarray]], key: str) -> np.ndarray:
        return np.stack([s[key] for s in segments]) if segments else np.zeros((0, 0, 0), np.float32)

    return {
        "observations0": stack(segments0, "observations"),
        "actions0": stack(segments0, "actions"),
        "observations1": stack(segments1, "observations"),
        "actions1": stack(segments1, "actions"),
        "labels": np.array([np.nan if r[9] is None else r[9] for r in rows], dtype=np.float32),
        "labelled": np.array([bool(r[8]) for r in rows], dtype=bool),
        "labeller": np.array([r[10] or "" for r in rows], dtype=str),
        "labelled_at": np.array([np.nan if r[11] is None else r[11] for r in rows], dtype=np.float64),
        "run": np.array([r[0] for r in rows], dtype=str),
        "env_id": np.array([r[1] for r in rows], dtype=str),
        "run_info": np.array([r[2] for r in rows], dtype=str),
        "session": np.array([r[3] for r in rows], dtype=np.int64),
        "start0": np.array([r[4] for r in rows], dtype=np.int64),
        "start1": np.array([r[5] for r in rows], dtype=np.int64),
        "pair_id": np.array([r[12] for r in rows], dtype=str),
    }
