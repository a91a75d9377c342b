"""Point clouds from cameras and scanners: the surface the gripper meets, recentring, outliers and coverage.

A stereo camera above the part sees only its top, which is what the grid builders expect. A 3D scanner (or a
cloud merged from several views, or trimesh's all-round surface sampling) also holds the part's walls and
underside; gridded as it is, those points pull each cell's height quantile down (a 92 mm box read C 0.065 from
such a cloud and 0.190 from its STL). `top_surface` keeps, per cell, the points within a band below the highest
one: what the membrane meets when it comes down from +z. The band is wider than the height change across one
cell of a 60° slope, so sloped tops are kept whole while walls and the underside are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TOP_BAND_MM = 2.0  # at least this far below a neighbour above it, a point is hidden (noise is far less)
FINE_MIN_MM, FINE_MAX_MM = 0.25, 1.0  # the neighbourhood's cell, chosen by the cloud's density
ALL_ROUND_SHARE = 0.10  # more points than this below their cell's band: the cloud covers more than the top
RECENTRE_MM = 1.0e5  # a coordinate beyond 100 m from the origin: georeferenced (photogrammetry), not a part frame


def _fine_cell_mm(points: np.ndarray) -> float:
    """The neighbourhood's cell: small enough to follow the surface, large enough that a 3 x 3 block of them
    holds about 8 points of the top surface (so a point under it has one above it but for e^-8 of the time).
    The top's density is that of the points near the top of their 1 mm cells: the walls and underside of an
    all-round cloud must not count."""
    k = np.floor(points[:, :2]).astype(np.int64)
    k -= k.min(axis=0)
    cell = k[:, 1] * (int(k[:, 0].max()) + 1) + k[:, 0]
    _, inv = np.unique(cell, return_inverse=True)
    top = np.full(int(inv.max()) + 1, -np.inf)
    np.maximum.at(top, inv, points[:, 2])
    near_top = int(np.sum(points[:, 2] >= top[inv] - TOP_BAND_MM))
    per_mm2 = near_top / len(top)
    return float(np.clip(np.sqrt(8.0 / (9.0 * per_mm2)), FINE_MIN_MM, FINE_MAX_MM))


def _neighbourhood_top(points: np.ndarray, cell_mm: float) -> np.ndarray:
    """Per point, the highest z within its cell of `cell_mm` and the 8 around it."""
    k = np.floor(points[:, :2] / cell_mm).astype(np.int64)
    k -= k.min(axis=0) - 1  # a margin of one cell for the neighbours
    nx, ny = int(k[:, 0].max()) + 2, int(k[:, 1].max()) + 2
    top = np.full(nx * ny, -np.inf)
    np.maximum.at(top, k[:, 1] * nx + k[:, 0], points[:, 2])
    top = top.reshape(ny, nx)
    block = top.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                np.maximum(block[1:-1, 1:-1], top[1 + dy:ny - 1 + dy, 1 + dx:nx - 1 + dx], out=block[1:-1, 1:-1])
    return block[k[:, 1], k[:, 0]]


def _hidden_from_above(points: np.ndarray) -> np.ndarray:
    """The points with another point more than the band above them nearby: under the top surface, as a wall, the
    underside or a face hidden inside the part is when seen from +z."""
    cell = _fine_cell_mm(points)
    # the band follows a 60° slope across the neighbourhood's diagonal, so a sloped top is kept whole
    band = max(TOP_BAND_MM, 1.5 * np.sqrt(2.0) * cell * np.tan(np.radians(60.0)))
    return points[:, 2] < _neighbourhood_top(points, cell) - band


def below_top_share(points: np.ndarray) -> float:
    """The share of points hidden from above (`_hidden_from_above`)."""
    return float(np.mean(_hidden_from_above(points))) if len(points) else 0.0


def covers_more_than_top(points: np.ndarray) -> bool:
    """A cloud seen all round (walls, underside) rather than from above."""
    return below_top_share(points) > ALL_ROUND_SHARE


def top_surface(points: np.ndarray) -> np.ndarray:
    """The points the gripper coming down from +z meets: none with another point well above it nearby."""
    return points[~_hidden_from_above(points)]


def recentre(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(points, offset): a georeferenced cloud (coordinates like 665187, 5648349 m) moved near the origin by a
    whole-millimetre offset, in float64, before anything rounds it; a cloud already near the origin is returned
    as it is with a zero offset. Whole millimetres keep the grid's lattice where it was relative to the part, so
    the recentred cloud grids exactly as a copy moved by hand."""
    p = np.asarray(points, dtype=np.float64)
    lo = p.min(axis=0)
    if np.abs(p).max() < RECENTRE_MM:
        return p, np.zeros(3)
    offset = np.floor(lo)
    offset[np.abs(lo) < RECENTRE_MM] = 0.0
    return p - offset, offset


