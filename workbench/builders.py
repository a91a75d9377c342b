"""Height-grid builders, chosen by name (`GridParams.builder`) from a small registry filled through the
`workbench_register_grid_builders` hook.

Both builders see only what faces +z: a face whose normal points down or sideways (the bottom of a closed solid,
the underside of an overhang, a vertical wall) is never sampled, and `raster` keeps only the topmost surface at each
sample point, so neither a bottom face nor a hidden face inside an assembly pulls a cell's height down. A point
cloud is taken as seen from above (a stereo camera's view) and gridded as it is.
"""

from __future__ import annotations

import math

import numpy as np

from typing import TYPE_CHECKING

from .errors import GeometryError
from .grid import GridParams, HeightGrid
from .hookspecs import hookimpl
from .lattice import cell_counts, fill_sampling_gaps, lattice_range, point_bounds, points_per_cell

if TYPE_CHECKING:  # builders sit above geometry: a Geometry comes in, never made here
    from .geometry import Geometry

UP_EPS = 1e-9  # |n_z| / |n| below this: a vertical face


def _xy_bounds(geom: Geometry) -> list[float]:
    return point_bounds(geom.vertices)


def _upward_faces(geom: Geometry) -> np.ndarray:
    n = geom.face_normals()
    norm = np.linalg.norm(n, axis=1)
    return np.flatnonzero(n[:, 2] > UP_EPS * np.maximum(norm, 1e-300))


def _quantile_sorted(values_sorted: np.ndarray, starts: np.ndarray, counts: np.ndarray, q: float) -> np.ndarray:
    """Linear-interpolated quantile (numpy's default) of runs of an already sorted array."""
    pos = starts + q * (counts - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, starts + counts - 1)
    frac = pos - lo
    return values_sorted[lo] * (1 - frac) + values_sorted[hi] * frac


def grid_points(points: np.ndarray, params: GridParams, bounds=None, meta: dict | None = None) -> HeightGrid:
    """Steps II-III: each point to its nearest cell centre; per cell the count and the z_stat quantile of z."""
    d = params.d_grid_mm
    bounds = bounds or point_bounds(points)
    kx0, ky0, nx, ny, cell, count = cell_counts(points, d, bounds, (meta or {}).get("source", ""))
    order = np.lexsort((points[:, 2], cell))
    z_sorted = points[order, 2]
    occupied = np.flatnonzero(count)
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])[occupied]
    height = np.full(nx * ny, np.nan)
    height[occupied] = _quantile_sorted(z_sorted, starts, count[occupied], params.z_stat)
    height[count < params.min_count] = np.nan
    m = {"xy_bounds_mm": bounds, "params": params.key()}
    m.update(meta or {})
    return HeightGrid(height.reshape(ny, nx), count.reshape(ny, nx).astype(np.int32), d,
                      np.array([kx0 * d, ky0 * d], float), params.min_count, None, m)


def sample_surface(geom: Geometry, n_points: int, sampler: str = "uniform", seed: int = 0) -> np.ndarray:
    """Step I: points on the upward-facing surface, seeded and reproducible."""
    faces = geom.faces[_upward_faces(geom)]
    if len(faces) == 0:
        raise GeometryError(geom.source, "no face of the mesh faces the gripper (+z)")
    if sampler == "poisson":
        import open3d as o3d  # slow import: only here

        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(geom.vertices),
                                         o3d.utility.Vector3iVector(faces.astype(np.int32)))
        o3d.utility.random.seed(seed)
        pcd = mesh.sample_points_poisson_disk(n_points)
        return np.asarray(pcd.points)
    if sampler != "uniform":
        raise ValueError(f"unknown sampler {sampler!r}")
    tri = geom.vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    # Stratified uniform sampling: plain i.i.d. points leave ~e^-density cells empty by chance (9 false holes in a
    # 150 mm disc at 300,000 points), the mislabelling the paper warns of. Systematic sampling along the cumulative
    # area gives each triangle its share of points to within one, and a randomly shifted R2 low-discrepancy
    # sequence spreads them evenly inside it. Still uniform in expectation, seeded and reproducible.
    cum = np.cumsum(area)
    pos = (rng.random() + np.arange(n_points)) * (cum[-1] / n_points)
    idx = np.minimum(np.searchsorted(cum, pos, side="right"), len(faces) - 1)
    per_tri = np.bincount(idx, minlength=len(faces))
    j = np.arange(n_points) - np.repeat(np.cumsum(per_tri) - per_tri, per_tri)
    shift = rng.random((len(faces), 2))
    g = 1.32471795724474602596  # plastic number: R2 sequence
    u = np.mod(shift[idx, 0] + j / g, 1.0)
    v = np.mod(shift[idx, 1] + j / g**2, 1.0)
    flip = u + v > 1  # fold the unit square onto the triangle (area-preserving)
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    a, b, c = tri[idx, 0], tri[idx, 1], tri[idx, 2]
    return a + (b - a) * u[:, None] + (c - a) * v[:, None]


