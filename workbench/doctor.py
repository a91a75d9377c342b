"""`workbench doctor` and `workbench backup`: check a workspace and repair what is safe; copy it consistently."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

from . import workspace
from .errors import WorkbenchError
from .store import DB_NAME, DatabaseDamaged, damaged_message
from .store.database import backup_file, geometry_files, inspect_file


def check(repair: bool = False, progress=None) -> dict:
    """Database integrity and foreign keys, missing or corrupt geometry files (rebuilt from their recipe when the
    object was generated), unreadable or orphaned cache files and left-over temporary files."""
    home = workspace.home()
    # repairable: how many of the problems --repair would try to fix (for the hint after a plain check)
    report = {"workspace": str(home), "problems": [], "repaired": [], "repairable": 0, "ok": True}

    def problem(msg, fixed=None, repairable=True):
        report["problems"].append(msg)
        report["repairable"] += bool(repairable)
        if fixed:
            report["repaired"].append(fixed)

    try:
        _check_store(repair, progress, problem, report)
    except (sqlite3.DatabaseError, DatabaseDamaged) as exc:  # doctor reports the damage it exists for
        text = str(exc) if isinstance(exc, DatabaseDamaged) else damaged_message(exc, home / DB_NAME)
        problem(f"{text.replace('; run `workbench doctor`', '')}: restore it from a backup with `workbench doctor "
                "--restore BACKUP_DIR` (a folder `workbench backup` wrote; the damaged file is kept beside it)",
                repairable=False)
    _check_files(home, repair, problem)
    report["ok"] = not report["problems"] or len(report["repaired"]) == len(report["problems"])
    return report


def _check_store(repair, progress, problem, report) -> None:
    from .geometry import file_hash
    from .store import Store

    with Store() as st:
        integrity = st.integrity_check()
        if integrity != "ok":
            problem(f"the workspace database is damaged (integrity check: {integrity}): restore it from a backup "
                    "with `workbench doctor --restore BACKUP_DIR`", repairable=False)
        for table, rowid, parent in st.foreign_key_problems():
            problem(f"foreign key: row {rowid} of table {table} refers to a missing {parent}", repairable=False)
        objects = st.list_objects()
        for i, obj in enumerate(objects):
            if progress:
                progress(i + 1, len(objects), obj.name)
            path = Path(obj.geometry)
            bad = None
            if not path.exists():
                bad = "missing"
            elif file_hash(path) != obj.geometry_hash:
                bad = "corrupt (content does not match its hash)"
            if bad is None:
                continue
            fixed = None
            if repair and obj.recipe:
                fixed = _rebuild(obj, path)
            how = "" if obj.recipe else (" (imported, not generated, so --repair cannot rebuild it: restore "
                                                "the file or import its dataset again)")
            problem(f"object {obj.dataset}/{obj.name}: geometry file {bad}: {path}{how}", fixed,
                    repairable=bool(obj.recipe))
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
        _unreferenced(st, repair, problem)
        if repair:
            st.checkpoint()


def _unreferenced(st, repair: bool, problem) -> None:
    """Geometry files no object refers to (a killed import's copies). Inside a write transaction, so no other
    writer is between writing a file and the row that refers to it while the files are listed or removed."""
    gdir = st.root / "geometry"
    if not gdir.is_dir():
        return
    with st.transaction() as c:
        referenced = set(geometry_files(c))
        stray = [p for p in gdir.rglob("*") if p.is_file() and not p.name.startswith(".tmp-")
                 and p.relative_to(st.root).as_posix() not in referenced]
        if not stray:
            return
        size_mb = sum(p.stat().st_size for p in stray) / 1e6
        fixed = None
        if repair:
            for p in stray:
                p.unlink(missing_ok=True)
            fixed = f"removed {len(stray)} unreferenced geometry file(s) ({size_mb:.1f} MB)"
        problem(f"{len(stray)} geometry file(s) ({size_mb:.1f} MB) in {gdir} belong to no object or assessment (left "
                f"by a stopped import or a deleted dataset), e.g. {stray[0].name}", fixed)


def _check_files(home: Path, repair: bool, problem) -> None:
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
    from . import datasets

    with datasets.build_lock(wait=False) as free:
        # a build's temporary meshes: left-overs only while no build is running
        for p in sorted((home / "tmp").glob("*.stl")) if free and (home / "tmp").is_dir() else []:
            problem(f"left-over temporary file {p}", _unlink(p) if repair else None)


def _unlink(p: Path) -> str:
    p.unlink(missing_ok=True)
    return f"removed {p}"


def _rebuild(obj, path: Path) -> str | None:
    """Regenerate a generated object's geometry from its recipe; only if the result has the recorded hash."""
    from .geometry import file_hash
    from .plugins import get_manager

    recipe = obj.recipe
    gen = get_manager().shapes().get(recipe.get("generator") or recipe.get("shape", ""))
    if gen is None:
        return None
    mesh = gen(**recipe.get("params", {}))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".rebuild")
    mesh.export(tmp, file_type=path.suffix.lstrip(".") or "stl")
    if file_hash(tmp) != obj.geometry_hash:
        tmp.unlink()
        return None
    tmp.replace(path)
    return f"rebuilt {path} from its recipe"


