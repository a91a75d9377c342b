"""The S_a_extended table of a training set: objects x parameter combinations x cut-off diameters.

S_a_extended depends only on an object's geometry and the parameters, never on a measured value, so each object's
slice is computed once and memoised, in-process and on disk under the workspace cache (keyed by the geometry's
content hash, the grid parameters and the segmentation settings). A leave-one-out refit therefore re-runs the
whole selection (parameter search and regression) on the other objects' slices without recomputing geometry.
Missing slices are computed on every core (one task per object and grid setting).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import signal
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from itertools import product
from pathlib import Path

import numpy as np

from workbench import workspace
from workbench.atomic import atomic_path
from workbench.grid import GridParams

from . import contact

ALGORITHM_VERSION = 1  # bump when steps IV-VII change: old cache files are then never read
_memo: dict[tuple, np.ndarray] = {}
_memo_lock = threading.Lock()
MEMO_MAX_BYTES = 2 << 30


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


def _cache_path(geometry_hash: str, params: GridParams, space: SearchSpace) -> Path:
    root = workspace.subdir("cache/acs")
    return root / geometry_hash[:2] / f"{geometry_hash}-{params.key()}-{space.segmentation_key()}.npz"


def _memo_key(geometry_hash: str, params: GridParams, space: SearchSpace) -> tuple:
    return (geometry_hash, params.key(), space.segmentation_key())


def _load(geometry_hash: str, params: GridParams, space: SearchSpace) -> np.ndarray | None:
    key = _memo_key(geometry_hash, params, space)
    with _memo_lock:
        if key in _memo:
            return _memo[key]
    path = _cache_path(geometry_hash, params, space)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            s = z["s_a_extended"]
        if s.shape != (len(space.z_grasp_mm), len(space.z_comb_mm), len(space.diameters_mm)):
            raise ValueError("shape")
    except Exception:  # a damaged cache file is recomputed, never trusted
        path.unlink(missing_ok=True)
        return None
    _remember(key, s)
    return s


def _remember(key: tuple, s: np.ndarray) -> None:
    with _memo_lock:
        if sum(v.nbytes for v in _memo.values()) + s.nbytes > MEMO_MAX_BYTES:
            _memo.clear()
        _memo[key] = s


def _store(geometry_hash: str, params: GridParams, space: SearchSpace, s: np.ndarray) -> None:
    _remember(_memo_key(geometry_hash, params, space), s)
    path = _cache_path(geometry_hash, params, space)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:  # a killed calibration leaves whole files or none
        np.savez_compressed(fh, s_a_extended=s)


def clear_memo() -> None:
    with _memo_lock:
        _memo.clear()


# ------------------------------------------------------------------------------------------------- workers
def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it cancels the pool


_inherited: list = []  # the training objects a forked worker inherits (their loaders need not pickle)


def _compute(payload, params: GridParams, space: SearchSpace) -> np.ndarray:
    if isinstance(payload, int):
        payload = _inherited[payload]
    grid = payload.grid(params) if hasattr(payload, "grid") else payload
    return slice_for_grid(grid, space)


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
    import multiprocessing as mp

    # fork is quick, needs no `if __name__ == "__main__"` guard in a user's script, and lets the workers inherit
    # the training objects (so each builds its own grids); with other threads alive (the TUI) forking is unsafe:
    # spawn then, sending objects that pickle and grids built here for those that do not.
    fork = threading.active_count() == 1 and "fork" in mp.get_all_start_methods()
    _inherited[:] = list(training) if fork else []
    can_send = {i: fork or _picklable(training[i]) for i in {i for i, _, _ in todo}}
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork" if fork else "spawn"),
                               initializer=_worker_init)
    futures = {}
    try:
        for i, j, params in todo:
            payload = (i if fork else training[i]) if can_send[i] else training[i].grid(params)
            futures[pool.submit(_compute, payload, params, space)] = (i, j, params)
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for fut in finished:
                i, j, params = futures[fut]
                s = fut.result()
                _store(training[i].geometry_hash, params, space, s)
                out[i, j] = s
                done += 1
            if progress:
                progress(done, total, "S_a_extended table")  # may raise Cancelled: handled below
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        _inherited.clear()
    pool.shutdown(wait=True)
    return done
