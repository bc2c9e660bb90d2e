"""The session catalog: an SQLite index of stored sessions (recordings, scans, reports).

One file (the app keeps it at ``<data_dir>/catalog.sqlite``) with two tables::

    meta(key TEXT PRIMARY KEY, value TEXT)          -- "schema_version" = "1", "created"
    sessions(id INTEGER PRIMARY KEY AUTOINCREMENT,
             kind TEXT NOT NULL,                     -- "recording", "scan", "report", ...
             path TEXT NOT NULL UNIQUE,              -- absolute path of the folder or file
             created TEXT NOT NULL,                  -- ISO 8601 time the session was made
             added REAL NOT NULL,                    -- time.time() it was indexed
             summary TEXT NOT NULL)                  -- JSON object (frames, fps, source, ...)

The catalog only indexes: removing an entry never deletes the session's files. Adding a path
that is already indexed updates its entry (so re-indexing is safe). Every call opens its own
short-lived connection, so the catalog can be used from any thread. A catalog written by a
newer schema raises CompatibilityError instead of being changed. Documented in docs/gui.md ("Session catalog").
"""
from __future__ import annotations

import json
import os
import sqlite3
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator

from core.errors import CompatibilityError, InputError
from core.io.atomic import _json_default

SCHEMA_VERSION = 1
CATALOG_FILENAME = "catalog.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    kind TEXT NOT NULL,
    path TEXT NOT NULL UNIQUE,
    created TEXT NOT NULL,
    added REAL NOT NULL,
    summary TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS sessions_kind ON sessions(kind);
"""


@dataclass(frozen=True)
class Session:
    """One catalog entry."""

    id: int
    kind: str
    path: str
    created: str
    added: float
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def exists(self) -> bool:
        """True when the indexed file or folder is still on disk."""
        return Path(self.path).exists()


class Catalog:
    """The SQLite session index at ``path`` (created on first use)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            self._init_schema(db)

    # ------------------------------------------------------------------ plumbing
    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        try:
            db = sqlite3.connect(self.path, timeout=5.0)
        except sqlite3.Error as exc:
            raise InputError(f"Cannot open the session catalog {self.path}: {exc}. "
                             "Check that the folder is writable.") from exc
        try:
            with db:  # one transaction: commit on success, roll back on error
                yield db
        except sqlite3.DatabaseError as exc:
            raise InputError(f"The session catalog {self.path} is damaged or locked ({exc}). "
                             "Close other Weldscope windows; if it persists, move the file away and "
                             "Weldscope will start a new, empty catalog.") from exc
        finally:
            db.close()

    def _init_schema(self, db: sqlite3.Connection) -> None:
        row = None
        try:
            row = db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        except sqlite3.OperationalError:
            row = None  # new file: no tables yet
        if row is not None and int(row[0]) > SCHEMA_VERSION:
            raise CompatibilityError(
                f"The session catalog {self.path} was written by a newer Weldscope (catalog schema "
                f"{row[0]}, this version reads {SCHEMA_VERSION}). Update Weldscope to use it.")
        db.executescript(_SCHEMA)
        if row is None:
            db.execute("INSERT OR REPLACE INTO meta(key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            db.execute("INSERT OR IGNORE INTO meta(key, value) VALUES ('created', ?)",
                       (datetime.now(timezone.utc).isoformat(timespec="seconds"),))

    @property
    def schema_version(self) -> int:
        with self._connect() as db:
            return int(db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()[0])

    @staticmethod
    def _row(r: tuple) -> Session:
        try:
            summary = json.loads(r[5]) if r[5] else {}
        except ValueError:
            summary = {"error": "summary is not valid JSON"}
        return Session(id=int(r[0]), kind=r[1], path=r[2], created=r[3], added=float(r[4]), summary=summary)

    # ------------------------------------------------------------------ API
    def add(self, kind: str, path: str | os.PathLike, created: str | None = None,
            summary: dict[str, Any] | None = None) -> int:
        """Index ``path`` (stored absolute) as a session of ``kind``; returns its id.

        An already indexed path keeps its id and gets the new kind, created time and summary.
        """
        if not kind:
            raise InputError("A catalog entry needs a kind (e.g. 'recording').")
        p = str(Path(path).resolve())
        created = created or datetime.now(timezone.utc).isoformat(timespec="seconds")
        text = json.dumps(summary or {}, default=_json_default, allow_nan=True)
        with self._connect() as db:
            db.execute(
                "INSERT INTO sessions(kind, path, created, added, summary) VALUES (?, ?, ?, ?, ?) "
                "ON CONFLICT(path) DO UPDATE SET kind=excluded.kind, created=excluded.created, "
                "added=excluded.added, summary=excluded.summary",
                (kind, p, created, time.time(), text))
            return int(db.execute("SELECT id FROM sessions WHERE path=?", (p,)).fetchone()[0])

    def list(self, kind: str | None = None) -> list[Session]:
        """Entries, newest first (by created time, then id); only ``kind`` when given."""
        q = "SELECT id, kind, path, created, added, summary FROM sessions"
        args: tuple = ()
        if kind is not None:
            q += " WHERE kind=?"
            args = (kind,)
        q += " ORDER BY created DESC, id DESC"
        with self._connect() as db:
            return [self._row(r) for r in db.execute(q, args).fetchall()]

    def get(self, key: int | str | os.PathLike) -> Session | None:
        """The entry with id ``key`` (int) or path ``key`` (str / Path), or None."""
        with self._connect() as db:
            if isinstance(key, int):
                r = db.execute("SELECT id, kind, path, created, added, summary FROM sessions WHERE id=?",
                               (key,)).fetchone()
            else:
                r = db.execute("SELECT id, kind, path, created, added, summary FROM sessions WHERE path=?",
                               (str(Path(key).resolve()),)).fetchone()
        return self._row(r) if r else None

    def remove(self, key: int | str | os.PathLike) -> bool:
        """Remove the entry (by id or path) from the index; the files stay. True if one was removed."""
        with self._connect() as db:
            if isinstance(key, int):
                cur = db.execute("DELETE FROM sessions WHERE id=?", (key,))
            else:
                cur = db.execute("DELETE FROM sessions WHERE path=?", (str(Path(key).resolve()),))
            return cur.rowcount > 0

    def __len__(self) -> int:
        with self._connect() as db:
            return int(db.execute("SELECT COUNT(*) FROM sessions").fetchone()[0])


def open_catalog(data_dir: str | os.PathLike) -> Catalog:
    """The catalog file inside the application data folder ``data_dir``."""
    return Catalog(Path(data_dir) / CATALOG_FILENAME)
