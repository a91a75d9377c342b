"""Dataset manifests and the work behind `workbench dataset build|import|export`.

A manifest (TOML) names a dataset and lists its objects, each built by a registered shape generator
(`workbench_register_shapes`) from fixed parameters, with an optional measured C_combined for the manifest's
gripper. Shipped manifests live in the package (`workbench/manifests/`, package data: a wheel has them); a manifest of the same name in the
workspace's `datasets/` folder overrides it, and a path to a .toml file works too.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import tempfile
import time
import tomllib
from pathlib import Path

from . import workspace
from .errors import GeometryError, WorkbenchError
from .methods import TrainingSet
from .results import CSV_COLUMNS, write_csv
from .store import PAPER_DATASET, SPLITS, Store

SHIPPED_DIR = Path(__file__).resolve().parent / "manifests"
OBJECTS_CSV = "objects.csv"
RESULTS_CSV = "results.csv"
DATASET_JSON = "dataset.json"
BUILD_LOCK = "build.lock"


def manifest_dirs() -> list[Path]:
    return [workspace.home() / "datasets", SHIPPED_DIR]


def available_manifests() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for d in reversed(manifest_dirs()):
        if d.is_dir():
            for p in sorted(d.glob("*.toml")):
                found[p.stem] = p
    return found


def manifest_path(name: str) -> Path:
    p = Path(name)
    if p.suffix == ".toml" and p.is_file():
        return p
    for d in manifest_dirs():
        cand = d / f"{name}.toml"
        if cand.is_file():
            return cand
    raise WorkbenchError(f"no manifest for dataset {name!r} (shipped: {', '.join(available_manifests()) or 'none'})")


def load_manifest(name: str) -> dict:
    """The manifest as a dict: name, description, gripper, split, objects (each with name, category, split, shape,
    params with the manifest's defaults filled in, c_combined or None, assumptions)."""
    path = manifest_path(name)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise WorkbenchError(f"{path}: cannot read manifest: {exc}") from None
    except RecursionError:
        raise WorkbenchError(f"{path}: cannot read manifest: nested too deeply") from None
    where = str(path)
    for key in ("name", "objects"):
        if key not in data:
            raise WorkbenchError(f"{where}: manifest has no {key!r}")
    defaults = data.get("defaults", {})
    split_default = data.get("split", "training")
    objects, seen = [], set()
    for i, o in enumerate(data["objects"], start=1):
        if "name" not in o or "shape" not in o:
            raise WorkbenchError(f"{where}: object {i} needs a name and a shape")
        if o["name"] in seen:
            raise WorkbenchError(f"{where}: object {o['name']!r} is listed twice")
        seen.add(o["name"])
        split = o.get("split", split_default)
        if split not in SPLITS:
            raise WorkbenchError(f"{where}: object {o['name']!r}: split {split!r} is not one of {', '.join(SPLITS)}")
        c = o.get("c_combined")
        if c is not None and not (isinstance(c, (int, float)) and 0 <= c <= 1):
            raise WorkbenchError(f"{where}: object {o['name']!r}: c_combined must be a number in [0, 1]")
        objects.append({"name": o["name"], "category": o.get("category", ""), "split": split, "shape": o["shape"],
                        "params": {**defaults, **o.get("params", {})}, "c_combined": c,
                        "assumptions": o.get("assumptions", "")})
    return {"name": data["name"], "description": data.get("description", ""), "source": data.get("source", ""),
            "gripper": data.get("gripper", "default"), "split": split_default, "objects": objects,
            "path": str(path)}


def generate(shape: str, params: dict):
    """A mesh from a registered shape generator."""
    from .plugins import get_manager

    shapes = get_manager().shapes()
    if shape not in shapes:
        raise WorkbenchError(f"unknown shape generator {shape!r} (registered: {', '.join(sorted(shapes)) or 'none'})")
    try:
        return shapes[shape](**params)
    except (TypeError, ValueError) as exc:
        raise WorkbenchError(f"shape {shape!r} with {params}: {exc}") from None


@contextlib.contextmanager
def build_lock(wait: bool = True):
    """The workspace's build lock (an fcntl lock on a file): one dataset build at a time, across processes and
    threads, so concurrent first uses wait for one build instead of each fitting on what another wrote so far.
    Yields True when held; with `wait=False`, yields False at once if a build holds it."""
    import fcntl

    path = workspace.home() / BUILD_LOCK
    with open(path, "a+b") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def build_dataset(name: str, store: Store | None = None, progress=None) -> dict:
    """Materialise a manifest's geometries in the workspace and register its objects and their C_combined for
    the manifest's gripper. Idempotent and resumable: an object whose recipe (shape + parameters) is unchanged is
    not rebuilt, so a build killed part-way is finished by the next one. Each object (geometry and C_combined)
    is one transaction, and the whole build holds the build lock."""
    if store is None:
        with Store() as st:
            return build_dataset(name, st, progress)
    with build_lock():
        return _build(name, store, progress)


def _build(name: str, store: Store, progress=None) -> dict:
    t0 = time.perf_counter()
    man = load_manifest(name)
    store.add_dataset(man["name"], man["description"])
    existing = {o.name: o for o in store.list_objects(man["name"])}
    tmpdir = workspace.subdir("tmp")
    built = skipped = 0
    n = len(man["objects"])
    for i, o in enumerate(man["objects"]):
        if progress:
            progress(i, n, o["name"])
        recipe = {"shape": o["shape"], "params": o["params"]}
        old = existing.get(o["name"])
        notes = o["assumptions"]
        # an object and its C_combined are written together: a kill between them cannot leave an unlabelled one
        with store.transaction():
            if (old is not None and old.recipe == json.loads(json.dumps(recipe))
                    and Path(old.geometry).is_file() and old.category == o["category"]
                    and old.split == o["split"] and old.notes == notes):
                skipped += 1
            else:
                mesh = generate(o["shape"], o["params"])
                fd, tmp = tempfile.mkstemp(dir=tmpdir, suffix=".stl")
                try:
                    with os.fdopen(fd, "wb") as fh:
                        fh.write(mesh.export(file_type="stl"))
                    store.add_object(man["name"], o["name"], tmp, category=o["category"], split=o["split"],
                                     notes=notes, replace=True, validate=False, recipe=recipe, _move=True)
                finally:
                    Path(tmp).unlink(missing_ok=True)
                built += 1
            if o["c_combined"] is not None:
                cur = store.results(object=o["name"], gripper=man["gripper"], dataset=man["name"])
                if not cur or cur[0].c_direct != o["c_combined"] or cur[0].direct_source != "paper":
                    store.set_c_combined(o["name"], man["gripper"], o["c_combined"], source="paper",
                                         dataset=man["name"])
    if progress:
        progress(n, n, "done")
    return {"dataset": man["name"], "objects": n, "built": built, "unchanged": skipped,
            "gripper": man["gripper"], "seconds": time.perf_counter() - t0}


def build_state(store: Store, name: str) -> dict | None:
    """How complete a stored dataset built from a manifest is: {dataset, expected, present, missing (names of
    objects, or of labels, the manifest has and the store lacks), complete}. None for a dataset that is not a
    manifest's build (no manifest of that name, or an imported dataset: objects without a recipe)."""
    if name not in available_manifests():
        return None
    objs = store.list_objects(name)
    if objs and not any(o.recipe for o in objs):
        return None  # a folder imported under a manifest's name: not a build
    try:
        man = load_manifest(name)
    except WorkbenchError:
        return None
    have = {o.name for o in objs}
    labelled = {r.object for r in store.results(gripper=man["gripper"], dataset=name) if r.c_combined is not None}
    missing = [o["name"] for o in man["objects"]
               if o["name"] not in have or (o["c_combined"] is not None and o["name"] not in labelled)]
    expected = len(man["objects"])
    return {"dataset": name, "expected": expected, "present": expected - len(missing), "missing": missing,
            "complete": not missing}


def partial_builds(store: Store) -> list[dict]:
    """The build states of the stored datasets that a killed or failed build left incomplete."""
    out = []
    for d in store.list_datasets():
        state = build_state(store, d.name)
        if state is not None and not state["complete"]:
            out.append(state)
    return out


def partial_message(state: dict) -> str:
    return (f"dataset {state['dataset']!r} is only partly built ({state['present']} of {state['expected']} "
            f"objects): run `workbench dataset build {state['dataset']}` or `workbench doctor --repair`")


def _default_progress():
    """A bar only on a real terminal: inside the TUI, stderr is Textual's capture (which claims a tty)."""
    import sys

    from .progress import rich_progress

    real_tty = sys.stderr is sys.__stderr__ and bool(sys.stderr) and sys.stderr.isatty()
    return rich_progress(f"building the shipped {PAPER_DATASET} dataset (first use)", enabled=real_tty)


def ensure_training_data(progress=None) -> dict | None:
    """The first-use build, for the CLI and the TUI alike: a workspace without any dataset gets the shipped
    paper-training dataset, and a paper-training build left partial (a killed first use) is finished. Under the
    build lock, so concurrent first uses wait for one build. Returns the build's summary, or None when there was
    nothing to do. `progress(done, total, text)`; without one, a bar on a real terminal."""
    with Store() as st:
        if not _first_use_needed(st):
            return None
        with build_lock():
            if not _first_use_needed(st):  # another process built it while this one waited
                return None
            if progress is not None:
                return _build(PAPER_DATASET, st, progress)
            with _default_progress() as bar:
                return _build(PAPER_DATASET, st, bar)


def first_use_needed() -> bool:
    """Whether the next training set asked for would first build (or finish) the shipped dataset."""
    with Store() as st:
        return _first_use_needed(st)


def _first_use_needed(st: Store) -> bool:
    if not st.list_datasets():
        return True
    if PAPER_DATASET not in {d.name for d in st.list_datasets()}:
        return False
    state = build_state(st, PAPER_DATASET)
    return state is not None and not state["complete"]


def training_set(gripper, dataset: str | None = None, progress=None, build: bool = True) -> TrainingSet:
    """Objects of split 'training' with a C_combined for the gripper, never from a partly built dataset: the
    first use builds (or finishes) paper-training; any other partial build is refused with what to run.
    `build=False`: a first use is refused too (work done ahead of need must not start a build unseen)."""
    if build:
        ensure_training_data(progress)
    with Store() as st:
        if not build and _first_use_needed(st):
            raise WorkbenchError("the training dataset is not built yet")
        bad = [s for s in partial_builds(st) if dataset is None or s["dataset"] == dataset]
        if bad:
            with build_lock():  # a build under way elsewhere: wait for it, then look again
                bad = [s for s in partial_builds(st) if dataset is None or s["dataset"] == dataset]
        if bad:
            raise WorkbenchError(partial_message(bad[0]))
        return st.training_objects(gripper, dataset)


MAX_STEM = 80  # file names stay well under every file system's 255 bytes, whatever the object's name


def _safe_file_name(name: str) -> str:
    s = re.sub(r"[^\w.+-]+", "_", name, flags=re.UNICODE).strip("._")
    if len(s.encode("utf-8")) > MAX_STEM:  # a long name keeps its start and a hash of the whole, so it stays unique
        import hashlib

        digest = hashlib.sha256(name.encode("utf-8")).hexdigest()[:10]
        s = s.encode("utf-8")[:MAX_STEM].decode("utf-8", "ignore").rstrip("._") + "-" + digest
    return s or "object"


def import_dir(directory, name: str | None = None, results_csv=None, store: Store | None = None,
               split: str | None = None, gripper: str = "default", progress=None) -> dict:
    """Import a folder of meshes and point clouds as a dataset: one object per readable file, named after the
    file without its extension (or as `objects.csv` in the folder says: columns file, name, category, split,
    notes). Unreadable files are reported and skipped. An optional results CSV (see workbench.results) adds
    attempts and direct C_combined values, all or nothing. Objects without a split get 'training' when they have
    a result, else 'unlabelled'."""
    if store is None:
        with Store() as st:
            return import_dir(directory, name, results_csv, st, split, gripper, progress)
    from . import geometry
    from .plugins import get_manager
    from .results import read_results_csv

    d = Path(directory)
    if not d.is_dir():
        raise WorkbenchError(f"{d}: not a directory")
    for meta_file in (OBJECTS_CSV, RESULTS_CSV, DATASET_JSON):
        if (d / meta_file).is_symlink():
            raise WorkbenchError(f"{d / meta_file}: is a symbolic link; an import never follows one out of its folder")
    dsname = name or d.resolve().name
    meta = _read_objects_csv(d / OBJECTS_CSV) if (d / OBJECTS_CSV).is_file() else {}
    res_path = Path(results_csv) if results_csv else (d / RESULTS_CSV if (d / RESULTS_CSV).is_file() else None)
    rows = read_results_csv(res_path) if res_path else []
    with_results = {r.get("object") for r in rows}
    formats = get_manager().formats()
    # the files an export writes next to the geometry are read (or ignored), never imported as objects
    skip_paths = {p.resolve() for p in (res_path, d / OBJECTS_CSV, d / DATASET_JSON) if p is not None}
    entries = [p for p in sorted(d.iterdir()) if not p.name.startswith(".")]
    loaded, skipped = [], []
    # a symbolic link is never followed: an import reads only the folder's own files (a link to /etc/shadow, or
    # to a folder elsewhere, is reported and left alone)
    for p in entries:
        if p.is_symlink():
            skipped.append({"file": str(p), "error": "a symbolic link: not followed (copy the file into the folder)"})
    files = [p for p in entries if not p.is_symlink() and p.is_file() and p.resolve() not in skip_paths]
    for i, p in enumerate(files):
        if progress:
            progress(i, len(files), p.name)
        if p.suffix.lower().lstrip(".") not in formats:
            skipped.append({"file": str(p), "error": f"unsupported format {p.suffix or '(none)'}"})
            continue
        try:
            geometry.load(p)
        except GeometryError as exc:
            skipped.append({"file": str(p), "error": exc.problem})
            continue
        m = meta.get(p.name, {})
        loaded.append((p, m.get("name") or p.stem, m))
    names = [n for _, n, _ in loaded]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise WorkbenchError(f"{d}: several files give the object name(s) {', '.join(dupes)}")
    objects = []
    stats: dict = {"added": 0, "skipped": 0}
    # one transaction: a bad results row (or any other failure) leaves no dataset, object or geometry file behind
    with store.transaction():
        store.add_dataset(dsname, f"imported from {d.resolve()}")
        for p, oname, m in loaded:
            sp = split or m.get("split") or ("training" if oname in with_results else "unlabelled")
            objects.append(store.add_object(dsname, oname, p, category=m.get("category", ""), split=sp,
                                            notes=m.get("notes", ""), replace=True, validate=False))
        if rows:
            for r in rows:
                r.setdefault("gripper", "")
            # the folder's rows are this dataset's, whatever dataset an export wrote in them
            store.add_entries([{k: v for k, v in r.items()} for r in rows], dataset=dsname, gripper_default=gripper,
                              skip_stored=True, stats=stats)
    # the same geometry in another object (an exported dataset imported again): training sets keep one copy
    same = []
    for o in objects:
        others = [x for x in store.same_geometry(o.geometry_hash) if x.id != o.id]
        if others:
            same.append({"object": o.name, "same_as": [f"{x.dataset}/{x.name}" for x in others]})
    if progress:
        progress(len(files), len(files), "done")
    return {"dataset": dsname, "imported": [o.name for o in objects], "skipped": skipped,
            "result_rows": len(rows), "results_added": stats["added"], "results_already_stored": stats["skipped"],
            "same_geometry": same}


def _read_objects_csv(path: Path) -> dict:
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh, strict=True))
    except UnicodeDecodeError:
        raise WorkbenchError(f"{path}: not a UTF-8 text CSV file") from None
    except csv.Error as exc:
        raise WorkbenchError(f"{path}: malformed CSV: {exc}") from None
    if rows and "file" not in rows[0]:
        raise WorkbenchError(f"{path}: needs a 'file' column")
    return {r["file"]: {k: (v or "").strip() for k, v in r.items() if k} for r in rows}


