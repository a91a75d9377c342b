"""The S_a_extended table of a training set: objects x parameter combinations x cut-off diameters.

S_a_extended depends only on an object's geometry and the parameters, never on a measured value, so each object's
slice is computed once and kept in the core array cache (`workbench.cache`: memory and disk, keyed by the
geometry's content hash, the grid parameters and the segmentation settings). A leave-one-out refit therefore
re-runs the whole selection (parameter search and regression) on the other objects' slices without recomputing geometry.
Missing slices are computed on every core by the core executor (one task per object and grid setting).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from dataclasses import asdict, dataclass
from itertools import product

import numpy as np

from workbench import cache
from workbench.grid import GridParams

from . import contact

ALGORITHM_VERSION = 1  # bump when steps IV-VII change: old cache files are then never read


class SpaceBase:
    """What the grid searches of `acs` and `acs-plus` share: tuples of candidate values, grid settings, the
    cut-off diameters (their dataclasses hold `d_grid_mm`, `z_stat`, `builder` and the diameter fields)."""

    def _freeze(self, keys) -> None:
        for key in keys:
            vals = tuple(float(v) for v in getattr(self, key))
            if not vals:
                raise ValueError(f"search space {key} is empty")
            object.__setattr__(self, key, vals)

    @property
    def diameters_mm(self) -> np.ndarray:
        return contact.diameters_mm(self.diameter_min_mm, self.diameter_max_mm, self.diameter_step_mm)

    @property
    def grid_settings(self) -> list[tuple[float, float]]:
        return list(product(self.d_grid_mm, self.z_stat))

    def grid_params(self, d_grid_mm: float, z_stat: float) -> GridParams:
        return GridParams(d_grid_mm=float(d_grid_mm), z_stat=float(z_stat), builder=self.builder)

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class SearchSpace(SpaceBase):
    """The calibration grid search (paper 3.1.4): grid settings x segmentation settings x cut-off diameters."""

    d_grid_mm: tuple = (1.0,)
    z_stat: tuple = (0.2,)
    z_grasp_mm: tuple = (5.0,)
    z_comb_mm: tuple = (2.0,)
    diameter_min_mm: float = 50.0
    diameter_max_mm: float = 150.0
    diameter_step_mm: float = 0.1
    connectivity: int = 8
    combine: str = "top"
    builder: str = "raster"
    segment_region: str = "disc"

    def __post_init__(self):
        self._freeze(("d_grid_mm", "z_stat", "z_grasp_mm", "z_comb_mm"))
        if self.connectivity not in (4, 8):
            raise ValueError("connectivity must be 4 or 8")
        if self.combine not in contact.COMBINE_MODES:
            raise ValueError(f"combine must be one of {', '.join(contact.COMBINE_MODES)}")
        if self.segment_region not in contact.SEGMENT_REGIONS:
            raise ValueError(f"segment_region must be one of {', '.join(contact.SEGMENT_REGIONS)}")
        if not 0 < self.diameter_min_mm <= self.diameter_max_mm or self.diameter_step_mm <= 0:
            raise ValueError("diameters must satisfy 0 < min <= max and step > 0")

    @property
    def n_combos(self) -> int:
        return len(self.d_grid_mm) * len(self.z_stat) * len(self.z_grasp_mm) * len(self.z_comb_mm)

    def combo(self, index: int) -> dict:
        """The parameters of combination `index` (the table's second axis)."""
        nd, nz, ng, nc = len(self.d_grid_mm), len(self.z_stat), len(self.z_grasp_mm), len(self.z_comb_mm)
        i_d, i_z, i_g, i_c = np.unravel_index(int(index), (nd, nz, ng, nc))
        return {"d_grid_mm": self.d_grid_mm[i_d], "z_stat": self.z_stat[i_z], "z_grasp_mm": self.z_grasp_mm[i_g],
                "z_comb_mm": self.z_comb_mm[i_c]}

    def segmentation_key(self) -> str:
        """Everything besides the grid that decides a slice."""
        d = {"v": ALGORITHM_VERSION, "z_grasp_mm": self.z_grasp_mm, "z_comb_mm": self.z_comb_mm,
             "diameters": [self.diameter_min_mm, self.diameter_max_mm, self.diameter_step_mm],
             "connectivity": self.connectivity, "combine": self.combine, "segment_region": self.segment_region}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------------------------- one slice
def slice_for_grid(grid, space: SearchSpace) -> np.ndarray:
    """S_a_extended of one grid: (len(z_grasp), len(z_comb), n_diameters), float32."""
    prep = contact.prepare(grid, space.diameters_mm, space.diameter_max_mm, space.segment_region)
    return contact.s_a_extended_table(prep, space.z_grasp_mm, space.z_comb_mm, space.connectivity,
                                      space.combine).astype(np.float32)


CACHE = "acs"  # the core array cache's namespace for S_a_extended slices


def _key(geometry_hash: str, params: GridParams, space: SearchSpace) -> str:
    return cache.array_key(geometry_hash, params.key(), space.segmentation_key())


def _load(geometry_hash: str, params: GridParams, space: SearchSpace) -> np.ndarray | None:
    shape = (len(space.z_grasp_mm), len(space.z_comb_mm), len(space.diameters_mm))
    return cache.cached_array(CACHE, _key(geometry_hash, params, space), check=lambda s: s.shape == shape)


def _store(geometry_hash: str, params: GridParams, space: SearchSpace, s: np.ndarray) -> None:
    cache.put_array(CACHE, _key(geometry_hash, params, space), s)


def clear_memo() -> None:
    cache.clear_memory(CACHE)


# ------------------------------------------------------------------------------------------------- workers
def _compute(payload, params: GridParams, space: SearchSpace) -> np.ndarray:
    """One slice in a worker: `payload` is a training object (its grid built there) or a grid built here."""
    grid = payload.grid(params) if hasattr(payload, "grid") else payload
    return slice_for_grid(grid, space)


class _Slice:
    """Picklable: the slice of one (payload, params) item for a fixed search space, for the core executor."""

    def __init__(self, space: SearchSpace):
        self.space = space

    def __call__(self, item):
        payload, params = item
        return _compute(payload, params, self.space)


def _picklable(obj) -> bool:
    try:
        pickle.dumps(obj)
        return True
    except Exception:
        return False


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def training_table(training, space: SearchSpace, progress=None, workers: int | None = None) -> np.ndarray:
    """S_a_extended for every object, combination and diameter: (n_objects, n_combos, n_diameters), float32.

    The combination axis runs over (d_grid, z_stat, Z_grasp, Z_comb) in that nesting order (`SearchSpace.combo`)."""
    settings = space.grid_settings
    n_obj, n_set = len(training), len(settings)
    ng, nc, nd = len(space.z_grasp_mm), len(space.z_comb_mm), len(space.diameters_mm)
    out = np.zeros((n_obj, n_set, ng, nc, nd), np.float32)
    todo = []
    for i, obj in enumerate(training):
        for j, (dg, zs) in enumerate(settings):
            params = space.grid_params(dg, zs)
            s = _load(obj.geometry_hash, params, space)
            if s is None:
                todo.append((i, j, params))
            else:
                out[i, j] = s
    total = n_obj * n_set
    done = total - len(todo)
    if progress:
        progress(done, total, "S_a_extended table")
    if todo:
        workers = default_workers() if workers is None else max(1, int(workers))
        if workers == 1 or len(todo) < 4:
            for i, j, params in todo:
                s = _compute(training[i], params, space)
                _store(training[i].geometry_hash, params, space, s)
                out[i, j] = s
                done += 1
                if progress:
                    progress(done, total, f"S_a_extended {training[i].name}")
        else:
            done = _parallel(training, todo, space, out, done, total, progress, workers)
    return out.reshape(n_obj, n_set * ng * nc, nd)


def _parallel(training, todo, space, out, done, total, progress, workers) -> int:
    from workbench.executor import TaskError, get_executor

    # the core's worker processes (forked when this process has one thread, else spawned: the TUI's threads make
    # forking unsafe); an object whose geometry loader does not pickle sends its grid, built here, instead
    items = [(training[i] if _picklable(training[i]) else training[i].grid(params), params) for i, _, params in todo]
    with get_executor("local", workers, start="auto") as ex:
        for k, s in ex.map_unordered(_Slice(space), items):
            if isinstance(s, TaskError):
                raise RuntimeError(f"S_a_extended of {training[todo[k][0]].name}: {s.error}")
            i, j, params = todo[k]
            _store(training[i].geometry_hash, params, space, s)
            out[i, j] = s
            done += 1
            if progress:
                progress(done, total, "S_a_extended table")  # may raise Cancelled: the executor stops its workers
    return done
