"""The count table of a training set: objects x grid settings x Z_grasp x width x Z_comb x diameters, per kind.

Counts depend only on geometry and settings, never on a measured value, so each (object, grid setting, Z_grasp,
width) block is computed once and kept in the core array cache (`workbench.cache`, namespace `acs_plus`, keyed by
the geometry's content hash, the grid parameters and the counting settings), as `workbench_acs.table` does.
A leave-one-out refit then only re-runs the search and regressions. Missing blocks are computed on every core
by the core executor.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

from workbench import cache
from workbench_acs import contact
from workbench_acs.table import SpaceBase, _picklable, default_workers

from . import features

ALGORITHM_VERSION = 1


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


CACHE = "acs_plus"  # the core array cache's namespace for count blocks


def _key(h, params, space, zg, w) -> str:
    return cache.array_key(h, params.key(), space.block_key(zg, w))


def _load(h, params, space, zg, w):
    shape = (len(space.z_comb_mm), len(space.diameters_mm))
    return cache.cached_array(CACHE, _key(h, params, space, zg, w), check=lambda b: b["contact"].shape == shape)


def _store(h, params, space, zg, w, block):
    cache.put_array(CACHE, _key(h, params, space, zg, w), {k: np.asarray(v, float) for k, v in block.items()})


def _compute(payload, params, space, pairs):
    grid = payload.grid(params) if hasattr(payload, "grid") else payload
    return grid_counts(grid, space, [p[0] for p in pairs], [p[1] for p in pairs])


class _Counts:
    """Picklable: one (payload, params, pairs) item's count blocks for a fixed space, for the core executor."""

    def __init__(self, space):
        self.space = space

    def __call__(self, item):
        payload, params, pairs = item
        return _compute(payload, params, self.space, pairs)


def training_counts(training, space: Space, pairs, progress=None, workers=None) -> dict:
    """Counts for every object, grid setting and (Z_grasp, width) pair in `pairs`: per kind an array
    (n_obj, n_set, n_pairs, n_zc, n_diam) (porous kinds without the diameter axis, `total`
    (n_obj, n_set, n_diam), `total_porous` (n_obj, n_set))."""
    settings = space.grid_settings
    blocks = {}
    todo = []
    # the keys' parts once, not per block: a fit looks up objects x settings x pairs blocks (2,480 for the
    # default space), and hashing the settings again for each was most of a leave-one-out refit
    params_of = [space.grid_params(dg, zs) for dg, zs in settings]
    params_keys = [p.key() for p in params_of]
    block_keys = {pair: space.block_key(*pair) for pair in pairs}
    shape = (len(space.z_comb_mm), len(space.diameters_mm))

    def check(b):
        return b["contact"].shape == shape

    for i, obj in enumerate(training):
        for j, params in enumerate(params_of):
            missing = []
            for zg, w in pairs:
                b = cache.cached_array(CACHE, cache.array_key(obj.geometry_hash, params_keys[j],
                                                              block_keys[zg, w]), check=check)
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
        from workbench.executor import TaskError, get_executor

        workers = default_workers() if workers is None else max(1, int(workers))
        done = total - len(todo)
        # the core's worker processes; an object whose geometry loader does not pickle sends its grid instead
        items = [(training[i] if _picklable(training[i]) else training[i].grid(params), params, missing)
                 for i, _, params, missing in todo]
        with get_executor("local", workers if len(todo) >= 4 else 1, start="auto") as ex:
            for k, res in ex.map_unordered(_Counts(space), items):
                i, j, params, missing = todo[k]
                if isinstance(res, TaskError):
                    raise RuntimeError(f"acs-plus counts of {training[i].name}: {res.error}")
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
