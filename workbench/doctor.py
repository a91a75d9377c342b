"""`workbench doctor` and `workbench backup`: check a workspace and repair what is safe; copy it consistently."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

from . import workspace
from .errors import WorkbenchError


def check(repair: bool = False, progress=None) -> dict:
    """Database integrity and foreign keys, missing or corrupt geometry files (rebuilt from their recipe when the
    object was generated), unreadable or orphaned cache files and left-over temporary files."""
    from .geometry import file_hash
    from .store import Store

    home = workspace.home()
    # repairable: how many of the problems --repair would try to fix (for the hint after a plain check)
    report = {"workspace": str(home), "problems": [], "repaired": [], "repairable": 0, "ok": True}

    def problem(msg, fixed=None, repairable=True):
        report["problems"].append(msg)
        report["repairable"] += bool(repairable)
        if fixed:
            report["repaired"].append(fixed)

    with Store() as st:
        integrity = st.conn.execute("PRAGMA integrity_check").fetchone()[0]
        if integrity != "ok":
            problem(f"database integrity: {integrity}", repairable=False)
        for row in st.conn.execute("PRAGMA foreign_key_check").fetchall():
            problem(f"foreign key: row {row[1]} of table {row[0]} refers to a missing {row[2]}", repairable=False)
        objects = st.list_objects()
        for i, obj in enumerate(objects):
            if progress:
                progress(i + 1, len(objects), obj["name"])
            path = Path(obj["geometry"])
            bad = None
            if not path.exists():
                bad = "missing"
            elif file_hash(path) != obj["geometry_hash"]:
                bad = "corrupt (content does not match its hash)"
            if bad is None:
                continue
            fixed = None
            if repair and obj.get("recipe"):
                fixed = _rebuild(obj, path)
            how = "" if obj.get("recipe") else (" (imported, not generated, so --repair cannot rebuild it: restore "
                                                "the file or import its dataset again)")
            problem(f"object {obj['dataset']}/{obj['name']}: geometry file {bad}: {path}{how}", fixed,
                    repairable=bool(obj.get("recipe")))
        from . import datasets

        for state in datasets.partial_builds(st):
            fixed = None
            if repair:
                try:
                    datasets.build_dataset(state["dataset"], st)
                    fixed = f"finished building dataset {state['dataset']!r} ({state['expected']} objects)"
                except WorkbenchError as exc:
                    report["problems"].append(f"dataset {state['dataset']!r}: cannot finish the build: {exc}")
            problem(f"dataset {state['dataset']!r} is only partly built ({state['present']} of {state['expected']} "
                    "objects, a build was stopped part-way): --repair finishes it", fixed)
        if repair:
            st.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    cache_dir = home / "cache"
    for p in cache_dir.rglob("*") if cache_dir.exists() else []:
        if p.is_file() and p.suffix == ".tmp":
            problem(f"left-over temporary file {p}", _unlink(p) if repair else None)
        elif p.is_file() and p.suffix == ".npz":
            try:
                import numpy as np

                with np.load(p, allow_pickle=False) as z:
                    z.files  # noqa: B018 - opening reads the directory
            except Exception:  # noqa: BLE001 - any unreadable cache file is stale
                problem(f"unreadable cache file {p}", _unlink(p) if repair else None)
    for p in (home / "geometry").rglob(".tmp-*") if (home / "geometry").exists() else []:
        problem(f"left-over temporary file {p}", _unlink(p) if repair else None)
    report["ok"] = not report["problems"] or len(report["repaired"]) == len(report["problems"])
    return report


def _unlink(p: Path) -> str:
    p.unlink(missing_ok=True)
    return f"removed {p}"


def _rebuild(obj: dict, path: Path) -> str | None:
    """Regenerate a generated object's geometry from its recipe; only if the result has the recorded hash."""
    from .geometry import file_hash
    from .plugins import get_manager

    recipe = obj["recipe"]
    gen = get_manager().shapes().get(recipe.get("generator") or recipe.get("shape", ""))
    if gen is None:
        return None
    mesh = gen(**recipe.get("params", {}))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".rebuild")
    mesh.export(tmp, file_type=path.suffix.lstrip(".") or "stl")
    if file_hash(tmp) != obj["geometry_hash"]:
        tmp.unlink()
        return None
    tmp.replace(path)
    return f"rebuilt {path} from its recipe"


def backup(out: str | Path) -> dict:
    """A consistent copy of the workspace while others write: SQLite's online backup of the database (a
    snapshot at one transaction boundary), then the geometry files it refers to and the gripper files."""
    from .store import DB_NAME

    home = workspace.home()
    out = Path(out)
    if out.resolve().is_relative_to(home.resolve()):  # a copy inside the workspace would copy itself next time
        raise WorkbenchError(f"{out}: is inside the workspace {home}; back it up to somewhere else")
    if out.exists() and any(out.iterdir()):
        raise WorkbenchError(f"{out}: exists and is not empty")
    out.mkdir(parents=True, exist_ok=True)
    src = sqlite3.connect(home / DB_NAME, timeout=30)
    dst = sqlite3.connect(out / DB_NAME)
    try:
        src.backup(dst)
    finally:
        src.close()
    files = [r[0] for r in dst.execute("SELECT geometry_file FROM objects").fetchall()]
    n_objects = len(files)
    if dst.execute("SELECT 1 FROM sqlite_master WHERE name = 'assessments'").fetchone():
        # the copies of assessed parts, so a restored history still reopens them
        files += [r[0] for r in dst.execute("SELECT DISTINCT geometry_file FROM assessments "
                                            "WHERE geometry_file IS NOT NULL").fetchall()]
    n_attempts = dst.execute("SELECT COUNT(*) FROM attempts").fetchone()[0]
    dst.close()
    copied = 0
    for rel in files:
        s, d = home / rel, out / rel
        if s.exists() and not d.exists():
            d.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(s, d)
            copied += 1
    if (home / "grippers").exists():
        shutil.copytree(home / "grippers", out / "grippers", dirs_exist_ok=True)
    manifest = {"source": str(home), "objects": n_objects, "geometry_files": copied, "attempts": n_attempts}
    (out / "backup.json").write_text(json.dumps(manifest, indent=2))
    return {"out": str(out), **manifest}
