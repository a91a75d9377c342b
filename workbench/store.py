"""The workspace's embedded SQLite store: datasets, objects (geometry files kept under their content hash),
raw pull-off attempts and C_combined per (object, gripper).

Every write is one transaction (`BEGIN IMMEDIATE ... COMMIT`) in WAL mode with `synchronous=FULL`, so a process
killed in the middle of a write leaves the database as it was before that write, and nothing committed earlier is
lost. Geometry files are written (atomically, by rename) before the row that refers to them; a file left over by
a killed process is harmless and is reused by the next write of the same content.

C_combined of an (object, gripper) pair: the Eq. 1 fit of its raw attempts when it has any, else a directly
registered value (as the paper's Appendix A gives them). Deleting every attempt falls back to the direct value.
"""

from __future__ import annotations

import contextlib
import getpass
import json
import math
import os
import shutil
import sqlite3
import tempfile
import threading
from datetime import datetime, timezone
from pathlib import Path

from . import validation, workspace
from .errors import WorkbenchError
from .methods import TrainingObject, TrainingSet
from .results import FitResult, fit_c_combined

SPLITS = ("training", "validation", "unlabelled")
DB_NAME = "workbench.db"
PAPER_DATASET = "paper-training"

# Ordered migrations: (version, SQL). Never edit a released one; append a new one.
MIGRATIONS: list[tuple[int, str]] = [
    (1, """
    CREATE TABLE datasets (
        id          INTEGER PRIMARY KEY,
        name        TEXT NOT NULL UNIQUE,
        description TEXT NOT NULL DEFAULT '',
        created     TEXT NOT NULL
    );
    CREATE TABLE objects (
        id            INTEGER PRIMARY KEY,
        dataset_id    INTEGER NOT NULL REFERENCES datasets(id) ON DELETE CASCADE,
        name          TEXT NOT NULL,
        category      TEXT NOT NULL DEFAULT '',
        split         TEXT NOT NULL DEFAULT 'training' CHECK (split IN ('training', 'validation', 'unlabelled')),
        geometry_hash TEXT NOT NULL,
        geometry_file TEXT NOT NULL,   -- relative to the store's directory
        notes         TEXT NOT NULL DEFAULT '',
        recipe        TEXT,            -- JSON: the generator and parameters that built it, if generated
        created       TEXT NOT NULL,
        UNIQUE (dataset_id, name)
    );
    CREATE TABLE results (
        object_id     INTEGER NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
        gripper       TEXT NOT NULL,
        c_direct      REAL,            -- a directly registered C_combined
        direct_source TEXT,
        c_fit         REAL,            -- Eq. 1 fit of the attempts
        r2            REAL,
        se            REAL,
        n_attempts    INTEGER NOT NULL DEFAULT 0,
        updated       TEXT NOT NULL,
        PRIMARY KEY (object_id, gripper)
    );
    CREATE TABLE attempts (
        id        INTEGER PRIMARY KEY,
        object_id INTEGER NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
        gripper   TEXT NOT NULL,
        dp_bar    REAL NOT NULL CHECK (dp_bar > 0),
        force_n   REAL NOT NULL CHECK (force_n >= 0),
        timestamp TEXT NOT NULL,
        operator  TEXT NOT NULL DEFAULT ''
    );
    CREATE INDEX attempts_pair ON attempts (object_id, gripper);
    """),
    # 2: `results list --gripper` and every training set filter by gripper; with many objects that is a scan
    (2, """
    CREATE INDEX results_gripper ON results (gripper);
    CREATE INDEX objects_hash ON objects (geometry_hash);
    """),
    # 3: every assessment on record (predict, batch, place, TUI), with what it was judged with, so a part measured
    # later can be scored against what the workbench had said (workbench.history)
    (3, """
    CREATE TABLE assessments (
        id            INTEGER PRIMARY KEY,
        created       TEXT NOT NULL,
        operator      TEXT NOT NULL DEFAULT '',
        source        TEXT NOT NULL,   -- predict | batch | place | report | tui
        file          TEXT NOT NULL,   -- the path as given
        file_name     TEXT NOT NULL,
        geometry_hash TEXT NOT NULL,   -- content hash of the file as read (with its units)
        geometry_file TEXT,            -- the workspace's copy, relative to the store's directory
        units         TEXT,            -- JSON {"unit", "source"}
        pose          TEXT,            -- JSON {"name", "approach", "rotation", "probability"}
        gripper       TEXT NOT NULL,
        calibration   TEXT NOT NULL,   -- fingerprint of the gripper's physical fields, calibration and intervals
        dp_bar        REAL,
        versions      TEXT NOT NULL,   -- JSON {"workbench": ..., "plugins": {...}}
        options       TEXT,            -- JSON: gate, conservative, mass, ...
        summary       TEXT             -- JSON: grid permeability, placement best, warnings
    );
    CREATE TABLE assessment_methods (
        assessment_id INTEGER NOT NULL REFERENCES assessments(id) ON DELETE CASCADE,
        method        TEXT NOT NULL,
        c_combined    REAL,
        c_low         REAL,
        c_high        REAL,
        force_n       REAL,
        graspable     INTEGER,
        decision      TEXT,
        error         TEXT,
        PRIMARY KEY (assessment_id, method)
    );
    CREATE INDEX assessments_hash ON assessments (geometry_hash, gripper);
    CREATE INDEX assessments_created ON assessments (created);
    """),
    # 4: the Δp the gauge read during an attempt (dp_bar is the one set): a reached vacuum far below the set one
    # is a leak, and such attempts calibrate the leak model (workbench/leak.py)
    (4, """
    ALTER TABLE attempts ADD COLUMN dp_reached_bar REAL CHECK (dp_reached_bar IS NULL OR dp_reached_bar >= 0);
    """),
    # 5: the A_tmax each fit was made with, so refitting after a deletion needs no gripper file (NULL: a fit
    # stored before this migration; its gripper is looked up, as it always was)
    (5, """
    ALTER TABLE results ADD COLUMN a_tmax_mm2 REAL;
    """),
]

