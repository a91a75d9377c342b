"""Watertight solids from vectorised numpy: height fields over a rectangle, solids of revolution, hulls, and the
two booleans (union with a pedestal, difference for pits) done by manifold3d. Every builder is deterministic: the
same parameters give the same vertices in the same order, hence the same STL bytes."""

from __future__ import annotations

import numpy as np
import trimesh

CIRCLE_SECTIONS = 256  # segments of a full circle: ~1.2 mm chords on a 100 mm radius


def _mesh(vertices, faces) -> trimesh.Trimesh:
    return trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)


def heightfield_solid(x_mm, y_mm, z_top_mm, z_bottom_mm: float = 0.0) -> trimesh.Trimesh:
    """A closed solid whose top is the height field z_top (ny, nx) over the rectangle spanned by the increasing
    samples x (nx) and y (ny), with vertical side walls and a flat bottom at z_bottom."""
    x, y = np.asarray(x_mm, float), np.asarray(y_mm, float)
    z = np.asarray(z_top_mm, float)
    nx, ny = len(x), len(y)
    if z.shape != (ny, nx):
        raise ValueError("z_top must have shape (len(y), len(x))")
    if np.any(z <= z_bottom_mm):
        raise ValueError("the top must lie above the bottom everywhere")
    X, Y = np.meshgrid(x, y)
    top = np.column_stack([X.ravel(), Y.ravel(), z.ravel()])
    idx = np.arange(nx * ny).reshape(ny, nx)
    v00, v10 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    v01, v11 = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    top_faces = np.concatenate([np.column_stack([v00, v10, v11]), np.column_stack([v00, v11, v01])])
    # boundary loop, counter-clockwise seen from above
    ring = np.concatenate([idx[0, :], idx[1:, -1], idx[-1, -2::-1], idx[-2:0:-1, 0]])
    nr = len(ring)
    bottom = top[ring].copy()
    bottom[:, 2] = z_bottom_mm
    centre = np.array([[x.mean(), y.mean(), z_bottom_mm]])
    b0 = nx * ny
    c = b0 + nr
    a, b = ring, np.roll(ring, -1)
    ab, bb = b0 + np.arange(nr), b0 + np.roll(np.arange(nr), -1)
    walls = np.concatenate([np.column_stack([a, ab, bb]), np.column_stack([a, bb, b])])
    fan = np.column_stack([np.full(nr, c), bb, ab])
    return _mesh(np.vstack([top, bottom, centre]), np.vstack([top_faces, walls, fan]))


def profile_solid(x_mm, z_mm, length_mm: float, z_bottom_mm: float = 0.0) -> trimesh.Trimesh:
    """A profile z(x) extruded along y over [-length/2, length/2] (prisms, troughs, corrugations)."""
    z = np.asarray(z_mm, float)
    y = np.array([-length_mm / 2, length_mm / 2])
    return heightfield_solid(x_mm, y, np.vstack([z, z]), z_bottom_mm)


def revolved_solid(r_mm, z_mm, z_bottom_mm: float = 0.0, sections: int = CIRCLE_SECTIONS,
                   phase_rad: float = 0.0) -> trimesh.Trimesh:
    """A closed solid of revolution about the z axis: top profile z(r) for r from 0 (the axis) outwards, a
    vertical wall at the last radius and a flat bottom."""
    r, z = np.asarray(r_mm, float), np.asarray(z_mm, float)
    if r[0] != 0 or np.any(np.diff(r) <= 0):
        raise ValueError("r must start at 0 and increase")
    if np.any(z <= z_bottom_mm):
        raise ValueError("the top must lie above the bottom everywhere")
    t = phase_rad + np.arange(sections) * (2 * np.pi / sections)
    ct, st = np.cos(t), np.sin(t)
    nr = len(r) - 1  # rings outside the apex
    ring_xyz = np.stack([r[1:, None] * ct, r[1:, None] * st, np.broadcast_to(z[1:, None], (nr, sections))], -1)
    verts = [np.array([[0.0, 0.0, z[0]]]), ring_xyz.reshape(-1, 3)]
    ring = lambda i: 1 + i * sections + np.arange(sections)  # noqa: E731
    nxt = lambda a: np.roll(a, -1)  # noqa: E731
    faces = [np.column_stack([np.zeros(sections, np.int64), ring(0), nxt(ring(0))])]
    for i in range(nr - 1):
        a, b = ring(i), ring(i + 1)
        faces += [np.column_stack([a, b, nxt(b)]), np.column_stack([a, nxt(b), nxt(a)])]
    outer = ring(nr - 1)
    b0 = 1 + nr * sections
    bottom = np.column_stack([r[-1] * ct, r[-1] * st, np.full(sections, z_bottom_mm)])
    bring = b0 + np.arange(sections)
    centre = b0 + sections
    verts += [bottom, np.array([[0.0, 0.0, z_bottom_mm]])]
    faces += [np.column_stack([outer, bring, nxt(bring)]), np.column_stack([outer, nxt(bring), nxt(outer)]),
              np.column_stack([np.full(sections, centre), nxt(bring), bring])]
    return _mesh(np.vstack(verts), np.vstack(faces))


