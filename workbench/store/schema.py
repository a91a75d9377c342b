"""The database's schema: ordered migrations, and `migrate` bringing a database of any released version up to
date in one transaction. A database made by a newer workbench is refused, never downgraded."""

from __future__ import annotations

import sqlite3

from ..errors import WorkbenchError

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


def current_version(conn) -> int:
    """The schema version of a database (0 for an empty one); sqlite3.OperationalError without the table."""
    row = conn.execute("SELECT MAX(version) FROM schema_version").fetchone()
    return int(row[0] or 0)


def migrate(conn, path, transaction, now) -> None:
    """Apply every migration newer than the database's version, in order, inside `transaction()` (all of them
    or none); `now()` stamps each. The common case, an up-to-date database, takes no write lock."""
    try:
        if current_version(conn) == SCHEMA_VERSION:
            return
    except sqlite3.OperationalError:  # no schema_version table yet
        pass
    with transaction() as c:
        c.execute("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER PRIMARY KEY, applied TEXT NOT NULL)")
        current = current_version(c)
        if current > SCHEMA_VERSION:
            raise WorkbenchError(f"{path}: database schema {current} is newer than this workbench "
                                 f"understands ({SCHEMA_VERSION}); upgrade the workbench")
        for version, sql in MIGRATIONS:
            if version > current:
                for stmt in (s.strip() for s in sql.split(";")):
                    if stmt:
                        c.execute(stmt)
                c.execute("INSERT INTO schema_version (version, applied) VALUES (?, ?)", (version, now()))
