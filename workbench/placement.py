"""Placement (paper 2.2, future work there): slide the gripper disc over a part larger than the gripper and map the
predicted force at each position; the best position and, for a mass and safety factor, the least pressure
difference that holds the part: dp = m g S / (C A_tmax).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from . import forces
from .grid import HeightGrid


@dataclass
class PlacementMap:
    x_mm: np.ndarray  # (nx,) centres of the positions
    y_mm: np.ndarray  # (ny,)
    c_combined: np.ndarray  # (ny, nx); NaN where not evaluated or the method gave no C
    force_n: np.ndarray
    dp_bar: float
    method: str
    seconds: float = 0.0

    def best(self) -> dict | None:
        if not np.isfinite(self.force_n).any():
            return None
        # of the positions within 0.1 % of the best force, the one nearest the middle of the part: on a broad
        # plateau the middle leaves the most margin for positioning error
        f = np.where(np.isfinite(self.force_n), self.force_n, -np.inf)
        near = f >= f.max() - 1e-3 * abs(f.max())
        X, Y = np.meshgrid(self.x_mm - self.x_mm.mean(), self.y_mm - self.y_mm.mean())
        iy, ix = np.unravel_index(np.argmin(np.where(near, np.hypot(X, Y), np.inf)), f.shape)
        return {"x_mm": float(self.x_mm[ix]), "y_mm": float(self.y_mm[iy]),
                "c_combined": float(self.c_combined[iy, ix]), "force_n": float(self.force_n[iy, ix])}


def positions(grid: HeightGrid, step_mm: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """Disc centres on a step_mm lattice over the part's x-y bounding box (whole steps from its centre)."""
    c = grid.reference_centre_mm()
    b = grid.meta.get("xy_bounds_mm")
    if b is None:
        x, y = grid.cell_centres_mm()
        b = [x.min(), y.min(), x.max(), y.max()]
    nx = int(math.floor((b[2] - b[0]) / 2 / step_mm))
    ny = int(math.floor((b[3] - b[1]) / 2 / step_mm))
    return c[0] + np.arange(-nx, nx + 1) * step_mm, c[1] + np.arange(-ny, ny + 1) * step_mm


def _chunk(job) -> list:
    """Worker: predict at a list of centres (picklable: everything arrives as plain data)."""
    from . import gripper as gripper_mod
    from .plugins import get_manager

    method = get_manager().methods()[job["method"]](**job["params"])
    grid = HeightGrid.from_bytes(job["grid"])
    g = gripper_mod.Gripper.from_dict(job["gripper"])
    preds = method.predict_positions(grid, g, job["state"], job["centres"], job["dp_bar"])
    return [(p.c_combined if p.error is None else None) for p in preds]


def place(grid: HeightGrid, method, gripper, state, step_mm: float = 5.0, dp_bar: float | None = None,
          executor=None, progress=None) -> PlacementMap:
    t0 = time.perf_counter()
    xs, ys = positions(grid, step_mm)
    X, Y = np.meshgrid(xs, ys)
    centres = np.column_stack([X.ravel(), Y.ravel()])
    dp = gripper.dp_max_bar if dp_bar is None else dp_bar
    # only where the gripper's centre is over the part: elsewhere the porous area is open
    ix = np.rint((centres[:, 0] - grid.origin_mm[0]) / grid.d_grid_mm).astype(int)
    iy = np.rint((centres[:, 1] - grid.origin_mm[1]) / grid.d_grid_mm).astype(int)
    ok = (ix >= 0) & (iy >= 0) & (ix < grid.shape[1]) & (iy < grid.shape[0])
    ok[ok] = ~grid.permeable[iy[ok], ix[ok]]
    todo = np.flatnonzero(ok)
    c = np.full(len(centres), np.nan)
    n_chunks = max(1, min(len(todo), (executor.workers if executor else 1) * 4))
    chunks = [ch for ch in np.array_split(todo, n_chunks) if len(ch)]
    if executor is None or executor.workers == 1 or len(chunks) == 1:
        for k, ch in enumerate(chunks):
            preds = method.predict_positions(grid, gripper, state, centres[ch], dp)
            c[ch] = [p.c_combined if (p.error is None and p.c_combined is not None) else np.nan for p in preds]
            if progress:
                progress(k + 1, len(chunks), "positions")
    else:
        from .executor import TaskError

        blob = grid.to_bytes()
        g = gripper.to_dict()
        jobs = [{"method": method.name, "params": method.get_params(), "state": state, "grid": blob, "gripper": g,
                 "centres": centres[ch], "dp_bar": dp} for ch in chunks]
        for done, (k, res) in enumerate(executor.map_unordered(_chunk, jobs), 1):
            if isinstance(res, TaskError):
                from .errors import MethodError

                raise MethodError(f"placement: {res.error}")
            c[chunks[k]] = [np.nan if v is None else v for v in res]
            if progress:
                progress(done, len(jobs), "positions")
    c = c.reshape(X.shape)
    f = c * dp * forces.N_PER_MM2_PER_BAR * gripper.a_tmax_mm2
    return PlacementMap(xs, ys, c, f, dp, method.name, time.perf_counter() - t0)


def min_dp_for(best: dict | None, gripper, mass_kg: float, safety: float) -> float | None:
    """The least dp that holds mass x g x safety at the best position; None if none suffices within dp_max."""
    if not best or best["c_combined"] <= 0:
        return None
    dp = forces.min_dp_bar(mass_kg, safety, best["c_combined"], gripper.a_tmax_mm2)
    return float(dp) if dp <= gripper.dp_max_bar else None


def map_rgb(pm: PlacementMap, grid: HeightGrid | None = None) -> np.ndarray:
    """The force map as an image (row 0 at the top, +y up), the best position in white."""
    from .render import colormap

    f = pm.force_n
    hi = np.nanmax(f) if np.isfinite(f).any() else 1.0
    rgb = colormap(f / hi if hi > 0 else f)
    rgb[~np.isfinite(f)] = (40, 40, 40)
    b = pm.best()
    if b:
        ix = int(np.argmin(np.abs(pm.x_mm - b["x_mm"])))
        iy = int(np.argmin(np.abs(pm.y_mm - b["y_mm"])))
        rgb[iy, ix] = (255, 255, 255)
    return np.flipud(rgb).astype(np.uint8)
