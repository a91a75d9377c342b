"""Many gripper positions on one grid (placement, paper 2.2) without re-doing per position what does not depend on it.

`Windows(grid, diameter_mm)` computes the roughness (step IV) once for the whole grid; `window(centre)` then gives,
for one position, exactly what `contact.prepare(grid.cut(diameter_mm, centre), ...)` would see: the same lattice
window as `HeightGrid.cut` (its index formulas), the same heights, radii and disc mask, and the same roughness. The
roughness of the whole grid equals the cut's everywhere except on the window's outermost rows and columns, where
the cut has no neighbour beyond; those four strips are recomputed from the window alone, so nothing differs.
Only segmentation (steps V-VII) remains per position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.grid import HeightGrid

from .contact import _NEIGHBOURS_8, EPS_MM, roughness_mm, scale_to_8


@dataclass
class Window:
    height_mm: np.ndarray  # raw heights (NaN beyond the part), as in the cut
    h_mm: np.ndarray  # NaN where permeable (the segmentation's heights)
    roughness_mm: np.ndarray
    inside: np.ndarray  # the cut's disc mask
    radius_mm: np.ndarray  # from the disc centre, computed as HeightGrid.cut does
    origin_mm: np.ndarray
    masks: object = None  # what the caller's `masks` function made of this disc geometry


class Windows:
    def __init__(self, grid: HeightGrid, diameter_mm: float):
        if grid.inside is not None:
            raise ValueError("Windows needs an uncut grid")
        self.grid, self.diameter_mm = grid, float(diameter_mm)
        d = grid.d_grid_mm
        self.pad = int(math.ceil(diameter_mm / 2 / d)) + 3
        p = self.pad
        ny, nx = grid.shape
        self.height = np.full((ny + 2 * p, nx + 2 * p), np.nan)
        self.height[p : p + ny, p : p + nx] = grid.height_mm
        count = np.zeros(self.height.shape, grid.count.dtype)
        count[p : p + ny, p : p + nx] = grid.count
        self.permeable = count < grid.min_count
        self.h = np.where(self.permeable, np.nan, self.height)
        self.rough = roughness_mm(self.height)
        self._geometry: dict = {}

    def window(self, centre_mm, masks=None) -> Window | None:
        """The window of one position; None for a centre so far beyond the grid that the padding does not hold
        its disc (the caller then cuts as usual). `masks(radius_mm, inside)`, if given, is computed once per
        distinct disc geometry (positions on the lattice repeat it exactly) and returned as `Window.masks`."""
        g, d, r = self.grid, self.grid.d_grid_mm, self.diameter_mm / 2.0
        c = np.asarray(centre_mm, float)
        # the index formulas of HeightGrid.cut
        ix0 = math.floor((c[0] - r - g.origin_mm[0]) / d)
        ix1 = math.ceil((c[0] + r - g.origin_mm[0]) / d)
        iy0 = math.floor((c[1] - r - g.origin_mm[1]) / d)
        iy1 = math.ceil((c[1] + r - g.origin_mm[1]) / d)
        p = self.pad
        if min(ix0, iy0) + p < 0 or ix1 + p >= self.height.shape[1] or iy1 + p >= self.height.shape[0]:
            return None
        sl = (slice(iy0 + p, iy1 + p + 1), slice(ix0 + p, ix1 + p + 1))
        height = self.height[sl]
        origin = g.origin_mm + np.array([ix0, iy0]) * d
        ny, nx = height.shape
        dx = origin[0] + np.arange(nx) * d - c[0]  # as HeightGrid.cut's radius_mm, element by element
        dy = origin[1] + np.arange(ny) * d - c[1]
        key = (dx.tobytes(), dy.tobytes())
        geo = self._geometry.get(key)
        if geo is None:
            radius = np.hypot(dx[None, :], dy[:, None])
            inside = radius <= r + 1e-9
            border = np.zeros(inside.shape, bool)
            border[[0, -1], :] = True
            border[:, [0, -1]] = True
            geo = (radius, inside, np.nonzero(border & inside), masks(radius, inside) if masks else None)
            if len(self._geometry) > 256:
                self._geometry.clear()
            self._geometry[key] = geo
        radius, inside, (by, bx), extra = geo
        rough = self.rough[sl]
        # the outermost rows and columns: the cut has no neighbours beyond them; only cells inside the disc matter
        if len(by):
            rough = rough.copy()
            rough[by, bx] = _roughness_at(height, by, bx)
        return Window(height, self.h[sl], rough, inside, radius, origin, extra)

def region_masks(radius_mm, inside, region_diameter_mm: float, diameter_mm: float, segment_region: str = "disc"):
    """(segmentable, region, counted disc of `diameter_mm`) as `contact.prepare` + `s_a_extended_table` form
    them."""
    region = inside & (radius_mm <= region_diameter_mm / 2 + EPS_MM)
    segmentable = region if segment_region == "disc" else inside
    in_d = region & (radius_mm <= diameter_mm / 2 + EPS_MM)
    return segmentable, region, in_d


def _roughness_at(height: np.ndarray, iy: np.ndarray, ix: np.ndarray) -> np.ndarray:
    """`roughness_mm(height)` at the cells (iy, ix) only, summing in the same order (so bit for bit the same)."""
    ny, nx = height.shape
    h = height[iy, ix]
    total = np.zeros(len(iy))
    n = np.zeros(len(iy), np.int8)
    for dy, dx in _NEIGHBOURS_8:
        jy, jx = iy + dy, ix + dx
        valid = (jy >= 0) & (jy < ny) & (jx >= 0) & (jx < nx)
        nb = np.full(len(iy), np.nan)
        nb[valid] = height[jy[valid], jx[valid]]
        diff = np.abs(h - nb)
        ok = np.isfinite(diff)
        total += np.where(ok, diff, 0.0)
        n += ok
    return scale_to_8(total, n, h)
