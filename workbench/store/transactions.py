"""The connection and its transactions.

Every write is one transaction (`BEGIN IMMEDIATE ... COMMIT`) in WAL mode with `synchronous=FULL`, so a process
killed in the middle of a write leaves the database as it was before that write, and nothing committed earlier is
lost. Geometry files are written (atomically, by rename) before the row that refers to them; a file left over by
a killed process is harmless and is reused by the next write of the same content, and one written inside a
transaction that rolls back is removed again.
"""

from __future__ import annotations

import contextlib
import getpass
import os
import shutil
import sqlite3
import tempfile
import threading
from datetime import datetime, timezone
from pathlib import Path

from .. import workspace
from ..errors import WorkbenchError
from .schema import current_version, migrate

DB_NAME = "workbench.db"


class DatabaseDamaged(WorkbenchError):
    """The workspace database file cannot be read as a database (corrupt, truncated, not SQLite)."""


def damaged_message(exc: Exception, path=None) -> str:
    """One line for an sqlite3 error: a busy database is not a damaged one."""
    text = str(exc) or type(exc).__name__
    if isinstance(exc, sqlite3.OperationalError) and ("locked" in text or "busy" in text):
        return f"the workspace database is busy ({text}): another workbench holds it; try again"
    where = f" ({path})" if path else ""
    return f"the workspace database is damaged{where}: {text}; run `workbench doctor`"


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def default_operator() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 - no login name (containers): still record something
        return os.environ.get("USER") or "unknown"


class Database:
    """A connection to the workspace database: opened, migrated, and written only in `transaction()`s. Use as a
    context manager, or call `close()`. `Store` adds the queries."""

    def __init__(self, path: str | Path | None = None):
        self.path = Path(path) if path is not None else workspace.home() / DB_NAME
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.root = self.path.parent
        self._lock = threading.RLock()
        self._depth = 0  # nesting of transaction()
        self._new_geometry: list[str] = []  # geometry files written inside the open transaction
        self.conn = None
        try:
            self.conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
            self.conn.row_factory = sqlite3.Row
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=FULL")
            self.conn.execute("PRAGMA foreign_keys=ON")
            self.conn.execute("PRAGMA busy_timeout=30000")
            migrate(self.conn, self.path, self.transaction, now)
        except sqlite3.DatabaseError as exc:  # not a database, or a truncated one: one line, never a traceback
            self.close()
            raise DatabaseDamaged(damaged_message(exc, self.path)) from None

    # -- plumbing ------------------------------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        with self._lock:
            if self.conn is not None:
                self.conn.close()
                self.conn = None

    @contextlib.contextmanager
    def transaction(self):
        """One write transaction; everything in it is committed together or not at all. Nested inside another
        (e.g. `dataset import` wrapping its objects and results), it is a savepoint of the outer one: the outer
        transaction still commits or rolls back everything. Geometry files written inside a transaction that is
        rolled back are removed again (no row can refer to them: they did not exist when it began)."""
        with self._lock:
            outer = self._depth == 0
            sp = f"sp{self._depth}"
            self.conn.execute("BEGIN IMMEDIATE" if outer else f"SAVEPOINT {sp}")
            mark = len(self._new_geometry)
            self._depth += 1
            try:
                yield self.conn
            except BaseException:
                self._depth -= 1
                for rel in self._new_geometry[mark:]:
                    (self.root / rel).unlink(missing_ok=True)
                del self._new_geometry[mark:]
                self.conn.execute("ROLLBACK" if outer else f"ROLLBACK TO {sp}")
                if not outer:
                    self.conn.execute(f"RELEASE {sp}")
                raise
            self._depth -= 1
            self.conn.execute("COMMIT" if outer else f"RELEASE {sp}")
            if outer:
                self._new_geometry.clear()

    def _q(self, sql: str, args=()) -> list[sqlite3.Row]:
        with self._lock:
            return self.conn.execute(sql, args).fetchall()

    def schema_version(self) -> int:
        with self._lock:
            return current_version(self.conn)

    def _store_geometry(self, src: Path, move: bool = False) -> tuple[str, str]:
        """Copy (or move) a geometry file into the workspace under its content hash; (hash, relative path)."""
        from ..geometry import file_hash

        h = file_hash(src)
        ext = src.suffix.lower()
        rel = Path("geometry") / h[:2] / f"{h}{ext}"
        dest = self.root / rel
        if not dest.exists():
            dest.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=".tmp-", suffix=ext)
            os.close(fd)
            try:
                if move:
                    shutil.move(str(src), tmp)
                else:
                    shutil.copyfile(src, tmp)
                with open(tmp, "rb") as fh:
                    os.fsync(fh.fileno())
                os.replace(tmp, dest)
                if self._depth:
                    self._new_geometry.append(rel.as_posix())
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
        elif move:
            Path(src).unlink(missing_ok=True)
        return h, rel.as_posix()
