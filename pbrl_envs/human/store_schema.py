"""The labelling database's schema: its tables, its version and upgrades, how it is opened and written.

``labels.sqlite`` holds four tables: ``meta`` (the schema version), ``labellers`` (names and token hashes
only), ``runs`` (one row per attached run, with its number, env, labeller and notes) and ``pairs`` (one row
per queried segment pair: its clips, segments, answer and lease). A database of version 1 (no lease
columns) is upgraded in place when opened; any other version is refused.

Every read and write is one transaction on a fresh connection (:func:`transaction`), in WAL mode with
``synchronous=FULL``: a killed process loses nothing that was acknowledged, and any number of processes may
use the directory at once. The directory and its clip folder are created ``0700`` and the database
``0600`` (SQLite gives its WAL files the database's mode).

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> directory = Path(tempfile.mkdtemp())
    >>> open_database(directory / "labels.sqlite", directory / "clips", create=True)
    >>> with transaction(directory / "labels.sqlite") as db:
    ...     db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()[0] == SCHEMA_VERSION
    True
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from collections.abc import Iterator
from pathlib import Path

SCHEMA_VERSION = "2"
"""Stored in the database; a directory of another version is refused (version 1, without leases, is
upgraded in place when opened)."""

LEASE_COLUMNS = ("leased_by TEXT", "lease_until REAL NOT NULL DEFAULT 0")
"""The columns schema version 2 added to ``pairs`` (an upgrade from version 1 adds them)."""

SCHEMA = f"""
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
    {", ".join(LEASE_COLUMNS)},
    UNIQUE (run, start0, start1));
CREATE INDEX IF NOT EXISTS pending ON pairs (labelled, shuffle_key);
"""

PENDING_FOR_LABELLER = (
    "FROM pairs p JOIN runs r ON r.run = p.run "
    "WHERE p.labelled = 0 AND (r.labeller IS NULL OR r.labeller = ?)"
)
"""The unlabelled pairs one labeller may answer (the parameter is the labeller's name)."""


def open_database(database: Path, clip_dir: Path, *, create: bool) -> None:
    """Make the labelling directory of ``database`` ready: private folders, the tables, the current version.

    Args:
        database: The directory's ``labels.sqlite``.
        clip_dir: The directory's clip folder.
        create: Create the directory and the database when missing.

    Raises:
        FileNotFoundError: ``create=False`` and there is no database.
        ValueError: The database has another schema version.
    """
    directory = database.parent
    if not create and not database.exists():
        raise FileNotFoundError(
            f"{directory} is not a labelling directory (no labels.sqlite); it is created by the "
            "first query of a run with the human teacher, or by 'pbrl-label add-labeller'"
        )
    _private_directory(directory)
    _private_directory(clip_dir)
    try:  # SQLite would create it world-readable (umask 022); its WAL files copy this mode
        os.close(os.open(database, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
    except FileExistsError:
        pass
    with transaction(database, write=True) as db:
        for statement in filter(str.strip, SCHEMA.split(";")):
            db.execute(statement)
        db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (SCHEMA_VERSION,))
        found = db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()[0]
        if found == "1":
            found = _upgrade_from_1(db)
    if found != SCHEMA_VERSION:
        raise ValueError(f"{database} has schema version {found}, this code reads {SCHEMA_VERSION}")


def _upgrade_from_1(db: sqlite3.Connection) -> str:
    """Add the lease columns to a version-1 database (inside the opening transaction); the new version."""
    for column in LEASE_COLUMNS:
        db.execute(f"ALTER TABLE pairs ADD COLUMN {column}")
    db.execute("UPDATE meta SET value = ? WHERE key = 'schema'", (SCHEMA_VERSION,))
    return SCHEMA_VERSION


@contextlib.contextmanager
def transaction(database: Path, write: bool = False) -> Iterator[sqlite3.Connection]:
    """A fresh connection whose statements commit together (or not at all) when the block ends.

    Writers take SQLite's write lock at the start (``BEGIN IMMEDIATE``), so two writers never
    deadlock; readers see one consistent snapshot and never block anyone (WAL).
    """
    db = sqlite3.connect(database, timeout=60.0, isolation_level=None)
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


def _private_directory(path: Path) -> None:
    """Make ``path`` (and missing parents) with mode 0700 for the folder itself, whatever the umask."""
    if not path.is_dir():
        path.mkdir(parents=True, exist_ok=True)
        path.chmod(0o700)
