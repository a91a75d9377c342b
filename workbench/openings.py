"""Openings under the gripper: holes through the part versus the uncovered margin where the part ends.

The paper's coverage criterion (over ~90 % of the porous membrane covered, section 2.1) is about a part that ends
inside the porous area: the granulate still seals around its edge. A hole *through* the part is a leak straight
into the porous area (3.3.1: influences "located under the porous area ... appear to be significantly more
influential"; 3.1: parts with very low C reached only 0-0.05 bar). So the open cells of the height grid are told
apart: an open region that reaches the outside of the part's footprint (through open cells) is **margin**; one
enclosed by the part's surface is a **hole** (a hole, slot or ring gap).

On a mesh the holes' area comes from the part's top-face outline (the union of its upward faces' projections,
shapely), intersected with the porous disc: a 1 mm grid loses a ring of cells at every hole wall (18 % read for
23 % true on a plate of 10 mm holes). `source` says which was used.

Noise floor: an enclosed region counts as a hole only when its area under the porous area reaches
`NOISE_FLOOR_CELLS` cells of the grid (2 mm² on the 1 mm grid). One isolated open cell is what the grid itself can
make without a hole (a point cloud's sampling gap on a regular pattern, a seam between facets); two adjacent open
cells are not. A real hole below the floor (under about 1.6 mm across) is not told from noise and is left to the
10 % rule with the margin.
"""

from __future__ import annotations

import math

import numpy as np

from .grid import place_mask, reaches_outside

NOISE_FLOOR_CELLS = 2
# at most this many upward faces near the gripper for the exact outline; a bigger mesh uses the grid (the union
# takes ~0.1 s per 1000 faces on one core)
MAX_OUTLINE_FACES = 20_000


def noise_floor_mm2(d_grid_mm: float) -> float:
    return NOISE_FLOOR_CELLS * d_grid_mm**2


def masks(grid, gripper) -> tuple[object, np.ndarray, np.ndarray]:
    """(cut, holes, margin): the grid cut at the gripper diameter and its open cells inside the disc told apart.

    Enclosure is decided on the whole grid (the part's footprint), not on the cut, so a hole crossing the gripper
    rim is still a hole; cells of the cut beyond the grid are outside the part."""
    open_full = grid.permeable
    enclosed_full = open_full & ~reaches_outside(open_full)
    cut = grid.cut(gripper.diameter_mm)
    enclosed = place_mask(enclosed_full, grid, cut)
    inside = cut.inside_mask
    holes = enclosed & cut.permeable & inside
    margin = cut.permeable & inside & ~holes
    return cut, holes, margin


def _region(area_mm2: float, holes_mm2: float, margin_mm2: float) -> dict:
    return {"area_mm2": area_mm2, "holes_mm2": holes_mm2, "margin_mm2": margin_mm2,
            "holes_fraction": holes_mm2 / area_mm2 if area_mm2 else 0.0,
            "margin_fraction": margin_mm2 / area_mm2 if area_mm2 else 0.0}


