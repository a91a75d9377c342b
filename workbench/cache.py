"""On-disk cache of height grids, keyed by the geometry's content hash and the grid parameters (npz, no pickle)."""

from __future__ import annotations

import hashlib
from pathlib import Path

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