def build_sampled(geom: Geometry, params: GridParams, progress=None) -> HeightGrid:
    meta = {"builder": "sampled", "sampler": params.sampler, "n_points": params.n_points, "seed": params.seed,
            "source": geom.source}
    lattice_range(_xy_bounds(geom), params.d_grid_mm, geom.source)  # refuse absurd sizes before sampling
    if geom.is_mesh:
        pts = sample_surface(geom, params.n_points, params.sampler, params.seed)
    else:
        pts, meta["sampler"] = geom.vertices, "points"
    if progress:
        progress(1, 1, "gridded samples")
    grid = grid_points(pts, params, _xy_bounds(geom), meta)
    if not geom.is_mesh:
        grid.meta["points_per_cell"] = points_per_cell(grid.count)
        grid.meta["gaps_filled"] = fill_sampling_gaps(grid.height_mm, grid.count, grid.min_count)
    return grid


def build_raster(geom: Geometry, params: GridParams, progress=None, chunk_candidates: int = 4_000_000) -> HeightGrid:
    """Rasterise the upward-facing triangles at s x s points per cell, keeping the topmost surface at each point
    (a z-buffer); per cell the count of covered points and the z_stat quantile of their heights. Nothing is
    interpolated between triangles, so a hole stays a hole."""
    if not geom.is_mesh:
        return build_sampled(geom, params, progress)
    d, s = params.d_grid_mm, params.subsamples
    h = d / s
    bounds = _xy_bounds(geom)
    kx0, ky0, nx, ny = lattice_range(bounds, d, geom.source)
    mx_n, my_n = nx * s, ny * s
    # sub-point m of the global sub-lattice sits at (m + 0.5) h - d/2; this grid's first one is m = kx0 * s
    ox = kx0 * d - d / 2 + h / 2
    oy = ky0 * d - d / 2 + h / 2
    zbuf = np.full(mx_n * my_n, -np.inf)
    faces = geom.faces[_upward_faces(geom)]
    tri = geom.vertices[faces]
    if len(tri) == 0:
        raise GeometryError(geom.source, "no face of the mesh faces the gripper (+z)")
    x0 = np.ceil((tri[:, :, 0].min(axis=1) - ox) / h - 1e-9).astype(np.int64)
    x1 = np.floor((tri[:, :, 0].max(axis=1) - ox) / h + 1e-9).astype(np.int64)
    y0 = np.ceil((tri[:, :, 1].min(axis=1) - oy) / h - 1e-9).astype(np.int64)
    y1 = np.floor((tri[:, :, 1].max(axis=1) - oy) / h + 1e-9).astype(np.int64)
    x0, y0 = np.maximum(x0, 0), np.maximum(y0, 0)
    x1, y1 = np.minimum(x1, mx_n - 1), np.minimum(y1, my_n - 1)
    wx, wy = np.maximum(x1 - x0 + 1, 0), np.maximum(y1 - y0 + 1, 0)
    # per triangle: barycentric l1, l2 and the height as affine functions of (x, y), so that each candidate point
    # gathers 9 scalars instead of its triangle's 3 x 3 vertices
    ax, ay, bx, by, cx, cy = tri[:, 0, 0], tri[:, 0, 1], tri[:, 1, 0], tri[:, 1, 1], tri[:, 2, 0], tri[:, 2, 1]
    det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
    det = np.where(det == 0, np.inf, det)
    a1, b1 = (by - cy) / det, (cx - bx) / det
    a2, b2 = (cy - ay) / det, (ax - cx) / det
    c1, c2 = -(a1 * cx + b1 * cy), -(a2 * cx + b2 * cy)
    za, zb, zc = tri[:, 0, 2] - tri[:, 2, 2], tri[:, 1, 2] - tri[:, 2, 2], tri[:, 2, 2]
    coef = np.stack([a1, b1, c1, a2, b2, c2, za, zb, zc])  # (9, n_tri): rows repeat contiguously
    eps = -1e-9  # inclusive edges: a point on an edge shared by two triangles is covered by both

    def splat(mx, my, tt):
        px, py = ox + mx * h, oy + my * h
        k = coef[:, tt]
        l1 = k[0] * px + k[1] * py + k[2]
        l2 = k[3] * px + k[4] * py + k[5]
        ok = (l1 >= eps) & (l2 >= eps) & (1 - l1 - l2 >= eps)
        z = l1[ok] * k[6, ok] + l2[ok] * k[7, ok] + k[8, ok]
        np.maximum.at(zbuf, (my * mx_n + mx)[ok], z)

    # Compact triangles test every point of their bounding box; slivers (long and thin, common in CAD exports)
    # go by scanlines, so that they cost the points they cover, not their bounding box.
    ncand = wx * wy
    covered_est = 0.5 * np.abs(det) / (h * h) + wx + wy
    sliver = ncand > 4 * covered_est
    jobs = []
    for kind, mask, cost in (("bbox", ~sliver & (ncand > 0), ncand), ("scan", sliver & (ncand > 0), covered_est + wy)):
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            continue
        cum = np.cumsum(cost[idx])
        n = max(1, int(math.ceil(cum[-1] / chunk_candidates)))
        jobs += [(kind, sel) for sel in np.split(idx, np.searchsorted(cum, np.arange(1, n) * chunk_candidates)) if len(sel)]
    X, Y = tri[:, :, 0], tri[:, :, 1]
    for ci, (kind, sel) in enumerate(jobs):
        if kind == "bbox":
            nc = ncand[sel]
            local = np.arange(nc.sum()) - np.repeat(np.cumsum(nc) - nc, nc)
            wxs = np.repeat(wx[sel], nc)
            splat(np.repeat(x0[sel], nc) + local % wxs, np.repeat(y0[sel], nc) + local // wxs, np.repeat(sel, nc))
        else:
            nr = wy[sel]
            t = np.repeat(sel, nr)  # one entry per (triangle, row)
            my_row = np.repeat(y0[sel], nr) + (np.arange(nr.sum()) - np.repeat(np.cumsum(nr) - nr, nr))
            py_row = oy + my_row * h
            xlo = np.full(len(t), np.inf)
            xhi = np.full(len(t), -np.inf)
            for a, b in ((0, 1), (1, 2), (2, 0)):
                xa, ya, xb, yb = X[t, a], Y[t, a], X[t, b], Y[t, b]
                dy = yb - ya
                spans = (np.minimum(ya, yb) - 1e-9 <= py_row) & (py_row <= np.maximum(ya, yb) + 1e-9) & (dy != 0)
                with np.errstate(divide="ignore", invalid="ignore"):
                    u = np.clip((py_row - ya) / dy, 0.0, 1.0)
                xe = np.where(spans, xa + u * (xb - xa), np.nan)
                xlo, xhi = np.fmin(xlo, xe), np.fmax(xhi, xe)
            c0 = np.maximum(np.ceil((xlo - ox) / h - 1e-9), x0[t]).astype(np.int64)
            c1 = np.minimum(np.floor((xhi - ox) / h + 1e-9), x1[t]).astype(np.int64)
            w = np.where(np.isfinite(xlo) & np.isfinite(xhi), np.maximum(c1 - c0 + 1, 0), 0)
            local = np.arange(w.sum()) - np.repeat(np.cumsum(w) - w, w)
            splat(np.repeat(c0, w) + local, np.repeat(my_row, w), np.repeat(t, w))
        if progress:
            progress(ci + 1, len(jobs), "rasterising triangles")
    sub = zbuf.reshape(ny, s, nx, s).transpose(0, 2, 1, 3).reshape(ny * nx, s * s)
    covered = np.isfinite(sub)
    count = covered.sum(axis=1)
    sub_sorted = np.sort(np.where(covered, sub, np.inf), axis=1)  # covered heights first, ascending
    height = np.full(ny * nx, np.nan)
    occ = np.flatnonzero(count)
    flat = sub_sorted[occ].ravel()
    starts = np.arange(len(occ)) * (s * s)
    height[occ] = _quantile_sorted(flat, starts, count[occ], params.z_stat)
    height[count < params.min_count] = np.nan
    meta = {"builder": "raster", "subsamples": s, "xy_bounds_mm": bounds, "params": params.key()}
    return HeightGrid(height.reshape(ny, nx), count.reshape(ny, nx).astype(np.int32), d,
                      np.array([kx0 * d, ky0 * d], float), params.min_count, None, meta)


@hookimpl
def workbench_register_grid_builders(register):
    register("sampled", build_sampled)
    register("raster", build_raster)


def build(geom: Geometry, params: GridParams | None = None, progress=None) -> HeightGrid:
    """Build a grid with the builder named in the parameters."""
    from .plugins import get_manager

    params = params or GridParams()
    builders = get_manager().grid_builders()
    try:
        builder = builders[params.builder]
    except KeyError:
        raise GeometryError(geom.source, f"unknown grid builder {params.builder!r} "
                                         f"(registered: {', '.join(sorted(builders))})") from None
    grid = builder(geom, params, progress)
    grid.meta.setdefault("source_hash", geom.content_hash)
    return grid