def measure(grid, gripper, geom=None) -> dict:
    """Holes and margin under the porous area and under the rest of the disc (the cushion ring), in mm² and as
    fractions of each region; exact hole areas from the mesh outline when `geom` is a mesh the grid was built from.

    Keys: source ("grid" | "mesh outline"; `outline_skipped` says why a mesh got grid areas), d_grid_mm, noise_floor_mm2, porous / rest (area_mm2, holes_mm2,
    margin_mm2, holes_fraction, margin_fraction), n_holes (holes under the porous area above the floor),
    holes_below_floor_mm2, grid_holes_fraction_porous (the grid's cells of those holes / the porous cells: what
    the 10 % rule leaves to the hole rule)."""
    from scipy import ndimage

    cut, holes, margin = masks(grid, gripper)
    d2 = cut.d_grid_mm**2
    floor = noise_floor_mm2(cut.d_grid_mm)
    centre = cut.reference_centre_mm()
    r = cut.radius_mm(centre)
    inside = cut.inside_mask
    porous = inside & (r <= gripper.porous_diameter_mm / 2 + 1e-9)
    rest = inside & ~porous
    labels, n = ndimage.label(holes)
    per_hole = ndimage.sum(porous, labels, np.arange(1, n + 1)) * d2 if n else np.zeros(0)
    real = np.flatnonzero(per_hole >= floor) + 1
    real_cells = np.isin(labels, real)
    out = {
        "source": "grid", "d_grid_mm": cut.d_grid_mm, "noise_floor_mm2": floor,
        "porous": _region(porous.sum() * d2, (holes & porous).sum() * d2, (margin & porous).sum() * d2),
        "rest": _region(rest.sum() * d2, (holes & rest).sum() * d2, (margin & rest).sum() * d2),
        "n_holes": int(len(real)),
        "holes_below_floor_mm2": float((holes & porous & ~real_cells).sum() * d2),
        "grid_holes_fraction_porous": float((real_cells & porous).sum() / porous.sum()) if porous.any() else 0.0,
    }
    if geom is not None and getattr(geom, "faces", None) is not None:
        exact = outline_openings(geom, centre, gripper.porous_diameter_mm, gripper.diameter_mm, floor)
        if exact is not None:
            out.update(exact)
        else:
            out["outline_skipped"] = f"over {MAX_OUTLINE_FACES} upward faces under the gripper: grid areas"
    elif geom is not None and n:
        # a point cloud cannot tell a hole from a patch the scan did not see: its enclosed openings are unknown
        # (the gate then asks for a rescan or a test pull instead of calling the part leaky, docs/scans.md)
        from .clouds import scan_hint

        out["unseen"] = True
        out["scan_hint"] = scan_hint(cut, gripper.porous_diameter_mm) or "scan the part again"
    for key in ("porous", "rest"):
        out[key] = {k: float(v) for k, v in out[key].items()}
    return out


def _disc(centre, diameter_mm: float):
    import shapely

    return shapely.Point(float(centre[0]), float(centre[1])).buffer(diameter_mm / 2, quad_segs=256)


def top_outline(geom, centre, reach_mm: float):
    """The union of the mesh's upward faces projected on x-y, near `centre` (within reach_mm); None when there
    are too many faces to unite quickly."""
    import shapely

    v, f = geom.vertices, geom.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    norm = np.linalg.norm(n, axis=1)
    up = n[:, 2] > 1e-3 * np.maximum(norm, 1e-300)  # facing the gripper; walls (n_z ~ 0) cover nothing
    tri = v[f[up]][:, :, :2]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    c = np.asarray(centre, float)
    near = np.all(hi >= c - reach_mm, axis=1) & np.all(lo <= c + reach_mm, axis=1)
    tri = tri[near]
    if len(tri) > MAX_OUTLINE_FACES:
        return None
    if len(tri) == 0:
        return shapely.Polygon()
    polys = shapely.polygons(np.concatenate([tri, tri[:, :1]], axis=1))
    polys = polys[shapely.area(polys) > 0]
    return shapely.make_valid(shapely.union_all(polys))


def outline_openings(geom, centre, porous_diameter_mm: float, diameter_mm: float, floor_mm2: float) -> dict | None:
    """The exact areas of `measure` from the mesh's top-face outline, or None (too big a mesh)."""
    import shapely

    top = top_outline(geom, centre, diameter_mm / 2 + 1.0)
    if top is None:
        return None
    disc, porous = _disc(centre, diameter_mm), _disc(centre, porous_diameter_mm)
    rings = [shapely.Polygon(ring) for poly in getattr(top, "geoms", [top]) if poly.geom_type == "Polygon"
             for ring in poly.interiors]
    # enclosed = inside the outline's outer boundaries, not covered; an island in a ring gap is covered again
    enclosed = shapely.difference(shapely.union_all(rings), top) if rings else shapely.Polygon()
    open_disc = shapely.difference(disc, top)
    margin = shapely.difference(open_disc, enclosed)
    hole_parts = [shapely.intersection(g, porous) for g in getattr(enclosed, "geoms", [enclosed])]
    real = [h.area for h in hole_parts if h.area >= floor_mm2]
    rest = shapely.difference(disc, porous)
    holes_porous = float(sum(real))
    return {
        "source": "mesh outline",
        "porous": _region(porous.area, holes_porous, shapely.intersection(margin, porous).area),
        "rest": _region(rest.area, shapely.intersection(enclosed, rest).area, shapely.intersection(margin, rest).area),
        "n_holes": len(real),
        "holes_below_floor_mm2": float(sum(h.area for h in hole_parts if h.area < floor_mm2)),
    }


