"""Parametric shape generators: generator(**params) -> trimesh.Trimesh, lengths in mm, +z towards the gripper,
the feature centred on the x-y origin.

Conventions every generator shares (the reasons are in docs/datasets.md):
- `base_mm`: a solid slab of this thickness under the lowest point of the feature, so every part is a thick
  printable solid whose bottom is flat at z = 0 (before a pedestal lifts it).
- "angle" of an edge, cone, pyramid is the included angle at the ridge/apex in a vertical section, so each face
  rises at (180 - angle) / 2 degrees from the horizontal (a 120 degree edge is a 30 degree roof).
- "convex" features rise out of nothing (the part ends where the feature ends); "concave" ones are cut into a
  block at least `min_width_mm` wide with a flat rim of `rim_mm` around the cut.
- `pedestal_height_mm` > 0 stands the part on a round column of `pedestal_diameter_mm`, fused into one solid.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import meshes as M

_SINE_SAMPLES_PER_PERIOD = 48


class Parts(list):
    """Solids a generator wants fused; fused once, together with the pedestal if there is one."""


def _pedestal(fn):
    """Add the pedestal keywords to a generator."""

    @functools.wraps(fn)
    def wrapper(pedestal_height_mm: float = 0.0, pedestal_diameter_mm: float = 50.0, **params):
        mesh = fn(**params)
        if pedestal_height_mm > 0:
            return M.on_pedestal(mesh, pedestal_diameter_mm, pedestal_height_mm)
        return M.union(mesh) if isinstance(mesh, Parts) else mesh

    return wrapper


def _slope(angle_deg: float) -> float:
    """tan of a face's rise from the horizontal for an included angle."""
    if not 0 < angle_deg < 180:
        raise ValueError("angle_deg must lie in (0, 180)")
    return math.tan(math.radians((180.0 - angle_deg) / 2))


def _form(form: str) -> str:
    if form not in ("convex", "concave"):
        raise ValueError("form must be 'convex' or 'concave'")
    return form


@_pedestal
def plate(width_mm: float = 200.0, depth_mm: float = 200.0, thickness_mm: float = 10.0):
    """A flat rectangular plate."""
    return M.box(width_mm, depth_mm, 0.0, thickness_mm)


@_pedestal
def disc(diameter_mm: float = 100.0, thickness_mm: float = 10.0):
    """A flat round plate."""
    r = np.linspace(0.0, diameter_mm / 2, M.RINGS + 1)
    return M.revolved_solid(r, np.full(len(r), float(thickness_mm)))


@_pedestal
def cuboid(side_mm: float = 100.0, height_mm: float = 30.0, depth_mm: float | None = None):
    """A block with a square (or side x depth) flat top."""
    return M.box(side_mm, side_mm if depth_mm is None else depth_mm, 0.0, height_mm)


@_pedestal
def tetrahedron(base_side_mm: float = 160.0, form: str = "convex", base_mm: float = 10.0,
                min_width_mm: float = 200.0, rim_mm: float = 20.0):
    """The trirectangular tetrahedron: a cube's corner, its three faces meeting at right angles at the apex, the
    body diagonal vertical (faces rise at atan(sqrt 2) = 54.7 degrees). Convex: the corner points up on a slab of
    its own triangle; concave: the same corner as a pit in a block."""
    _form(form)
    s = base_side_mm
    h = s / math.sqrt(6.0)  # apex height above the base triangle
    R = s / math.sqrt(3.0)  # circumradius of the base triangle
    ang = np.radians([90.0, 210.0, 330.0])
    tri = np.column_stack([R * np.cos(ang), R * np.sin(ang)])
    if form == "convex":
        pts = np.vstack([np.column_stack([tri, np.zeros(3)]), np.column_stack([tri, np.full(3, base_mm)]),
                         [[0.0, 0.0, base_mm + h]]])
        return M.hull(pts)
    width = max(min_width_mm, 2 * R + 2 * rim_mm)
    top = base_mm + h
    e = 2.0  # the cutter pokes through the top so the boolean never meets a coplanar face
    k = (h + e) / h
    cutter = M.hull(np.vstack([np.column_stack([tri * k, np.full(3, top + e)]), [[0.0, 0.0, base_mm]]]))
    return M.difference(M.block(width, width, 0.0, top), [cutter])