def dataset_summary(name: str, store: Store, gripper: str = "default") -> dict:
    ds = store.get_dataset(name)
    res = {r.object: r for r in store.results(gripper=gripper, dataset=name)}
    objects = []
    for o in store.list_objects(name):
        r = res.get(o.name)
        objects.append({"name": o.name, "category": o.category, "split": o.split,
                        "c_combined": None if r is None else r.c_combined,
                        "source": None if r is None else r.source,
                        "n_attempts": 0 if r is None else r.n_attempts,
                        "geometry": o.geometry, "geometry_hash": o.geometry_hash, "notes": o.notes})
    return {"name": ds.name, "description": ds.description, "created": ds.created, "gripper": gripper,
            "objects": objects}


def export_dataset(name: str, out_dir=None, store: Store | None = None, gripper: str = "default",
                   force: bool = False) -> dict:
    """A dataset's objects with their geometry paths; with `out_dir`, a self-contained folder that
    `import_dir` reads back: the geometry files, objects.csv, results.csv (every attempt and direct value of
    every gripper) and dataset.json, all or nothing (written to a temporary folder, then renamed). A folder that
    is not empty is refused (as `workbench backup` does) unless `force` and it holds an earlier export's marker
    file: then only the files that marker lists are replaced; any other file stays."""
    if store is None:
        with Store() as st:
            return export_dataset(name, out_dir, st, gripper, force)
    summary = dataset_summary(name, store, gripper)
    if out_dir is None:
        return summary
    import shutil

    out = Path(out_dir)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise WorkbenchError(f"{out}: exists and is not a folder")
    old = None
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise WorkbenchError(f"{out}: exists and is not empty (give --force to replace an export there)")
        old = _export_marker(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # everything is written to a temporary folder beside `out` first: a failure leaves no half export behind
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.export-"))
    try:
        written = _write_export(summary, tmp, out, store, name)
        if old is None:
            if out.is_dir():
                out.rmdir()  # empty
            os.rename(tmp, out)
        else:
            for f in old:  # only what the earlier export wrote (its marker says), never what a CSV there names
                (out / f).unlink(missing_ok=True)
            for f in written:
                os.replace(tmp / f, out / f)
            os.replace(tmp / EXPORT_MARKER, out / EXPORT_MARKER)  # last: the folder is this export's now
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    summary["out_dir"] = str(out)
    return summary


EXPORT_MARKER = ".workbench-export"


def _export_marker(out: Path) -> list[str]:
    """The files an earlier export wrote in `out`, from its marker; a folder without one is not replaced."""
    marker = out / EXPORT_MARKER
    if marker.is_symlink() or not marker.is_file():
        raise WorkbenchError(f"{out}: not a folder `workbench dataset export` wrote (no {EXPORT_MARKER} marker): "
                             "--force replaces only an earlier export; choose an empty or new folder")
    try:
        files = json.loads(marker.read_text(encoding="utf-8"))["files"]
    except (OSError, ValueError, KeyError, TypeError):
        raise WorkbenchError(f"{marker}: unreadable export marker; remove the folder's export yourself") from None
    # bare file names of this folder only, never a path elsewhere
    return [f for f in files if isinstance(f, str) and Path(f).name == f and f not in ("", ".", "..")]


def _write_export(summary: dict, tmp: Path, out: Path, store: Store, name: str) -> list[str]:
    import shutil

    used: set[str] = set()
    obj_rows = []
    for o in summary["objects"]:
        stem = _safe_file_name(o["name"])
        base, k = stem, 2
        while stem.lower() in used:
            stem, k = f"{base}-{k}", k + 1
        used.add(stem.lower())
        fname = f"{stem}{Path(o['geometry']).suffix}"
        shutil.copyfile(o["geometry"], tmp / fname)
        o["geometry"] = str(out / fname)
        obj_rows.append({"file": fname, "name": o["name"], "category": o["category"], "split": o["split"],
                         "notes": o["notes"]})
    write_csv(tmp / OBJECTS_CSV, ["file", "name", "category", "split", "notes"], obj_rows)
    write_results_csv(tmp / RESULTS_CSV, store, dataset=name)
    summary["out_dir"] = str(out)
    (tmp / DATASET_JSON).write_text(json.dumps(summary, indent=2, ensure_ascii=False), encoding="utf-8")
    written = [r["file"] for r in obj_rows] + [OBJECTS_CSV, RESULTS_CSV, DATASET_JSON]
    (tmp / EXPORT_MARKER).write_text(json.dumps({"files": written}, indent=2), encoding="utf-8")
    return written


def write_results_csv(path, store: Store, dataset: str | None = None, object: str | None = None,
                      gripper: str | None = None) -> int:
    """Every attempt and every direct C_combined, in the layout `read_results_csv` reads; returns the row count."""
    rows = []
    for a in store.all_attempts(dataset):
        if (object and a.object != object) or (gripper and a.gripper != gripper):
            continue
        rows.append({"object": a.object, "dataset": a.dataset, "gripper": a.gripper,
                     "dp_bar": repr(a.dp_bar), "force_n": repr(a.force_n), "c_combined": "",
                     "dp_reached_bar": "" if a.dp_reached_bar is None else repr(a.dp_reached_bar),
                     "operator": a.operator, "timestamp": a.timestamp, "source": ""})
    for r in store.results(object=object, gripper=gripper, dataset=dataset):
        if r.c_direct is not None:
            rows.append({"object": r.object, "dataset": r.dataset, "gripper": r.gripper, "dp_bar": "",
                         "force_n": "", "c_combined": repr(r.c_direct), "operator": "",
                         "timestamp": r.updated, "source": r.direct_source or "direct"})
    write_csv(path, CSV_COLUMNS, rows)
    return len(rows)
