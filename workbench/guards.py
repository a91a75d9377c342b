"""The size guard before any method: a part's memory and time are bounded before a grid is built or a method
runs. The estimate is from the part's extent (cells of the 1 mm grid) and its declared point/triangle counts;
a part over the budget is refused with its size and what to do (wrong units, or raise the budget)."""

from __future__ import annotations

import os

from .errors import GeometryError

BUDGET_ENV = "WORKBENCH_PART_BUDGET_MB"
DEFAULT_BUDGET_MB = 2048
# peak memory of `workbench predict` (every method) per 1 mm grid cell: an 800 x 800 mm block peaked at 1.04 GB
# (0.64 M cells, fits included), the 2.7 x 2.9 m block at 7.8 GB (7.8 M cells)
BYTES_PER_CELL = 1000
BYTES_PER_VERTEX = 3 * 8 * 4  # float64 xyz plus the copies loading, centring and gridding make
BYTES_PER_FACE = 3 * 8 * 2
GRID_MM = 1.0


def budget_mb() -> float:
    raw = os.environ.get(BUDGET_ENV)
    if not raw:
        return DEFAULT_BUDGET_MB
    try:
        value = float(raw)
    except ValueError:
        raise GeometryError(BUDGET_ENV, f"{raw!r} is not a number of megabytes") from None
    if not value > 0:
        raise GeometryError(BUDGET_ENV, f"{raw!r} must be a positive number of megabytes")
    return value


def estimate_mb(geom, d_grid_mm: float = GRID_MM) -> float:
    """Megabytes a prediction of this part needs at most (a conservative estimate)."""
    lo, hi = geom.bounds_mm
    nx = (float(hi[0] - lo[0]) / d_grid_mm) + 2
    ny = (float(hi[1] - lo[1]) / d_grid_mm) + 2
    n_faces = 0 if geom.faces is None else len(geom.faces)
    return (nx * ny * BYTES_PER_CELL + len(geom.vertices) * BYTES_PER_VERTEX + n_faces * BYTES_PER_FACE) / 1e6


def check_part(geom, source: str = "", d_grid_mm: float = GRID_MM) -> float:
    """Raise a GeometryError if predicting `geom` would need more than the budget; returns the estimate (MB)."""
    need = estimate_mb(geom, d_grid_mm)
    source = source or getattr(geom, "source", "")
    top = budget_mb()
    if need > top:
        lo, hi = geom.bounds_mm
        size = f"{float(hi[0] - lo[0]):.4g} x {float(hi[1] - lo[1]):.4g} mm"
        counts = f"{len(geom.vertices)} points" + ("" if geom.faces is None else f", {len(geom.faces)} triangles")
        raise GeometryError(source or "part", f"too large to assess: {size} ({counts}) needs about {need / 1e3:.1f} GB, "
                                              f"above the {top / 1e3:.1f} GB budget per part (is it in other units? use "
                                              f"--units; or set {BUDGET_ENV})")
    return need