@_pedestal
def corrugated(period_mm: float = 30.0, height_mm: float | None = None, profile: str = "sine",
               width_mm: float = 200.0, depth_mm: float = 200.0, base_mm: float = 10.0):
    """Parallel waves along x (crests along y), one crest over the centre. `height_mm` is peak to trough
    (default: half the period). profile 'sine' (corrugated) or 'triangle' (edged corrugated)."""
    p = period_mm
    a = p / 2 if height_mm is None else height_mm
    half = width_mm / 2
    if profile == "sine":
        n = int(math.ceil(width_mm / p * _SINE_SAMPLES_PER_PERIOD))
        x = np.linspace(-half, half, n + 1)
        z = base_mm + a / 2 * (1 + np.cos(2 * np.pi * x / p))
    elif profile == "triangle":
        k = np.arange(math.ceil(-half / (p / 2)), math.floor(half / (p / 2)) + 1)
        x = np.unique(np.concatenate([[-half, half], k * p / 2]))
        phase = np.abs(((x / p) + 0.5) % 1.0 - 0.5)  # 0 at a crest, 0.5 at a trough
        z = base_mm + a * (1 - 2 * phase)
    else:
        raise ValueError("profile must be 'sine' or 'triangle'")
    return M.profile_solid(x, z, depth_mm)