def summary(op: dict) -> str:
    """One line: holes and margin under the porous area and under the rest of the disc (the cushion ring)."""
    def part(r):
        return (f"holes {r['holes_mm2']:.0f} mm² ({r['holes_fraction']:.1%}), "
                f"margin {r['margin_mm2']:.0f} mm² ({r['margin_fraction']:.1%})")

    return (f"porous area: {part(op['porous'])}; rest of the disc: {part(op['rest'])}; "
            f"{op['n_holes']} hole(s) under the porous area (areas from the {op['source']})")


def hole_diameter_mm(area_mm2: float) -> float:
    """The diameter of a round hole of this area (for messages)."""
    return math.sqrt(4 * area_mm2 / math.pi)


_memo: dict = {}
_MEMO_SIZE = 64


def cached(grid, gripper, geom=None) -> dict:
    """`measure`, remembered per part and gripper size: every method of one assessment gates on the same answer,
    and the mesh outline is the slow part."""
    src = grid.meta.get("source_hash")
    if not src:
        return measure(grid, gripper, geom)
    key = (src, grid.d_grid_mm, grid.shape, tuple(np.round(grid.origin_mm, 9)), gripper.diameter_mm,
           gripper.porous_diameter_mm, getattr(geom, "content_hash", None) if geom is not None and geom.is_mesh else None,
           geom is not None and not geom.is_mesh)
    if key not in _memo:
        if len(_memo) >= _MEMO_SIZE:
            _memo.pop(next(iter(_memo)))
        _memo[key] = measure(grid, gripper, geom)
    return _memo[key]


def holes_grid(grid):
    """A grid on the same lattice whose permeable cells are `grid`'s holes (enclosed open regions of at least the
    noise floor in all): per-position hole counts in `placement` run on it as Eq. 2 runs on the part."""
    from scipy import ndimage

    from .grid import HeightGrid

    open_ = grid.permeable
    enclosed = open_ & ~reaches_outside(open_)
    labels, n = ndimage.label(enclosed)
    if n:
        sizes = ndimage.sum(enclosed, labels, np.arange(1, n + 1)) * grid.d_grid_mm**2
        enclosed = np.isin(labels, np.flatnonzero(sizes >= noise_floor_mm2(grid.d_grid_mm)) + 1)
    return HeightGrid(np.where(enclosed, np.nan, 0.0), np.where(enclosed, 0, 1).astype(np.int32), grid.d_grid_mm,
                      np.asarray(grid.origin_mm, float), 1, grid.inside, {})


def at_position(holes_fraction: float, gripper, d_grid_mm: float) -> dict:
    """The openings `leak.gate` reads, for one gripper position from its holes' share of the porous area (grid):
    what `measure` gives for a part, without the per-hole floor (whole holes are floored in `holes_grid`)."""
    area = math.pi * gripper.porous_diameter_mm**2 / 4
    holes_mm2 = float(holes_fraction) * area
    floor = noise_floor_mm2(d_grid_mm)
    return {"source": "grid", "d_grid_mm": d_grid_mm, "noise_floor_mm2": floor,
            "porous": {"area_mm2": area, "holes_mm2": holes_mm2, "holes_fraction": float(holes_fraction)},
            "n_holes": int(holes_mm2 >= floor), "grid_holes_fraction_porous": float(holes_fraction)}
