"""Points on the grid's lattice of cell centres: which cell each point falls in, how many per cell, and which empty
cells are sampling gaps of a sparse cloud rather than holes in the part.

Below both the grid builders (which grid points and fill chance gaps) and geometry loading (which warns about a
sparse cloud with the builder's own decision), so neither imports the other.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import GeometryError
from .grid import GridParams


def point_bounds(v: np.ndarray) -> list[float]:
    return [float(v[:, 0].min()), float(v[:, 1].min()), float(v[:, 0].max()), float(v[:, 1].max())]


MAX_CELLS = 25_000_000  # 5 m x 5 m at 1 mm: beyond this a part is almost surely in the wrong units


def lattice_range(bounds, d, source=""):
    """Index range of the lattice of cell centres k*d that covers the bounds."""
    nx_f = (bounds[2] - bounds[0]) / d + 2
    ny_f = (bounds[3] - bounds[1]) / d + 2
    if nx_f * ny_f > MAX_CELLS:
        raise GeometryError(source, f"part is {bounds[2] - bounds[0]:.4g} x {bounds[3] - bounds[1]:.4g} mm: too large "
                                    f"for a {d:g} mm grid (is it in other units? use --units)")
    kx0, ky0 = math.floor(bounds[0] / d + 0.5), math.floor(bounds[1] / d + 0.5)
    kx1, ky1 = math.floor(bounds[2] / d + 0.5), math.floor(bounds[3] / d + 0.5)
    return kx0, ky0, kx1 - kx0 + 1, ky1 - ky0 + 1


def cell_counts(points: np.ndarray, d: float, bounds, source: str = ""):
    """Each point's cell on the lattice of `bounds` at `d`, and the count per cell:
    (kx0, ky0, nx, ny, cell index per point, count per cell)."""
    kx0, ky0, nx, ny = lattice_range(bounds, d, source)
    ix = np.clip(np.floor(points[:, 0] / d + 0.5).astype(np.int64) - kx0, 0, nx - 1)
    iy = np.clip(np.floor(points[:, 1] / d + 0.5).astype(np.int64) - ky0, 0, ny - 1)
    cell = iy * nx + ix
    return kx0, ky0, nx, ny, cell, np.bincount(cell, minlength=nx * ny)


GAP_NEIGHBOURS = 6  # of the 8 around an empty cell, at least this many occupied: a sampling gap, not a hole
GAP_PASSES = 3
GAP_MIN_EXPECTED = 0.005  # fill only when chance gaps are expected in more than this share of the surface


def points_per_cell(count: np.ndarray) -> float:
    """λ, the mean number of points a cell of the surface receives, from the occupied cells' counts: for points
    scattered at random a cell's count is Poisson(λ), and the occupied ones average λ / (1 - e^-λ)."""
    occ = count[count > 0]
    if occ.size == 0:
        return 0.0
    m = float(occ.mean())
    if m <= 1.0:
        return 0.0  # every occupied cell holds one point: no sign of the density, treat as very sparse
    lam = m
    for _ in range(100):  # fixed point of λ = m (1 - e^-λ), which contracts for m > 1
        nxt = m * (1.0 - math.exp(-lam))
        if abs(nxt - lam) < 1e-9:
            break
        lam = nxt
    return lam


_NEIGHBOURS = [(dy, dx) for dy in (0, 1, 2) for dx in (0, 1, 2) if (dy, dx) != (1, 1)]  # offsets in a padded grid


def sampling_gaps(occupied: np.ndarray) -> np.ndarray:
    """The empty cells with at least GAP_NEIGHBOURS of their 8 neighbours occupied."""
    ny, nx = occupied.shape
    o = np.pad(occupied, 1, constant_values=False)
    n_occ = sum(o[dy:dy + ny, dx:dx + nx].astype(np.int32) for dy, dx in _NEIGHBOURS)
    return ~occupied & (n_occ >= GAP_NEIGHBOURS)


def scattered_at_random(count: np.ndarray, lam: float | None = None) -> bool:
    """Do the occupied cells' counts look like points scattered at random (so an empty cell among them can be
    chance)? Random points give zero-truncated Poisson counts, variance m (1 + λ - m) for mean m; a regular
    lattice (a stereo camera's pixel grid, a perforated plate sampled on a grid) gives nearly equal counts, and
    every empty cell in it is a real gap in the surface."""
    occ = count[count > 0].astype(float)
    if occ.size < 16:
        return False
    m = float(occ.mean())
    lam = points_per_cell(count) if lam is None else lam
    expected_var = m * (1.0 + lam - m)
    return lam > 0 and expected_var > 0 and float(occ.var()) >= 0.5 * expected_var


def chance_gaps(count: np.ndarray, min_count: int) -> tuple[np.ndarray, bool]:
    """The empty cells nearly surrounded by surface, and whether they are sampling gaps to fill: only in a cloud
    scattered at random (`scattered_at_random`) and sparse enough that chance leaves more than GAP_MIN_EXPECTED of
    its cells empty (e^-λ). Otherwise they are real: a hole, or a cloud sparser than the cells in a regular way."""
    gaps = sampling_gaps(count >= min_count)
    if not gaps.any():
        return gaps, False
    lam = points_per_cell(count)
    return gaps, scattered_at_random(count, lam) and math.exp(-lam) >= GAP_MIN_EXPECTED


def fill_sampling_gaps(height: np.ndarray, count: np.ndarray, min_count: int) -> int:
    """Give the chance gaps of a sparse random cloud (`chance_gaps`) the median height of their occupied
    neighbours (in place); returns how many were filled. Points land in cells by chance, so at λ points per cell a
    share e^-λ of the surface comes out empty: holes the part does not have, which would count as air-permeable
    (the paper's mislabelling). A real hole two or more cells wide is never filled: a cell of it has at most 5
    occupied neighbours. A one-cell hole in a random cloud this sparse is, which such a cloud cannot tell from
    chance; in a regular lattice nothing is filled."""
    gap, fill = chance_gaps(count, min_count)
    if not fill:
        return 0
    filled = 0
    ny, nx = count.shape
    for _ in range(GAP_PASSES):
        if not gap.any():
            break
        occ = count >= min_count
        h = np.pad(np.where(occ, height, np.nan), 1, constant_values=np.nan)
        stack = np.stack([h[dy:dy + ny, dx:dx + nx][gap] for dy, dx in _NEIGHBOURS])
        height[gap] = np.nanmedian(stack, axis=0)
        count[gap] = min_count
        filled += int(gap.sum())
        gap = sampling_gaps(count >= min_count)
    return filled


def gap_report(points: np.ndarray) -> tuple[float, bool]:
    """(the empty cells nearly surrounded by points, as a share of the cells with points; whether the builder
    fills them) for a cloud on the default grid: what loading a cloud warns about."""
    p = GridParams()
    _, _, nx, ny, _, count = cell_counts(points, p.d_grid_mm, point_bounds(points))  # the counts only: no heights needed
    count = count.reshape(ny, nx)
    gaps, fill = chance_gaps(count, p.min_count)
    return float(gaps.sum()) / max(int((count >= p.min_count).sum()), 1), fill
