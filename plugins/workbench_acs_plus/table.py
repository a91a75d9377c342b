"""The count table of a training set: objects x grid settings x Z_grasp x width x Z_comb x diameters, per kind.

Counts depend only on geometry and settings, never on a measured value, so each (object, grid setting, Z_grasp,
width) block is computed once and memoised in-process and on disk (`$WORKBENCH_HOME/cache/acs_plus/`, keyed by
the geometry's content hash, the grid parameters and the counting settings), as `workbench_acs.table` does.
A leave-one-out refit then only re-runs the search and regressions. Missing blocks are computed on every core.
"""

from __future__ import annotations

import hashlib
import json
import threading
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from workbench import workspace
from workbench.atomic import atomic_path
from workbench_acs import contact
from workbench_acs.table import SpaceBase, default_workers

from . import features

ALGORITHM_VERSION = 1
_memo: dict[tuple, dict] = {}
_memo_lock = threading.Lock()


@dataclass(frozen=True)
class Space(SpaceBase):
    d_grid_mm: tuple = (1.0,)
    z_stat: tuple = (0.5,)
    z_grasp_mm: tuple = (5.0,)
    width_mm: tuple = (0.0,)
    z_comb_mm: tuple = (20.0,)
    diameter_min_mm: float = 100.0
    diameter_max_mm: float = 150.0
    diameter_step_mm: float = 2.5
    region_diameter_mm: float = 150.0
    porous_diameter_mm: float = 95.0
    connectivity: int = 8
    combine: str = "top"
    builder: str = "raster"

    def __post_init__(self):
        self._freeze(("d_grid_mm", "z_stat", "z_grasp_mm", "width_mm", "z_comb_mm"))
        if any(w < 0 for w in self.width_mm):
            raise ValueError("width_mm must be >= 0")
        if not 0 < self.diameter_min_mm <= self.diameter_max_mm <= self.region_diameter_mm:
            raise ValueError("diameters must satisfy 0 < min <= max <= the region diameter")

    def block_key(self, z_grasp_mm: float, width_mm: float) -> str:
        d = {"v": ALGORITHM_VERSION, "zg": z_grasp_mm, "w": width_mm, "zc": self.z_comb_mm,
             "diam": [self.diameter_min_mm, self.diameter_max_mm, self.diameter_step_mm],
             "region": self.region_diameter_mm, "porous": self.porous_diameter_mm,
             "conn": self.connectivity, "combine": self.combine}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def grid_counts(grid, space: Space, z_grasp_mm, width_mm) -> dict:
    """Counts of one grid for each (Z_grasp, width) pair given: {(zg, w): counts_table(...)}."""
    prep = contact.prepare(grid, space.diameters_mm, space.region_diameter_mm, "disc")
    return {(zg, w): features.counts_table(prep, zg, w, space.z_comb_mm, space.porous_diameter_mm,
                                           space.connectivity, space.combine)
            for zg, w in zip(z_grasp_mm, width_mm)}


def _path(h, params, key):
    return workspace.subdir("cache/acs_plus") / h[:2] / f"{h}-{params.key()}-{key}.npz"


def _load(h, params, space, zg, w):
    key = (h, params.key(), space.block_key(zg, w))
    with _memo_lock:
        if key in _memo:
            return _memo[key]
    path = _path(h, params, key[2])
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            block = {k: z[k] for k in z.files}
        if block["contact"].shape != (len(space.z_comb_mm), len(space.diameters_mm)):
            raise ValueError("shape")
    except Exception:  # a damaged cache file is recomputed
        path.unlink(missing_ok=True)
        return None
    with _memo_lock:
        _memo[key] = block
    return block


def _store(h, params, space, zg, w, block):
    key = (h, params.key(), space.block_key(zg, w))
    block = {k: np.asarray(v, float) for k, v in block.items()}
    with _memo_lock:
        _memo[key] = block
    path = _path(h, params, key[2])
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **block)


_inherited: list = []


def _compute(i, params, space, pairs):
    grid = _inherited[i].grid(params) if isinstance(i, int) else i
    return grid_counts(grid, space, [p[0] for p in pairs], [p[1] for p in pairs])


def training_counts(training, space: Space, pairs, progress=None, workers=None) -> dict:
    """Counts for every object, grid setting and (Z_grasp, width) pair in `pairs`: per kind an array
    (n_obj, n_set, n_pairs, n_zc, n_diam) (porous kinds without the diameter axis, `total`
    (n_obj, n_set, n_diam), `total_porous` (n_obj, n_set))."""
    settings = space.grid_settings
    blocks = {}
    todo = []
    for i, obj in enumerate(training):
        for j, (dg, zs) in enumerate(settings):
            params = space.grid_params(dg, zs)
            missing = []
            for zg, w in pairs:
                b = _load(obj.geometry_hash, params, space, zg, w)
                if b is None:
                    missing.append((zg, w))
                else:
                    blocks[i, j, zg, w] = b
            if missing:
                todo.append((i, j, params, missing))
    total = len(training) * len(settings)
    if progress:
        progress(total - len(todo), total, "acs-plus counts")
    if todo:
        workers = default_workers() if workers is None else max(1, int(workers))
        import multiprocessing as mp

        fork = threading.active_count() == 1 and "fork" in mp.get_all_start_methods() and workers > 1
        done = total - len(todo)
        if fork and len(todo) >= 4:
            _inherited[:] = list(training)
            try:
                with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork")) as pool:
                    futs = [(t, pool.submit(_compute, t[0], t[2], space, t[3])) for t in todo]
                    for (i, j, params, missing), fut in futs:
                        for (zg, w), b in fut.result().items():
                            _store(training[i].geometry_hash, params, space, zg, w, b)
                            blocks[i, j, zg, w] = b
                        done += 1
                        if progress:
                            progress(done, total, "acs-plus counts")
            finally:
                _inherited.clear()
        else:
            for i, j, params, missing in todo:
                res = _compute(training[i].grid(params), params, space, missing)
                for (zg, w), b in res.items():
                    _store(training[i].geometry_hash, params, space, zg, w, b)
                    blocks[i, j, zg, w] = b
                done += 1
                if progress:
                    progress(done, total, f"acs-plus counts {training[i].name}")
    n, s = len(training), len(settings)
    out = {}
    for kind in features.COUNT_KINDS:
        out[kind] = np.array([[[blocks[i, j, zg, w][kind] for zg, w in pairs] for j in range(s)] for i in range(n)])
        out[f"{kind}_porous"] = np.array([[[blocks[i, j, zg, w][f"{kind}_porous"] for zg, w in pairs]
                                           for j in range(s)] for i in range(n)])
    zg0, w0 = pairs[0]
    out["total"] = np.array([[blocks[i, j, zg0, w0]["total"] for j in range(s)] for i in range(n)])
    out["total_porous"] = np.array([[float(blocks[i, j, zg0, w0]["total_porous"]) for j in range(s)]
                                    for i in range(n)])
    return out