SCHEMA_VERSION = MIGRATIONS[-1][0]


class DatabaseDamaged(WorkbenchError):
    """The workspace database file cannot be read as a database (corrupt, truncated, not SQLite)."""


def damaged_message(exc: Exception, path=None) -> str:
    """One line for an sqlite3 error: a busy database is not a damaged one."""
    text = str(exc) or type(exc).__name__
    if isinstance(exc, sqlite3.OperationalError) and ("locked" in text or "busy" in text):
        return f"the workspace database is busy ({text}): another workbench holds it; try again"
    where = f" ({path})" if path else ""
    return f"the workspace database is damaged{where}: {text}; run `workbench doctor`"


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def default_operator() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 - no login name (containers): still record something
        return os.environ.get("USER") or "unknown"


def _gripper(g):
    from . import gripper as gripper_mod

    if isinstance(g, gripper_mod.Gripper):
        return g
    return gripper_mod.get(str(g))


def _gripper_name(g) -> str:
    return g if isinstance(g, str) else g.name


class Store:
    """The SQLite store. Use as a context manager, or call `close()`."""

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
            self._migrate()
        except sqlite3.DatabaseError as exc:  # not a database, or a truncated one: one line, never a traceback
            self.close()
            raise DatabaseDamaged(damaged_message(exc, self.path)) from None

    # -- plumbing ------------------------------------------------------------------------------------------
    def __enter__(self) -> "Store":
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
        row = self._q("SELECT MAX(version) AS v FROM schema_version")[0]
        return int(row["v"] or 0)

    def _migrate(self) -> None:
        try:  # the common case, an up-to-date database, needs no write lock
            if self.schema_version() == SCHEMA_VERSION:
                return
        except sqlite3.OperationalError:  # no schema_version table yet
            pass
        with self.transaction() as c:
            c.execute("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER PRIMARY KEY, applied TEXT NOT NULL)")
            current = c.execute("SELECT COALESCE(MAX(version), 0) FROM schema_version").fetchone()[0]
            if current > SCHEMA_VERSION:
                raise WorkbenchError(f"{self.path}: database schema {current} is newer than this workbench "
                                     f"understands ({SCHEMA_VERSION}); upgrade the workbench")
            for version, sql in MIGRATIONS:
                if version > current:
                    for stmt in (s.strip() for s in sql.split(";")):
                        if stmt:
                            c.execute(stmt)
                    c.execute("INSERT INTO schema_version (version, applied) VALUES (?, ?)", (version, _now()))

    # -- datasets ------------------------------------------------------------------------------------------
    def add_dataset(self, name: str, description: str = "") -> dict:
        name = (name or "").strip()
        if not name:
            raise WorkbenchError("a dataset needs a name")
        with self.transaction() as c:
            row = c.execute("SELECT id FROM datasets WHERE name = ?", (name,)).fetchone()
            if row is None:
                c.execute("INSERT INTO datasets (name, description, created) VALUES (?, ?, ?)",
                          (name, description, _now()))
            elif description:
                c.execute("UPDATE datasets SET description = ? WHERE id = ?", (description, row["id"]))
        return self.get_dataset(name)

    def get_dataset(self, name: str) -> dict:
        rows = self._q("SELECT * FROM datasets WHERE name = ?", (name,))
        if not rows:
            known = [d["name"] for d in self.list_datasets()]
            raise WorkbenchError(f"unknown dataset {name!r} (known: {', '.join(known) or 'none'}; the shipped "
                                 f"one is built with `workbench dataset build {PAPER_DATASET}`)")
        return dict(rows[0])

    def list_datasets(self) -> list[dict]:
        rows = self._q("""SELECT d.*, COUNT(o.id) AS n_objects FROM datasets d LEFT JOIN objects o
                          ON o.dataset_id = d.id GROUP BY d.id ORDER BY d.name""")
        return [dict(r) for r in rows]

    def delete_dataset(self, name: str) -> int:
        ds = self.get_dataset(name)
        with self.transaction() as c:
            n = c.execute("SELECT COUNT(*) FROM objects WHERE dataset_id = ?", (ds["id"],)).fetchone()[0]
            c.execute("DELETE FROM datasets WHERE id = ?", (ds["id"],))
        return n

    # -- objects -------------------------------------------------------------------------------------------
    def _store_geometry(self, src: Path, move: bool = False) -> tuple[str, str]:
        """Copy (or move) a geometry file into the workspace under its content hash; (hash, relative path)."""
        from .geometry import file_hash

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

    def add_object(self, dataset: str, name: str, geometry_path: str | Path, category: str = "",
                   split: str = "training", notes: str = "", replace: bool = False, validate: bool = True,
                   recipe: dict | None = None, _move: bool = False) -> dict:
        """Register an object with a copy of its geometry file. An existing object of that name in the dataset
        is an error unless `replace` (which keeps its results) or the geometry is the same file content."""
        name = (name or "").strip()
        if not name:
            raise WorkbenchError("an object needs a name")
        if split not in SPLITS:
            raise WorkbenchError(f"split must be one of {', '.join(SPLITS)}, not {split!r}")
        src = Path(geometry_path)
        if validate:
            from . import geometry

            geometry.load(src)  # GeometryError names the file and the problem
        elif not src.is_file():
            raise WorkbenchError(f"{src}: file does not exist")
        ds = self.get_dataset(dataset)
        recipe_json = json.dumps(recipe, sort_keys=True) if recipe is not None else None
        with self.transaction() as c:
            # inside the transaction: a refused write removes the file it brought, and no other writer can
            # start using a file that a rollback here is about to remove
            h, rel = self._store_geometry(src, move=_move)
            row = c.execute("SELECT id, geometry_hash FROM objects WHERE dataset_id = ? AND name = ?",
                            (ds["id"], name)).fetchone()
            if row is None:
                c.execute("""INSERT INTO objects (dataset_id, name, category, split, geometry_hash, geometry_file,
                             notes, recipe, created) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                          (ds["id"], name, category, split, h, rel, notes, recipe_json, _now()))
            elif row["geometry_hash"] != h and not replace:
                raise WorkbenchError(f"dataset {dataset!r} already has an object {name!r} with another geometry "
                                     "(replace it explicitly, or choose another name)")
            else:
                c.execute("""UPDATE objects SET category = ?, split = ?, geometry_hash = ?, geometry_file = ?,
                             notes = ?, recipe = ? WHERE id = ?""",
                          (category, split, h, rel, notes, recipe_json, row["id"]))
        return self.get_object(name, dataset)

    def _object_rows(self, name: str | None = None, dataset: str | None = None) -> list[sqlite3.Row]:
        sql = """SELECT o.*, d.name AS dataset FROM objects o JOIN datasets d ON d.id = o.dataset_id"""
        cond, args = [], []
        if name is not None:
            cond.append("o.name = ?")
            args.append(name)
        if dataset is not None:
            cond.append("d.name = ?")
            args.append(dataset)
        if cond:
            sql += " WHERE " + " AND ".join(cond)
        return self._q(sql + " ORDER BY d.name, o.id", args)

    def _object_dict(self, row) -> dict:
        d = dict(row)
        d["geometry"] = str(self.root / d["geometry_file"])
        d["recipe"] = json.loads(d["recipe"]) if d.get("recipe") else None
        return d

    def get_object(self, name: str, dataset: str | None = None) -> dict:
        if dataset is not None:
            self.get_dataset(dataset)
        rows = self._object_rows(name, dataset)
        if not rows:
            import difflib

            names = sorted({r["name"] for r in self._object_rows(None, dataset)})
            near = difflib.get_close_matches(name, names, n=3)
            where = f" in dataset {dataset!r}" if dataset else ""
            hint = f" (did you mean {', '.join(repr(n) for n in near)}?)" if near else ""
            raise WorkbenchError(f"unknown object {name!r}{where}{hint}")
        if len(rows) > 1:
            raise WorkbenchError(f"object {name!r} is in several datasets "
                                 f"({', '.join(r['dataset'] for r in rows)}): name the dataset")
        return self._object_dict(rows[0])

    def find_objects(self, name: str, dataset: str | None = None) -> list[dict]:
        """Every object of this name (in `dataset`, if given); empty when there is none."""
        return [self._object_dict(r) for r in self._object_rows(name, dataset)]

    def list_objects(self, dataset: str | None = None) -> list[dict]:
        if dataset is not None:
            self.get_dataset(dataset)
        return [self._object_dict(r) for r in self._object_rows(None, dataset)]

    def geometry_path(self, object_name: str, dataset: str | None = None) -> Path:
        return Path(self.get_object(object_name, dataset)["geometry"])

    def delete_object(self, object_name: str, dataset: str | None = None) -> None:
        obj = self.get_object(object_name, dataset)
        with self.transaction() as c:
            c.execute("DELETE FROM objects WHERE id = ?", (obj["id"],))

    # -- results -------------------------------------------------------------------------------------------
    def _check_attempt(self, label, row, g) -> tuple[float, float]:
        try:
            dp, force = row
        except (TypeError, ValueError):
            raise WorkbenchError(f"row {label}: expected a pressure difference in bar and a force in N, "
                                 f"got {row!r}") from None
        return validation.attempt(dp, force, g, f"row {label}")

    @staticmethod
    def _check_reached(label, value, g) -> float | None:
        """The reached Δp of an attempt: empty, or a number in [0, dp_max_bar] of the gripper."""
        if value in (None, ""):
            return None
        try:
            reached = float(value)
        except (TypeError, ValueError):
            raise WorkbenchError(f"row {label}: reached Δp {value!r} is not a number") from None
        if not math.isfinite(reached) or not 0 <= reached <= g.dp_max_bar:
            raise WorkbenchError(f"row {label}: reached Δp = {reached:g} bar is outside [0, {g.dp_max_bar:g}] bar, "
                                 f"the range of gripper {g.name!r}")
        return reached

    def add_attempts(self, object_name: str, gripper_name, attempts, operator: str | None = None,
                     dataset: str | None = None, row_numbers: list | None = None) -> FitResult:
        """Register raw attempts [(dp_bar, force_n) or (dp_bar, force_n, dp_reached_bar), ...] and refit C_combined. Every row is checked first; a bad
        one raises a WorkbenchError naming its row number (1-based, or `row_numbers[i]`) and nothing is stored."""
        if isinstance(gripper_name, str):
            gripper_name = validation.name(gripper_name, "gripper name")  # "" never means the default gripper
        rows = list(attempts)
        labels = list(row_numbers) if row_numbers is not None else list(range(1, len(rows) + 1))
        entries = [{"object": object_name, "gripper": gripper_name, "dp_bar": r[0] if len(r) > 0 else None,
                    "force_n": r[1] if len(r) > 1 else None, "dp_reached_bar": r[2] if len(r) > 2 else None,
                    "operator": operator, "line": lab, "_raw": r[:2]}
                   for lab, r in zip(labels, rows)]
        if not rows:
            raise WorkbenchError("no attempts given")
        fits = self.add_entries(entries, dataset=dataset)
        return next(iter(fits.values()))

    def add_entries(self, entries: list[dict], dataset: str | None = None, gripper_default="default",
                    operator: str | None = None, skip_stored: bool = False, stats: dict | None = None) -> dict:
        """Register many rows at once, all or nothing: each a dict with `object`, `gripper`, and either
        `dp_bar` + `force_n` (an attempt, optionally with the `dp_reached_bar` its gauge read) or `c_combined` (a
        direct value), optional `dataset`, `operator`,
        `timestamp`, `source` and `line` (its row number for messages). `dataset` (the argument) overrides the
        rows' own. Returns {(object, gripper): FitResult or the direct value}.

        `skip_stored` (file imports): an attempt already stored for its (object, gripper) is skipped, not stored
        twice. Identity: the same Δp and force (exact floats; an export writes them with repr) and, when the
        row gives them, the same timestamp and operator. Matching is one to one, so a file whose rows repeat a
        value stores as many copies as it holds, minus the copies already stored. A direct value equal to the
        stored one (value and source) is skipped too. `stats`, if given, receives `added`, `skipped` (rows) and
        `pairs` (sorted (dataset, object, gripper) of every row)."""
        if isinstance(gripper_default, str):
            gripper_default = validation.name(gripper_default, "gripper name")
        objs: dict = {}
        grips: dict = {}
        attempts: list = []
        directs: list = []
        for i, e in enumerate(entries, start=1):
            label = e.get("line", i)
            oname = e.get("object")
            if not oname:
                raise WorkbenchError(f"row {label}: no object named")
            dsname = dataset or e.get("dataset") or None
            try:
                if (dsname, oname) not in objs:
                    objs[(dsname, oname)] = self.get_object(oname, dsname)
                gname = e.get("gripper") or gripper_default
                gkey = _gripper_name(gname)
                if gkey not in grips:
                    grips[gkey] = _gripper(gname)
            except WorkbenchError as exc:
                raise WorkbenchError(f"row {label}: {exc}") from None
            obj, g = objs[(dsname, oname)], grips[gkey]
            c = e.get("c_combined")
            has_attempt = e.get("dp_bar") not in (None, "") or e.get("force_n") not in (None, "")
            if c not in (None, "") and has_attempt:
                raise WorkbenchError(f"row {label}: give dp_bar and force_n, or c_combined, not both")
            if c not in (None, ""):
                c = validation.c_combined(c, f"row {label}")
                directs.append((obj["id"], g.name, c, validation.text(e.get("source"), "source") or "direct"))
                continue
            raw = e.get("_raw", (e.get("dp_bar"), e.get("force_n")))
            dp, force = self._check_attempt(label, raw, g)
            given_op = validation.text(e.get("operator"), "operator") or None
            reached = self._check_reached(label, e.get("dp_reached_bar"), g)
            attempts.append((obj["id"], g, dp, force, given_op or operator or default_operator(),
                             e.get("timestamp") or None, given_op, reached))
        now = _now()
        out = {}
        names = {o["id"]: (o["dataset"], o["name"]) for o in objs.values()}
        with self.transaction() as c:
            new = self._unstored(c, attempts) if skip_stored else attempts
            c.executemany("""INSERT INTO attempts (object_id, gripper, dp_bar, force_n, timestamp, operator,
                             dp_reached_bar) VALUES (?, ?, ?, ?, ?, ?, ?)""",
                          [(oid, g.name, dp, f, ts or now, op, reached) for oid, g, dp, f, op, ts, _, reached in new])
            n_same = 0
            for oid, gname, cval, source in directs:
                out[(names[oid][1], gname)] = cval
                if skip_stored and tuple(c.execute(
                        "SELECT c_direct, direct_source FROM results WHERE object_id = ? AND gripper = ?",
                        (oid, gname)).fetchone() or ()) == (cval, source):
                    n_same += 1  # the same direct value is already stored: nothing to write
                    continue
                c.execute("""INSERT INTO results (object_id, gripper, c_direct, direct_source, updated)
                             VALUES (?, ?, ?, ?, ?)
                             ON CONFLICT (object_id, gripper) DO UPDATE SET c_direct = excluded.c_direct,
                             direct_source = excluded.direct_source, updated = excluded.updated""",
                          (oid, gname, cval, source, now))
            for oid, g in {(a[0], a[1].name): (a[0], a[1]) for a in attempts}.values():
                out[(names[oid][1], g.name)] = self._refit(c, oid, g.name, g.a_tmax_mm2)
        if stats is not None:
            stats["added"] = len(new) + len(directs) - n_same
            stats["skipped"] = len(attempts) - len(new) + n_same
            stats["pairs"] = sorted({(*names[a[0]], a[1].name) for a in attempts}
                                    | {(*names[d[0]], d[1]) for d in directs})
        return out

    @staticmethod
    def _unstored(c, attempts: list) -> list:
        """The attempts not already stored (see `add_entries`), in their order; inside the caller's transaction.
        Stored attempts are indexed by value (and by value, time and operator), so a file of n rows onto m stored
        ones takes O(n + m), not O(n m)."""
        from collections import defaultdict, deque

        exact: dict = defaultdict(deque)  # (oid, gripper, dp, f, ts, op) -> stored ids, oldest first
        by_value: dict = defaultdict(list)  # (oid, gripper, dp, f) -> [(id, ts, op)], oldest first
        for oid, gname in {(a[0], a[1].name) for a in attempts}:
            for sid, sdp, sf, sts, sop in c.execute(
                    "SELECT id, dp_bar, force_n, timestamp, operator FROM attempts WHERE object_id = ? AND gripper = ?"
                    " ORDER BY id", (oid, gname)).fetchall():
                exact[(oid, gname, sdp, sf, sts, sop)].append(sid)
                by_value[(oid, gname, sdp, sf)].append((sid, sts, sop))
        used: set = set()
        start: dict = defaultdict(int)  # per value: the candidates before it are all used
        keep = [True] * len(attempts)
        # rows that name their timestamp and operator are matched first, so a vaguer row cannot take their match
        order = sorted(range(len(attempts)), key=lambda i: (attempts[i][5] is None) + (attempts[i][6] is None))
        for i in order:
            oid, g, dp, f, _, ts, op = attempts[i][:7]
            match = None
            if ts is not None and op is not None:
                q = exact.get((oid, g.name, dp, f, ts, op))
                while q:
                    sid = q.popleft()
                    if sid not in used:
                        match = sid
                        break
            else:
                key = (oid, g.name, dp, f)
                cands = by_value.get(key, ())
                k = start[key]
                while k < len(cands) and cands[k][0] in used:
                    k += 1
                start[key] = k
                for sid, sts, sop in cands[k:]:
                    if sid not in used and (ts is None or ts == sts) and (op is None or op == sop):
                        match = sid
                        break
            if match is not None:
                used.add(match)
                keep[i] = False
        return [a for a, k in zip(attempts, keep) if k]

    def _refit(self, c, object_id: int, gripper_name: str, a_tmax_mm2) -> FitResult | None:
        """Recompute the fit of a pair from all its attempts (Eq. 1 with `a_tmax_mm2`, a number or a callable
        giving it, asked only when attempts remain), inside the caller's transaction."""
        rows = c.execute("SELECT dp_bar, force_n FROM attempts WHERE object_id = ? AND gripper = ?",
                         (object_id, gripper_name)).fetchall()
        now = _now()
        if not rows:
            c.execute("""UPDATE results SET c_fit = NULL, r2 = NULL, se = NULL, n_attempts = 0, updated = ?
                         WHERE object_id = ? AND gripper = ?""", (now, object_id, gripper_name))
            c.execute("DELETE FROM results WHERE object_id = ? AND gripper = ? AND c_direct IS NULL",
                      (object_id, gripper_name))
            return None
        a_tmax = float(a_tmax_mm2() if callable(a_tmax_mm2) else a_tmax_mm2)
        fit = fit_c_combined([r[0] for r in rows], [r[1] for r in rows], a_tmax)
        validation.fitted_c(fit.c_combined, f"{gripper_name}")
        c.execute("""INSERT INTO results (object_id, gripper, c_fit, r2, se, n_attempts, a_tmax_mm2, updated)
                     VALUES (?, ?, ?, ?, ?, ?, ?, ?)
                     ON CONFLICT (object_id, gripper) DO UPDATE SET c_fit = excluded.c_fit, r2 = excluded.r2,
                     se = excluded.se, n_attempts = excluded.n_attempts, a_tmax_mm2 = excluded.a_tmax_mm2,
                     updated = excluded.updated""",
                  (object_id, gripper_name, fit.c_combined, fit.r2, fit.se, fit.n_attempts, a_tmax, now))
        return fit

    def set_c_combined(self, object_name: str, gripper_name, c: float, source: str = "paper",
                       dataset: str | None = None) -> dict:
        """Register a directly known C_combined (used while the pair has no attempts)."""
        obj = self.get_object(object_name, dataset)
        g = _gripper(validation.name(gripper_name, "gripper name") if isinstance(gripper_name, str) else gripper_name)
        c = validation.c_combined(c)
        with self.transaction() as conn:
            conn.execute("""INSERT INTO results (object_id, gripper, c_direct, direct_source, updated)
                            VALUES (?, ?, ?, ?, ?)
                            ON CONFLICT (object_id, gripper) DO UPDATE SET c_direct = excluded.c_direct,
                            direct_source = excluded.direct_source, updated = excluded.updated""",
                         (obj["id"], g.name, c, source or "direct", _now()))
        return self.results(object=obj["name"], gripper=g.name, dataset=obj["dataset"])[0]

    def results(self, object: str | None = None, gripper=None, dataset: str | None = None) -> list[dict]:
        """One row per (object, gripper) with a C_combined."""
        sql = """SELECT o.name AS object, r.gripper, d.name AS dataset, o.category, o.split, o.geometry_hash,
                        o.geometry_file, o.id AS object_id, d.id AS dataset_id,
                        r.c_direct, r.direct_source, r.c_fit, r.r2, r.se, r.n_attempts, r.updated
                 FROM results r JOIN objects o ON o.id = r.object_id JOIN datasets d ON d.id = o.dataset_id"""
        cond, args = [], []
        for col, val in (("o.name", object), ("r.gripper", None if gripper is None else _gripper_name(gripper)),
                         ("d.name", dataset)):
            if val is not None:
                cond.append(f"{col} = ?")
                args.append(val)
        if cond:
            sql += " WHERE " + " AND ".join(cond)
        out = []
        for r in self._q(sql + " ORDER BY d.name, o.id, r.gripper", args):
            d = dict(r)
            if d["n_attempts"]:
                d["c_combined"], d["source"] = d["c_fit"], "attempts"
            else:
                d["c_combined"], d["source"] = d["c_direct"], d["direct_source"] or "direct"
                d["r2"] = d["se"] = None
            out.append(d)
        return out

    def attempts(self, object_name: str, gripper_name=None, dataset: str | None = None) -> list[dict]:
        obj = self.get_object(object_name, dataset)
        sql = ("SELECT id, gripper, dp_bar, force_n, timestamp, operator, dp_reached_bar FROM attempts "
               "WHERE object_id = ?")
        args: list = [obj["id"]]
        if gripper_name is not None:
            sql += " AND gripper = ?"
            args.append(_gripper_name(gripper_name))
        rows = [dict(r) for r in self._q(sql + " ORDER BY id", args)]
        for r in rows:
            r["object"], r["dataset"] = obj["name"], obj["dataset"]
        return rows

    def all_attempts(self, dataset: str | None = None) -> list[dict]:
        sql = """SELECT a.id, o.name AS object, d.name AS dataset, a.gripper, a.dp_bar, a.force_n, a.timestamp,
                        a.operator, a.dp_reached_bar FROM attempts a JOIN objects o ON o.id = a.object_id
                 JOIN datasets d ON d.id = o.dataset_id"""
        args = []
        if dataset is not None:
            sql += " WHERE d.name = ?"
            args.append(dataset)
        return [dict(r) for r in self._q(sql + " ORDER BY a.id", args)]

    def delete_attempt(self, attempt_id: int) -> None:
        self.delete_attempts([attempt_id])

    def get_attempts(self, attempt_ids) -> list[dict]:
        """The attempts with these ids (with object, dataset, gripper); an unknown id is an error."""
        ids = list(dict.fromkeys(validation.record_id(a) for a in attempt_ids))
        rows = {r["id"]: dict(r) for r in self._q(
            f"""SELECT a.id, a.object_id, o.name AS object, d.name AS dataset, a.gripper, a.dp_bar, a.force_n,
                       a.timestamp, a.operator, a.dp_reached_bar FROM attempts a JOIN objects o ON o.id = a.object_id
                JOIN datasets d ON d.id = o.dataset_id WHERE a.id IN ({','.join('?' * len(ids))})""", ids)}
        missing = [str(a) for a in ids if a not in rows]
        if missing:
            raise WorkbenchError(f"no attempt with id {', '.join(missing)}")
        return [rows[a] for a in ids]

    def delete_attempts(self, attempt_ids, object_id: int | None = None) -> int:
        """Delete attempts by id and refit their pairs, all or nothing: every id must exist (and, with
        `object_id`, belong to that object) before anything is deleted. Returns the number deleted."""
        with self.transaction() as c:
            rows = self.get_attempts(attempt_ids)
            if object_id is not None:
                obj = c.execute("""SELECT o.name, d.name FROM objects o JOIN datasets d ON d.id = o.dataset_id
                                   WHERE o.id = ?""", (object_id,)).fetchone()
                for r in rows:
                    if r["object_id"] != object_id:
                        raise WorkbenchError(f"attempt {r['id']} belongs to {r['dataset']}/{r['object']}, not "
                                             f"{obj[1]}/{obj[0]}: nothing deleted")
            c.executemany("DELETE FROM attempts WHERE id = ?", [(r["id"],) for r in rows])
            for oid, gname in {(r["object_id"], r["gripper"]) for r in rows}:
                # the rest is refitted with the A_tmax of the stored fit: the gripper file may be gone or edited
                stored = c.execute("SELECT a_tmax_mm2 FROM results WHERE object_id = ? AND gripper = ?",
                                   (oid, gname)).fetchone()
                a_tmax = stored[0] if stored and stored[0] is not None else (lambda g=gname: _gripper(g).a_tmax_mm2)
                self._refit(c, oid, gname, a_tmax)
        return len(rows)

    def delete_results(self, object_name: str, gripper_name, dataset: str | None = None) -> int:
        """Delete every attempt and the C_combined of a pair; returns the number of attempts deleted."""
        obj = self.get_object(object_name, dataset)
        gname = _gripper_name(gripper_name)
        with self.transaction() as c:
            n = c.execute("DELETE FROM attempts WHERE object_id = ? AND gripper = ?", (obj["id"], gname)).rowcount
            k = c.execute("DELETE FROM results WHERE object_id = ? AND gripper = ?", (obj["id"], gname)).rowcount
        if not n and not k:
            raise WorkbenchError(f"object {obj['name']!r} has no results for gripper {gname!r}")
        return n

    # -- training sets -------------------------------------------------------------------------------------
    def training_objects(self, gripper, dataset: str | None = None, split: str = "training") -> TrainingSet:
        """The objects of `split` with a C_combined for the gripper, one per geometry: objects with the same
        geometry hash (an exported dataset imported again, a part registered twice) are one object, the first
        registered (oldest dataset, then oldest object) with a C_combined; the copies are dropped, not averaged,
        so a round trip never weighs a geometry twice."""
        from . import geometry

        gname = _gripper_name(gripper)
        rows = [r for r in self.results(gripper=gname, dataset=dataset)
                if r["split"] == split and r["c_combined"] is not None]
        rows.sort(key=lambda r: (r["dataset_id"], r["object_id"]))
        items, seen = [], set()
        for r in rows:
            if r["geometry_hash"] in seen:
                continue
            seen.add(r["geometry_hash"])
            path = self.root / r["geometry_file"]
            items.append(TrainingObject(r["object"], r["category"], float(r["c_combined"]), r["geometry_hash"],
                                        (lambda p=path: geometry.load(p)), split))
        return TrainingSet(items, dataset or "all")

    def same_geometry(self, geometry_hash: str) -> list[dict]:
        """Objects (dataset, name, id) whose geometry has this content hash, oldest first."""
        return [dict(r) for r in self._q("""SELECT o.id, o.name, d.name AS dataset FROM objects o
                                           JOIN datasets d ON d.id = o.dataset_id WHERE o.geometry_hash = ?
                                           ORDER BY d.id, o.id""", (geometry_hash,))]


    # -- assessments (workbench.history) --------------------------------------------------------------------
    def add_assessment(self, row: dict, methods: list[dict], geometry_path: str | Path | None = None) -> int:
        """Store one assessment and its methods' answers in one transaction; the part's file is kept under its
        content hash (as objects' are), so the assessment can be reopened after the original has moved."""
        cols = ("created", "operator", "source", "file", "file_name", "geometry_hash", "units", "pose", "gripper",
                "calibration", "dp_bar", "versions", "options", "summary")
        with self.transaction() as c:
            rel = None
            if geometry_path is not None and Path(geometry_path).is_file():
                _, rel = self._store_geometry(Path(geometry_path))
            vals = [row.get(k) for k in cols]
            vals[0] = vals[0] or _now()
            vals[1] = vals[1] or default_operator()
            cur = c.execute(f"INSERT INTO assessments ({', '.join(cols)}, geometry_file) "
                            f"VALUES ({', '.join('?' * len(cols))}, ?)", (*vals, rel))
            aid = int(cur.lastrowid)
            c.executemany("""INSERT INTO assessment_methods (assessment_id, method, c_combined, c_low, c_high, force_n,
                             graspable, decision, error) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                          [(aid, m["method"], m.get("c_combined"), m.get("c_low"), m.get("c_high"), m.get("force_n"),
                            None if m.get("graspable") is None else int(bool(m["graspable"])), m.get("decision"),
                            m.get("error")) for m in methods])
        return aid

    def assessments(self, part: str | None = None, since: str | None = None, geometry_hash: str | None = None,
                    gripper: str | None = None, ids=None) -> list[dict]:
        """Assessments, oldest first, each with `methods` (a list of dicts); `part` matches the file name, the
        path as given or the start of the content hash; `since` is an ISO date or time (UTC)."""
        sql, cond, args = "SELECT * FROM assessments", [], []
        if part:
            cond.append("(file_name = ? OR file = ? OR geometry_hash LIKE ?)")
            args += [part, part, part.lower() + "%"]
        if since:
            cond.append("created >= ?")
            args.append(since)
        if geometry_hash:
            cond.append("geometry_hash = ?")
            args.append(geometry_hash)
        if gripper:
            cond.append("gripper = ?")
            args.append(gripper)
        if ids is not None:
            ids = [int(i) for i in ids]
            cond.append(f"id IN ({','.join('?' * len(ids))})" if ids else "0")
            args += ids
        if cond:
            sql += " WHERE " + " AND ".join(cond)
        rows = [dict(r) for r in self._q(sql + " ORDER BY created, id", args)]
        if not rows:
            return []
        by_id = {r["id"]: r for r in rows}
        for r in rows:
            r["methods"] = []
            for k in ("units", "pose", "versions", "options", "summary"):
                r[k] = json.loads(r[k]) if r[k] else None
        for i in range(0, len(rows), 500):  # SQLite's bound-parameter limit
            chunk = [r["id"] for r in rows[i:i + 500]]
            for m in self._q(f"""SELECT * FROM assessment_methods WHERE assessment_id IN ({','.join('?' * len(chunk))})
                                 ORDER BY rowid""", chunk):
                m = dict(m)
                m["graspable"] = None if m["graspable"] is None else bool(m["graspable"])
                by_id[m.pop("assessment_id")]["methods"].append(m)
        return rows

    def get_assessment(self, assessment_id: int) -> dict:
        rows = self.assessments(ids=[assessment_id])
        if not rows:
            raise WorkbenchError(f"no assessment with id {assessment_id}")
        return rows[0]

    def measured(self, gripper: str | None = None) -> list[dict]:
        """C_combined of every measured (geometry, gripper), for scoring assessments of the same content hash:
        geometry_hash, gripper, object, dataset, c_combined, source, updated."""
        out = []
        for r in self.results(gripper=gripper):
            if r["c_combined"] is not None:
                out.append({k: r[k] for k in ("geometry_hash", "gripper", "object", "dataset", "c_combined", "source",
                                              "updated", "n_attempts")})
        return out


def open_store(path: str | Path | None = None) -> Store:
    return Store(path)
