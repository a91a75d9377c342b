"""The workspace's caches: height grids (keyed by the geometry's content hash and the grid parameters), and one
array cache for everything a method computes from geometry alone (`get_or_build`), both npz without pickle.

Like trimesh's caching.py, one place decides how a derived value is kept: in memory (bounded by bytes, least
recently used first out) and on disk under `$WORKBENCH_HOME/cache/<namespace>/`, written atomically (a killed
process leaves the old file or the new one), and a file that does not load or fails its check is rebuilt,
never trusted.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Callable

import numpy as np

from . import builders, workspace
from .geometry import Geometry
from .grid import GridParams, HeightGrid


def geometry_hash(geom: Geometry) -> str:
    if geom.content_hash:
        return geom.content_hash
    h = hashlib.sha256(np.ascontiguousarray(geom.vertices, dtype=np.float64).tobytes())
    if geom.faces is not None:
        h.update(np.ascontiguousarray(geom.faces, dtype=np.int64).tobytes())
    geom.content_hash = h.hexdigest()
    return geom.content_hash


def grid_path(content_hash: str, params: GridParams, root: Path | None = None) -> Path:
    root = root or workspace.subdir("cache/grids")
    return root / content_hash[:2] / f"{content_hash}-{params.key()}.npz"


def cached_grid(content_hash: str, params: GridParams) -> HeightGrid | None:
    path = grid_path(content_hash, params)
    if path.exists():
        try:
            return HeightGrid.load(path)
        except Exception:  # a damaged cache file is rebuilt, never trusted
            path.unlink(missing_ok=True)
    return None


def grid_for(geom: Geometry, params: GridParams | None = None, progress=None, use_cache: bool = True) -> HeightGrid:
    """The grid of a geometry, from the cache when it has been built before."""
    params = params or GridParams()
    key = geometry_hash(geom)
    if use_cache:
        grid = cached_grid(key, params)
        if grid is not None:
            return grid
    grid = builders.build(geom, params, progress)
    grid.meta["source_hash"] = key
    if use_cache:
        path = grid_path(key, params)
        path.parent.mkdir(parents=True, exist_ok=True)
        grid.save(path)
    return grid


# -- the array cache -------------------------------------------------------------------------------------------
MEMORY_MAX_BYTES = 2 << 30  # beyond this the least recently used arrays leave memory (they stay on disk)
_SINGLE = "array"  # the npz member of a value that is one array, not a dict of arrays

_memory: "OrderedDict[tuple, object]" = OrderedDict()
_memory_bytes = 0
_memory_lock = threading.Lock()
_build_locks: dict[tuple, threading.Lock] = {}


def _new_locks() -> None:
    """A worker forked while another thread held one of these locks (workbench.budget) starts with its own."""
    global _memory_lock, _build_locks
    _memory_lock, _build_locks = threading.Lock(), {}


os.register_at_fork(after_in_child=_new_locks)


def array_key(*parts) -> str:
    """A file-name-safe key for a tuple of JSON-able parts (hashes, GridParams.key(), settings dicts)."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:40]


def array_path(namespace: str, key: str) -> Path:
    return workspace.subdir(f"cache/{namespace}") / key[:2] / f"{key}.npz"


def _nbytes(value) -> int:
    return sum(v.nbytes for v in value.values()) if isinstance(value, dict) else value.nbytes


def _remember(mkey: tuple, value) -> None:
    global _memory_bytes
    with _memory_lock:
        if mkey in _memory:
            _memory_bytes -= _nbytes(_memory.pop(mkey))
        _memory[mkey] = value
        _memory_bytes += _nbytes(value)
        while _memory_bytes > MEMORY_MAX_BYTES and len(_memory) > 1:
            _, old = _memory.popitem(last=False)
            _memory_bytes -= _nbytes(old)


def _recall(mkey: tuple):
    with _memory_lock:
        if mkey in _memory:
            _memory.move_to_end(mkey)
            return _memory[mkey]
    return None


def _load(path: Path, check):
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            value = z[_SINGLE] if z.files == [_SINGLE] else {k: z[k] for k in z.files}
        if check is not None and not check(value):
            raise ValueError("fails its check")
    except Exception:  # noqa: BLE001 - a damaged or stale file is rebuilt, never trusted
        path.unlink(missing_ok=True)
        return None
    return value


def _save(path: Path, value) -> None:
    from .atomic import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = value if isinstance(value, dict) else {_SINGLE: value}
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


def get_or_build(namespace: str, key: str, build: Callable[[], object], check: Callable | None = None):
    """The value (an array, or a dict name -> array) cached under `key`: from memory, else from the disk, else
    `build()`, which is then kept in both. `check(value) -> bool` rejects a loaded value (say, a shape from an
    older search space): it is rebuilt. Threads asking for the same key at once build it once."""
    mkey = (str(workspace.home()), namespace, key)
    value = _recall(mkey)
    if value is not None:
        return value
    with _memory_lock:
        lock = _build_locks.setdefault(mkey, threading.Lock())
    with lock:
        value = _recall(mkey)
        if value is None:
            path = array_path(namespace, key)
            value = _load(path, check)
            if value is None:
                value = build()
                if not isinstance(value, dict):
                    value = np.asarray(value)
                _save(path, value)
            _remember(mkey, value)
    return value


_home_names: dict = {}


def _home_name() -> str:
    """str(workspace.home()) for the memory keys, once per WORKBENCH_HOME: a leave-one-out refit looks up
    thousands of cached blocks, and home() makes the directory each time it is asked."""
    env = os.environ.get("WORKBENCH_HOME")
    if env not in _home_names:
        _home_names[env] = str(workspace.home())
    return _home_names[env]


def cached_array(namespace: str, key: str, check: Callable | None = None):
    """The cached value if memory or disk has it (a damaged file is removed), else None; builds nothing."""
    mkey = (_home_name(), namespace, key)
    value = _recall(mkey)
    if value is None:
        value = _load(array_path(namespace, key), check)
        if value is not None:
            _remember(mkey, value)
    return value


def recall(namespace: str, key: str):
    """A value kept in memory only (`remember`), or None; the disk is not asked."""
    return _recall((_home_name(), namespace, key))


def remember(namespace: str, key: str, value) -> None:
    """Keep a value derived from cached arrays in memory only, under the same size bound and `clear_memory`."""
    _remember((_home_name(), namespace, key), value)


def put_array(namespace: str, key: str, value) -> None:
    """Keep a value computed elsewhere (a worker process) as `get_or_build` would have."""
    if not isinstance(value, dict):
        value = np.asarray(value)
    _save(array_path(namespace, key), value)
    _remember((str(workspace.home()), namespace, key), value)


def clear_memory(namespace: str | None = None) -> None:
    """Forget the in-memory copies (of one namespace, or all); the disk keeps them."""
    global _memory_bytes
    with _memory_lock:
        for mkey in [k for k in _memory if namespace is None or k[1] == namespace]:
            _memory_bytes -= _nbytes(_memory.pop(mkey))


_DERIVED: dict[int, dict] = {}  # id(grid) -> {namespace: what a plugin derived from that grid}


def grid_memo(grid, namespace: str) -> dict:
    """A dict for what `namespace` (a plugin) derives from one grid object, kept while the grid lives: validate's
    folds and a re-assessment ask the same part again, and the derived discs, counts or clouds stay (memory only;
    the entry leaves with its grid)."""
    import weakref

    memos = _DERIVED.get(id(grid))
    if memos is None:
        memos = _DERIVED[id(grid)] = {}
        weakref.finalize(grid, _DERIVED.pop, id(grid), None)
    return memos.setdefault(namespace, {})