def mirror_z(mesh: trimesh.Trimesh, z_sum_mm: float) -> trimesh.Trimesh:
    """z -> z_sum - z (trimesh flips the winding with it, so the solid stays outward-oriented)."""
    t = np.eye(4)
    t[2, 2], t[2, 3] = -1.0, z_sum_mm
    mesh.apply_transform(t)
    return mesh


RINGS = 16  # rings of a flat or conical revolved top: keeps its triangles short (cheap to rasterise)


def hull(points_mm) -> trimesh.Trimesh:
    """The convex hull of a few exact corner points (pyramids, tetrahedra, cones)."""
    return trimesh.convex.convex_hull(np.asarray(points_mm, float))


def box(size_x_mm, size_y_mm, z0_mm, z1_mm) -> trimesh.Trimesh:
    m = trimesh.creation.box((size_x_mm, size_y_mm, z1_mm - z0_mm))
    m.apply_translation((0.0, 0.0, (z0_mm + z1_mm) / 2))
    return m


def block(size_x_mm, size_y_mm, z0_mm, z1_mm, cell_mm: float = 10.0) -> trimesh.Trimesh:
    """A box whose top is split into cells of about cell_mm: the base of a boolean cut. A boolean keeps the faces
    it does not cut, so the cut top is triangulated within cells, never into plate-long slivers (which would
    make rasterising the mesh slow: a triangle costs as much as its bounding box)."""
    x = np.linspace(-size_x_mm / 2, size_x_mm / 2, int(np.ceil(size_x_mm / cell_mm)) + 1)
    y = np.linspace(-size_y_mm / 2, size_y_mm / 2, int(np.ceil(size_y_mm / cell_mm)) + 1)
    return heightfield_solid(x, y, np.full((len(y), len(x)), float(z1_mm)), z0_mm)


def cylinder_z(radius_mm, z0_mm, z1_mm, sections: int = CIRCLE_SECTIONS, xy_mm=(0.0, 0.0)) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=radius_mm, height=z1_mm - z0_mm, sections=sections)
    m.apply_translation((xy_mm[0], xy_mm[1], (z0_mm + z1_mm) / 2))
    return m


# Every solid built here is a closed, outward-oriented volume by construction (tests check the results), so the
# booleans skip trimesh's costly is_volume check of their inputs. manifold3d works in float32.
def union(meshes) -> trimesh.Trimesh:
    return trimesh.boolean.union(list(meshes), engine="manifold", check_volume=False)


def difference(base, cutters) -> trimesh.Trimesh:
    return trimesh.boolean.difference([base, *cutters], engine="manifold", check_volume=False)


def on_pedestal(part, diameter_mm: float, height_mm: float, overlap_mm: float = 2.0):
    """Stand the part on a round column, fused into one solid: the column's top lies inside the part, so no
    upward face is hidden under it (the `sampled` grid builder samples every upward face). `part` may be a list
    of solids to fuse with it in the same union."""
    parts = list(part) if isinstance(part, list) else [part]
    z0 = min(float(p.bounds[0, 2]) for p in parts)
    moved = []
    for p in parts:
        p = p.copy()
        p.apply_translation((0.0, 0.0, height_mm - z0))
        moved.append(p)
    column = cylinder_z(diameter_mm / 2, 0.0, height_mm + overlap_mm, sections=64)
    return union([*moved, column])


def tidy(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge duplicate vertices and drop degenerate faces, keeping the result deterministic."""
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    return mesh