def remove_outliers(points: np.ndarray, neighbours: int = 16, std_ratio: float = 3.0) -> tuple[np.ndarray, int]:
    """Statistical outlier removal (as PCL and open3d define it): a point whose mean distance to its
    `neighbours` nearest points exceeds the cloud's mean of that distance by `std_ratio` standard deviations is
    a stray reflection, not surface. Returns (kept points, how many were removed)."""
    from scipy.spatial import cKDTree

    n = len(points)
    if n <= neighbours:
        return points, 0
    dist, _ = cKDTree(points).query(points, k=neighbours + 1, workers=-1)
    mean_d = dist[:, 1:].mean(axis=1)
    keep = mean_d <= mean_d.mean() + std_ratio * mean_d.std()
    return points[keep], int(n - keep.sum())


@dataclass(frozen=True)
class CloudReport:
    """What `prepare` did to a cloud, for the result's warnings and JSON."""

    surface: str  # "top" (points below the top surface dropped) or "all" (gridded as read)
    all_round: bool  # the cloud covered more than the top
    dropped_below_top: int
    outliers_removed: int
    offset_mm: tuple[float, float, float]

    def notes(self) -> list[str]:
        out = []
        if any(self.offset_mm):
            out.append("georeferenced coordinates: moved by "
                       + ", ".join(f"{-v:g}" for v in self.offset_mm) + " mm to the part's own frame")
        if self.surface == "top" and self.dropped_below_top:
            out.append(f"the cloud covers more than the top surface: kept the surface the gripper meets from "
                       f"above, {self.dropped_below_top} points of walls and underside left out (--surface all "
                       f"keeps them)")
        elif self.surface == "all" and self.all_round:
            out.append("the cloud covers more than the top surface and is gridded as it is (--surface all): "
                       "walls and underside lower the cells' heights")
        if self.outliers_removed:
            out.append(f"removed {self.outliers_removed} outlier points")
        return out


SURFACES = ("auto", "top", "all")


def prepare(points: np.ndarray, surface: str = "auto", outliers: bool = False) -> tuple[np.ndarray, CloudReport]:
    """A cloud as the grid builders want it: recentred when georeferenced, outliers removed when asked, and the
    top surface kept when it covers more than the top (`auto`) or always (`top`); `all` grids every point."""
    if surface not in SURFACES:
        raise ValueError(f"surface must be one of {', '.join(SURFACES)}")
    p, offset = recentre(points)
    removed = 0
    if outliers:
        p, removed = remove_outliers(p)
    all_round = covers_more_than_top(p)
    dropped = 0
    if surface == "top" or (surface == "auto" and all_round):
        kept = top_surface(p)
        dropped, p = len(p) - len(kept), kept
        surface = "top"
    else:
        surface = "all"
    return p, CloudReport(surface, all_round, int(dropped), removed, tuple(float(v) for v in offset))


def coverage(count: np.ndarray, inside: np.ndarray, min_count: int, unknown: np.ndarray | None = None) -> dict:
    """Cells seen by fewer samples than the threshold (the paper's sample threshold, 3.1.2), as a share of the
    cells of a disc (`inside`). For a cloud such a cell may be a hole or just unseen: "unknown"; given the
    `unknown` mask (`coverage_cells`), how many of the disc's cells are unseen inside the part's outline."""
    n = int(inside.sum())
    under = int(((count < min_count) & inside).sum())
    out = {"cells": n, "under_sampled": under, "share": under / n if n else 0.0, "min_count": int(min_count)}
    if unknown is not None:
        k = int((unknown & inside).sum())
        out.update(unknown=k, unknown_share=k / n if n else 0.0)
    return out