@_pedestal
def beads(diameter_mm: float = 10.0, spacing: float = 0.0, width_mm: float = 200.0, thickness_mm: float = 10.0,
          chord_mm: float = 1.0):
    """Hemispherical beads on a square plate, on a square lattice of pitch diameter * (1 + spacing), one bead over
    the centre; only whole beads that fit on the plate. Facets of about chord_mm along the equator."""
    pitch = diameter_mm * (1 + spacing)
    r = diameter_mm / 2
    n = int(math.floor((width_mm / 2 - r) / pitch + 1e-9))
    k = np.arange(-n, n + 1) * pitch
    sections = 8 * max(4, int(math.ceil(math.pi * diameter_mm / chord_mm / 8)))
    phi = np.linspace(0.0, np.pi / 2, sections // 4 + 1)
    rr, zz = r * np.sin(phi), r * np.cos(phi)
    rr[0], rr[-1], zz[-1] = 0.0, r, 0.0
    # one hemisphere on a 1 mm foot sunk into the plate, so the union never meets a coplanar face; turned by half
    # a facet so touching beads (0 % spacing) meet facet to facet with a hair's gap (2 r (1 - cos(pi / n)),
    # 0.05 mm for 10 mm beads), never vertex to vertex, which would make the STL non-manifold
    unit = M.revolved_solid(rr, thickness_mm + zz, z_bottom_mm=thickness_mm - 1.0, sections=sections,
                            phase_rad=math.pi / sections)
    gx, gy = np.meshgrid(k, k)
    centres = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    # all beads as one mesh of disjoint (or touching) solids, then one union with the plate
    v = (unit.vertices[None, :, :] + centres[:, None, :]).reshape(-1, 3)
    f = (unit.faces[None, :, :] + (np.arange(len(centres)) * len(unit.vertices))[:, None, None]).reshape(-1, 3)
    return Parts([M.block(width_mm, width_mm, 0.0, thickness_mm), M._mesh(v, f)])


@_pedestal
def cylinder(diameter_mm: float = 150.0, form: str = "convex", length_mm: float = 200.0, base_mm: float = 10.0,
             min_width_mm: float = 200.0, rim_mm: float = 20.0, sections: int = 180):
    """A lying cylinder, axis along y. Convex: the upper half-cylinder on a slab of its width; concave: a
    half-cylinder trough in a block (a rim of rim_mm, at least min_width_mm wide)."""
    R = diameter_mm / 2
    phi = np.linspace(np.pi, 0.0, sections + 1)
    xc, zc = R * np.cos(phi), R * np.sin(phi)
    xc[0], xc[-1], xc[sections // 2] = -R, R, 0.0
    if _form(form) == "convex":
        return M.profile_solid(xc, base_mm + zc, length_mm)
    width = max(min_width_mm, diameter_mm + 2 * rim_mm)
    top = base_mm + R
    x = np.concatenate([[-width / 2], xc, [width / 2]])
    z = np.concatenate([[top], top - zc, [top]])
    return M.profile_solid(x, z, length_mm)


@_pedestal
def edge(angle_deg: float = 90.0, form: str = "convex", span_mm: float = 160.0, length_mm: float = 200.0,
         base_mm: float = 10.0, min_width_mm: float = 200.0, rim_mm: float = 20.0):
    """A straight edge along y: two planes meeting at angle_deg. Convex: a roof of width span_mm on a slab;
    concave: a V-groove of opening span_mm in a block."""
    h = span_mm / 2 * _slope(angle_deg)
    w = span_mm / 2
    if _form(form) == "convex":
        return M.profile_solid([-w, 0.0, w], [base_mm, base_mm + h, base_mm], length_mm)
    width = max(min_width_mm, span_mm + 2 * rim_mm)
    top = base_mm + h
    return M.profile_solid([-width / 2, -w, 0.0, w, width / 2], [top, top, base_mm, top, top], length_mm)


@_pedestal
def orb(diameter_mm: float = 150.0, form: str = "convex", base_mm: float = 10.0, min_width_mm: float = 200.0,
        rim_mm: float = 20.0, rings: int = 90):
    """A sphere's half. Convex: a hemisphere on a round slab of its diameter; concave: a hemispherical bowl in a
    square block."""
    R = diameter_mm / 2
    phi = np.linspace(0.0, np.pi / 2, rings + 1)  # polar angle from the top
    r, zc = R * np.sin(phi), R * np.cos(phi)
    r[0], r[-1], zc[-1] = 0.0, R, 0.0
    if _form(form) == "convex":
        return M.revolved_solid(r, base_mm + zc)
    width = max(min_width_mm, diameter_mm + 2 * rim_mm)
    top = base_mm + R
    e = 2.0
    # the cutter: the bowl's half-sphere with a short column above the rim, so it crosses the top face
    cutter = M.mirror_z(M.revolved_solid(r, e + zc, z_bottom_mm=0.0), top + e)  # the dome becomes a bowl
    return M.difference(M.block(width, width, 0.0, top), [cutter])


@_pedestal
def cone(angle_deg: float = 90.0, form: str = "convex", base_diameter_mm: float = 160.0, base_mm: float = 10.0,
         min_width_mm: float = 200.0, rim_mm: float = 20.0):
    """A right circular cone of opening angle angle_deg. Convex: on a round slab; concave: a conical pit (an
    inverse cone) in a square block."""
    R = base_diameter_mm / 2
    h = R * _slope(angle_deg)
    r = np.linspace(0.0, R, M.RINGS + 1)
    if _form(form) == "convex":
        return M.revolved_solid(r, base_mm + h * (1 - r / R))
    width = max(min_width_mm, base_diameter_mm + 2 * rim_mm)
    top = base_mm + h
    e = 2.0  # the cutter: the cone upside down with a short column above the rim, crossing the top face
    cutter = M.mirror_z(M.revolved_solid(r, e + h * (1 - r / R), z_bottom_mm=0.0), top + e)
    return M.difference(M.block(width, width, 0.0, top), [cutter])


@_pedestal
def pyramid(angle_deg: float = 90.0, form: str = "convex", base_side_mm: float = 160.0, base_mm: float = 10.0,
            min_width_mm: float = 200.0, rim_mm: float = 20.0):
    """A square pyramid whose opposite faces meet at angle_deg. Convex: on a square slab; concave: a pit."""
    w = base_side_mm / 2
    h = w * _slope(angle_deg)
    sq = np.array([[-w, -w], [w, -w], [w, w], [-w, w]])
    if _form(form) == "convex":
        pts = np.vstack([np.column_stack([sq, np.zeros(4)]), np.column_stack([sq, np.full(4, base_mm)]),
                         [[0.0, 0.0, base_mm + h]]])
        return M.hull(pts)
    width = max(min_width_mm, base_side_mm + 2 * rim_mm)
    top = base_mm + h
    e = 2.0
    cutter = M.hull(np.vstack([np.column_stack([sq * (h + e) / h, np.full(4, top + e)]), [[0.0, 0.0, base_mm]]]))
    return M.difference(M.block(width, width, 0.0, top), [cutter])


@_pedestal
def perforated_plate(hole_diameter_mm: float = 5.0, pitch_mm: float = 15.0, region: str = "under",
                     porous_diameter_mm: float = 95.0, gripper_diameter_mm: float = 150.0, width_mm: float = 200.0,
                     thickness_mm: float = 10.0):
    """A flat plate with round through-holes on a square lattice of pitch_mm, only under the porous area
    (region 'under': hole centres within the porous diameter) or only outside it but under the gripper
    ('outside': hole centres between the porous and the gripper diameter)."""
    r = hole_diameter_mm / 2
    n = int(math.floor(width_mm / 2 / pitch_mm))
    k = np.arange(-n, n + 1) * pitch_mm
    gx, gy = np.meshgrid(k, k)
    rad = np.hypot(gx, gy).ravel()
    if region == "under":
        keep = rad + r <= porous_diameter_mm / 2
    elif region == "outside":
        keep = (rad - r >= porous_diameter_mm / 2) & (rad + r <= gripper_diameter_mm / 2)
    else:
        raise ValueError("region must be 'under' or 'outside'")
    xy = np.column_stack([gx.ravel(), gy.ravel()])[keep]
    if len(xy) == 0:
        raise ValueError("no hole fits the region")
    unit = M.cylinder_z(r, -1.0, thickness_mm + 1.0, sections=48)
    v = (unit.vertices[None] + np.column_stack([xy, np.zeros(len(xy))])[:, None]).reshape(-1, 3)
    f = (unit.faces[None] + (np.arange(len(xy)) * len(unit.vertices))[:, None, None]).reshape(-1, 3)
    return M.difference(M.block(width_mm, width_mm, 0.0, thickness_mm), [M._mesh(v, f)])


@_pedestal
def step(height_mm: float = 20.0, radius_mm: float = 5.0, width_mm: float = 200.0, depth_mm: float = 200.0,
         base_mm: float = 10.0, samples: int = 32):
    """A straight step along y at x = 0: the half x < 0 higher by height_mm, its edge rounded with radius_mm."""
    if not 0 <= radius_mm <= height_mm:
        raise ValueError("radius_mm must lie in [0, height_mm]")
    hi, lo = base_mm + height_mm, base_mm
    half = width_mm / 2
    if radius_mm > 0:
        a = np.linspace(np.pi / 2, 0.0, samples + 1)
        xr, zr = -radius_mm + radius_mm * np.cos(a), hi - radius_mm + radius_mm * np.sin(a)
        xr[0], zr[0], xr[-1] = -radius_mm, hi, 0.0
    else:
        xr, zr = np.array([0.0]), np.array([hi])
    # the vertical wall below the round is a zero-width jump: two samples a hair apart keep x increasing
    x = np.concatenate([[-half], xr, [1e-3, half]])
    z = np.concatenate([[hi], zr, [lo, lo]])
    if radius_mm == height_mm:
        x, z = np.concatenate([[-half], xr, [half]]), np.concatenate([[hi], zr[:-1], [lo], [lo]])
    return M.profile_solid(x, z, depth_mm)


@_pedestal
def egg_crate(period_mm: float = 30.0, height_mm: float | None = None, width_mm: float = 200.0,
              base_mm: float = 10.0, samples_per_period: int = 32):
    """A 3D-structured surface: bumps and dimples z ~ cos(2 pi x / p) cos(2 pi y / p), peak to trough height_mm
    (default: half the period), a bump over the centre."""
    a = period_mm / 2 if height_mm is None else height_mm
    n = int(math.ceil(width_mm / period_mm * samples_per_period))
    x = np.linspace(-width_mm / 2, width_mm / 2, n + 1)
    X, Y = np.meshgrid(x, x)
    z = base_mm + a / 2 * (1 + np.cos(2 * np.pi * X / period_mm) * np.cos(2 * np.pi * Y / period_mm))
    return M.heightfield_solid(x, x, z)


GENERATORS = {
    "plate": plate,
    "disc": disc,
    "cuboid": cuboid,
    "tetrahedron": tetrahedron,
    "corrugated": corrugated,
    "beads": beads,
    "cylinder": cylinder,
    "edge": edge,
    "orb": orb,
    "cone": cone,
    "pyramid": pyramid,
    "perforated_plate": perforated_plate,
    "step": step,
    "egg_crate": egg_crate,
}