def restore(backup_dir: str | Path) -> dict:
    """Put a backup's database (and the geometry and gripper files the workspace lacks) in place of a damaged
    one. The backup's database must pass its integrity check; the workspace's own database is kept beside it as
    workbench.db.damaged-TIME, never deleted."""
    import time

    home = workspace.home()
    src = Path(backup_dir)
    db = src / DB_NAME
    if not (src / "backup.json").is_file() or not db.is_file():
        raise WorkbenchError(f"{src}: not a folder written by `workbench backup` (no backup.json and {DB_NAME})")
    try:
        ok, n_objects, files = inspect_file(db)
    except sqlite3.DatabaseError as exc:
        raise WorkbenchError(f"{db}: the backup's database is damaged too: {exc}") from None
    if ok != "ok":
        raise WorkbenchError(f"{db}: the backup's database fails its integrity check: {ok}")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    kept = None
    for suffix in ("", "-wal", "-shm"):
        cur = home / f"{DB_NAME}{suffix}"
        if cur.exists():
            dest = home / f"{DB_NAME}{suffix}.damaged-{stamp}"
            cur.replace(dest)
            kept = kept or dest
    tmp = home / f".{DB_NAME}.restore.tmp"
    shutil.copyfile(db, tmp)
    tmp.replace(home / DB_NAME)
    copied = _copy_missing(files, src, home)
    for g in (src / "grippers").glob("*.toml") if (src / "grippers").is_dir() else []:
        if not (home / "grippers" / g.name).exists():
            (home / "grippers").mkdir(exist_ok=True)
            shutil.copy2(g, home / "grippers" / g.name)
    return {"restored_from": str(src), "objects": n_objects, "geometry_files": copied,
            "damaged_kept_as": str(kept) if kept else None}


def _copy_missing(files, src: Path, dst: Path) -> int:
    """Copy the geometry files (paths relative to the workspace) that `dst` lacks; returns how many."""
    copied = 0
    for rel in files:
        s, d = src / rel, dst / rel
        if s.is_file() and not d.exists():
            d.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(s, d)
            copied += 1
    return copied


def backup(out: str | Path) -> dict:
    """A consistent copy of the workspace while others write: SQLite's online backup of the database (a
    snapshot at one transaction boundary), then the geometry files it refers to and the gripper files."""
    home = workspace.home()
    out = Path(out)
    if out.resolve().is_relative_to(home.resolve()):  # a copy inside the workspace would copy itself next time
        raise WorkbenchError(f"{out}: is inside the workspace {home}; back it up to somewhere else")
    if out.exists() and any(out.iterdir()):
        raise WorkbenchError(f"{out}: exists and is not empty")
    out.mkdir(parents=True, exist_ok=True)
    # the copies of assessed parts too, so a restored history still reopens them
    n_objects, n_attempts, files = backup_file(home / DB_NAME, out / DB_NAME)
    copied = _copy_missing(files, home, out)
    if (home / "grippers").exists():
        shutil.copytree(home / "grippers", out / "grippers", dirs_exist_ok=True)
    manifest = {"source": str(home), "objects": n_objects, "geometry_files": copied, "attempts": n_attempts}
    (out / "backup.json").write_text(json.dumps(manifest, indent=2))
    return {"out": str(out), **manifest}
