"""The feature table of a training set: objects x rho x depth x tol x slope x features.

Features depend only on geometry and settings, never on a measured value, so each object's block is computed once
and kept in the core array cache (`workbench.cache.get_or_build`, namespace `cushion`: memory and disk, keyed by the
geometry's content hash, the grid parameters and the search space), as `workbench_acs_plus.table` does. A leave-one-out
refit then only re-runs the regressions. A block costs tens of milliseconds (one closing per rho on a 2 mm grid),
so it is computed in this process, without a pool.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass

import numpy as np

from workbench import cache
from workbench.grid import GridParams

from . import reach

ALGORITHM_VERSION = 2


@dataclass(frozen=True)
class Space:
    rho_mm: tuple
    depth_mm: tuple
    tol_mm: tuple
    slope_max_deg: tuple
    d_grid_mm: float = 2.0
    z_stat: float = 0.5
    diameter_mm: float = 150.0
    porous_diameter_mm: float = 95.0
    builder: str = "raster"
    seal_gap_mm: float | str = "tol"  # "tol": the contact cells seal; a number: only cells touched within it

    def __post_init__(self):
        for key in ("rho_mm", "depth_mm", "tol_mm", "slope_max_deg"):
            vals = tuple(float(v) for v in getattr(self, key))
            if not vals or any(v < 0 for v in vals):
                raise ValueError(f"search space {key} must be a non-empty list of values >= 0")
            object.__setattr__(self, key, vals)
        if any(r <= 0 for r in self.rho_mm):
            raise ValueError("rho_mm must be > 0")
        if self.seal_gap_mm != "tol":
            object.__setattr__(self, "seal_gap_mm", float(self.seal_gap_mm))
            if self.seal_gap_mm < 0:
                raise ValueError("seal_gap_mm must be >= 0 or 'tol'")

    @property
    def shape(self) -> tuple:
        return len(self.rho_mm), len(self.depth_mm), len(self.tol_mm), len(self.slope_max_deg)

    def grid_params(self) -> GridParams:
        return GridParams(d_grid_mm=float(self.d_grid_mm), z_stat=float(self.z_stat), builder=self.builder)

    def key(self) -> str:
        d = {"v": ALGORITHM_VERSION, "f": list(reach.FEATURES), **self.to_dict()}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


CACHE = "cushion"  # the core array cache's namespace for feature blocks


def object_table(obj, space: Space) -> np.ndarray:
    """One object's features for every candidate (Space.shape + (len(FEATURES),)), from the core array cache when
    it can."""
    shape = space.shape + (len(reach.FEATURES),)
    return cache.get_or_build(
        CACHE, cache.array_key(obj.geometry_hash, space.grid_params().key(), space.key()),
        lambda: reach.feature_table(obj.grid(space.grid_params()), space.rho_mm, space.depth_mm, space.tol_mm,
                                    space.slope_max_deg, space.diameter_mm, space.porous_diameter_mm,
                                    space.seal_gap_mm),
        check=lambda block: block.shape == shape)


def training_table(training, space: Space, progress=None) -> np.ndarray:
    """(n_objects,) + Space.shape + (len(FEATURES),)."""
    out = []
    for i, obj in enumerate(training):
        out.append(object_table(obj, space))
        if progress:
            progress(i + 1, len(training), f"cushion features {obj.name}")
    return np.stack(out) if out else np.zeros((0,) + space.shape + (len(reach.FEATURES),))