def coverage_summary(grid, diameter_mm: float, porous_diameter_mm: float, unknown: bool = False) -> dict:
    """Coverage of the gripper disc and of the porous area (under-sampled cells; for a scan, unknown ones), each
    over all of its cells as S_a_permeability counts them (the grid cut at its diameter: the disc beyond a small
    part counts, open); `unknown`: also the cells unseen inside the part, apart from the open ones beyond it."""
    out = {}
    for key, diameter in (("disc", diameter_mm), ("porous", porous_diameter_mm)):
        cut = grid.cut(diameter)
        cells = coverage_cells(grid, cut).unknown if unknown else None
        out[key] = coverage(cut.count, cut.inside_mask, grid.min_count, cells)
    return out


@dataclass(frozen=True)
class CoverageCells:
    """Each cell of a grid by what the scan saw of it against the sample threshold `min_count` (boolean masks of
    the grid's shape; exactly one is true per cell)."""

    count: np.ndarray  # samples per cell
    min_count: int
    seen: np.ndarray  # at least min_count samples
    thin: np.ndarray  # some samples, fewer than min_count: under-sampled
    unknown: np.ndarray  # no sample, enclosed by the part: a hole or a patch the scan missed (a cloud only)
    open: np.ndarray  # no sample, reaching beyond the part's outline (on a mesh: every empty cell)
    cloud: bool = True  # a scan (a mesh's empty cells are all known: none is unknown)


def coverage_cells(grid, shown=None, cloud: bool = True) -> CoverageCells:
    """The coverage of `grid`'s cells, on the grid `shown` of the same lattice (a cut or a display window; default
    `grid` itself). An empty cell is *unknown* when it is enclosed by the part (decided on the whole grid, as the
    openings are, so a gap crossing the window's edge stays enclosed), *open* when it reaches the outside of the
    footprint: a scan that saw the part all round its gap saw no part there but cannot say there is a hole."""
    from .grid import place_mask, reaches_outside

    shown = grid if shown is None else shown
    count, m = shown.count, int(grid.min_count)
    under = grid.count < m
    enclosed = under & ~reaches_outside(under) if cloud else np.zeros(grid.shape, bool)
    enclosed = place_mask(enclosed, grid, shown) if shown is not grid else enclosed
    empty = count == 0
    unknown = empty & enclosed
    return CoverageCells(count, m, count >= m, (count > 0) & (count < m), unknown, empty & ~unknown, cloud)


def scan_hint(grid, porous_diameter_mm: float) -> str:
    """Where to scan more: the part of the porous area where the unknown cells lie."""
    r = grid.radius_mm()
    under = (grid.count < grid.min_count) & (r <= porous_diameter_mm / 2)
    if not under.any():
        return ""
    inner = float(np.mean(r[under] <= porous_diameter_mm / 4))
    return "scan more of the centre" if inner >= 0.5 else "scan more of the porous area's rim"


class CloudWarning(UserWarning):
    """Something was done to a point cloud before gridding (top surface kept, recentred, outliers removed)."""


def prepare_geometry(geom, surface: str = "auto", outliers: bool = False):
    """`prepare` on a point cloud Geometry in place, after its pose is applied (the top is the side the gripper
    comes from): what was done becomes warnings (the loader returns them), and the content hash says how the
    cloud was prepared, so a grid of all its points is never served for its top surface. A mesh is unchanged."""
    import hashlib
    import warnings

    if geom.faces is not None:
        return geom
    pts, rep = prepare(geom.vertices, surface, outliers)
    geom.vertices = pts
    geom.meta["cloud"] = {"surface": rep.surface, "all_round": rep.all_round,
                          "dropped_below_top": rep.dropped_below_top, "outliers_removed": rep.outliers_removed,
                          "offset_mm": list(rep.offset_mm)}
    tag = f"surface={rep.surface}" + ("|outliers" if outliers else "")
    geom.content_hash = hashlib.sha256(f"{geom.content_hash}|{tag}".encode()).hexdigest()
    for note in rep.notes():
        warnings.warn(f"{geom.source}: {note}", CloudWarning, stacklevel=2)
    return geom
