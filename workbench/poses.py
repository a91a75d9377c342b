"""The face the gripper meets: an approach direction, or the part's resting poses on a flat table.

Every method grids the part as seen from +z. A pose is the rotation that turns the direction the gripper comes
from (`approach`, in the file's axes) into +z; the geometry is rotated by it before anything is gridded.
Resting poses are computed on the convex hull with the quasi-static model (Goldberg et al., "Part pose
statistics", 1999): a part dropped in a random orientation first meets the table with the hull facet whose solid
angle from the centre of mass contains the downward direction, and rolls over an edge from any facet the centre
of mass does not project into, until it rests on one that it does.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from .errors import GeometryError, WorkbenchError

POSES_MIN_PROBABILITY = 0.02  # `--poses` leaves out resting poses rarer than this (edges and corners of a plate)
THIN_RATIO = 0.25  # the upward face as given is this much narrower than in a likely resting pose: say so

AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}
# exact integer matrices for the axes, so that a part written with another axis up grids onto the very same lattice
_AXIS_ROTATIONS = {
    "+z": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-z": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),
    "+y": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    "-y": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "+x": ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
    "-x": ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),
}


@dataclass(frozen=True)
class Pose:
    """`rotation` (3x3) takes file coordinates to the gripper's frame; `approach` is where the gripper comes from,
    in the file's axes (rotation @ approach = +z)."""

    name: str
    approach: tuple
    rotation: tuple
    probability: float | None = None

    @property
    def matrix(self) -> np.ndarray:
        return np.array(self.rotation, dtype=float)

    @property
    def is_identity(self) -> bool:
        return bool(np.array_equal(self.matrix, np.eye(3)))

    def to_dict(self) -> dict:
        return {"name": self.name, "approach": [float(a) for a in self.approach],
                "rotation": [[float(x) for x in row] for row in self.rotation],
                "probability": None if self.probability is None else float(self.probability)}

    def key(self) -> str:
        """What the caches add to the geometry's hash for this pose (rounded so a recomputed pose keys the same)."""
        return hashlib.sha256(np.round(self.matrix, 9).tobytes()).hexdigest()[:16]


IDENTITY = Pose("+z", (0.0, 0.0, 1.0), tuple(tuple(float(x) for x in r) for r in _AXIS_ROTATIONS["+z"]))


def rotation_to_z(a) -> np.ndarray:
    """The smallest rotation taking the unit vector `a` to +z (Rodrigues); a half turn about x for -z."""
    a = np.asarray(a, dtype=float)
    a = a / np.linalg.norm(a)
    c = float(a[2])
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.array(_AXIS_ROTATIONS["-z"], dtype=float)
    v = np.cross(a, [0.0, 0.0, 1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def _as_pose(name, approach, rot, probability=None) -> Pose:
    return Pose(name, tuple(float(x) for x in approach), tuple(tuple(float(x) for x in r) for r in np.asarray(rot)),
                probability)


def parse(text: str | None):
    """`+z`, `-y`, `x,y,z`, `stable`, `stable:N` -> ("axis", name) | ("vector", (x, y, z)) | ("stable", N)."""
    t = (text or "+z").strip().lower().replace(" ", "")
    if t in ("z", "x", "y"):
        t = "+" + t
    if t in AXES:
        return ("axis", t)
    if t == "stable" or t.startswith("stable:"):
        n = t.partition(":")[2] or "1"
        if not n.isdigit() or int(n) < 1:
            raise WorkbenchError(f"--approach {text}: stable:N needs N a whole number from 1 (the most likely pose)")
        return ("stable", int(n))
    parts = t.split(",")
    if len(parts) == 3:
        try:
            vec = tuple(float(p) for p in parts)
        except ValueError:
            vec = None
        if vec is not None:
            n = float(np.linalg.norm(vec))
            if not np.isfinite(n) or n == 0.0:
                raise WorkbenchError(f"--approach {text}: the approach vector has zero length (or is not finite)")
            return ("vector", vec)
    raise WorkbenchError(f"--approach {text!r}: use +z, -z, +x, -x, +y, -y, a vector x,y,z, or stable[:N]")


def resolve(geom, approach: str | None = "+z") -> Pose:
    """The pose `approach` names for this part (stable:N is its N-th most likely resting pose)."""
    kind, arg = parse(approach)
    if kind == "axis":
        return _as_pose(arg, AXES[arg], _AXIS_ROTATIONS[arg])
    if kind == "vector":
        a = np.asarray(arg, dtype=float)
        a = a / np.linalg.norm(a)
        return _as_pose(",".join(f"{x:g}" for x in arg), a, rotation_to_z(a))
    found = resting_poses(geom)
    if arg > len(found):
        raise WorkbenchError(f"{geom.source}: --approach stable:{arg}: the part has {len(found)} resting pose(s)")
    return found[arg - 1]


def apply(geom, pose: Pose):
    """The geometry as the gripper meets it in `pose` (a copy; the identity returns `geom` itself)."""
    import dataclasses

    if pose.is_identity:
        geom.pose = pose.to_dict()
        return geom
    # a copy of the same dataclass: poses works on geometry without importing its module (no import cycle)
    return dataclasses.replace(
        geom, vertices=geom.vertices @ pose.matrix.T,
        content_hash=(hashlib.sha256(f"{geom.content_hash}|pose={pose.key()}".encode()).hexdigest()
                      if geom.content_hash else ""),
        meta=dict(geom.meta), units=dict(geom.units), pose=pose.to_dict())


# --- resting poses ---------------------------------------------------------------------------------------------

def _centre_of_mass(v: np.ndarray, f: np.ndarray) -> np.ndarray | None:
    """Volume centroid of a closed, consistently wound surface (divergence theorem on tetrahedra from the
    origin); None if it encloses no volume."""
    tri = v[f]
    vol6 = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    total = vol6.sum()
    if not np.isfinite(total) or abs(total) < 1e-12 * max(1.0, float(np.ptp(v, axis=0).prod())):
        return None
    return (vol6[:, None] * tri.sum(axis=1)).sum(axis=0) / (4.0 * total)


def _is_closed(geom) -> bool:
    """Every edge shared by exactly two triangles once coincident vertices are merged (a binary STL's are not)."""
    q = np.round(geom.vertices * 1e6).astype(np.int64)
    order = np.lexsort(q.T)  # rows sorted, then numbered: np.unique(axis=0) is several times slower
    new = np.ones(len(q), dtype=bool)
    new[1:] = np.any(q[order][1:] != q[order][:-1], axis=1)
    inv = np.empty(len(q), dtype=np.int64)
    inv[order] = np.cumsum(new) - 1
    f = inv[geom.faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]  # slivers at a sphere's poles
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    _, counts = np.unique(e[:, 0] * np.int64(len(inv) + 1) + e[:, 1], return_counts=True)
    return bool(len(counts)) and bool(np.all(counts == 2))


def resting_poses(geom, notes: list | None = None) -> list[Pose]:
    """The part's resting poses on a flat table, most likely first (ties: the one nearest the file's +z up).

    A point cloud is refused (one side of a part seen from a camera says nothing of how it lies); an open mesh
    rests by its convex hull with the hull's centroid as centre of mass, and `notes` says so."""
    from scipy.spatial import ConvexHull, QhullError

    if not geom.is_mesh:
        raise GeometryError(geom.source, "resting poses need a mesh; a point cloud is one side of the part (use an "
                                         "axis such as --approach +z)")
    v = np.asarray(geom.vertices, dtype=float)
    try:
        hull = ConvexHull(v)
    except (QhullError, ValueError):
        raise GeometryError(geom.source, "the part is flat (no volume): it has no resting poses; use an axis "
                                         "such as --approach +z") from None
    com = None
    if _is_closed(geom):
        com = _centre_of_mass(v, geom.faces)
    if com is None:
        if notes is not None:
            notes.append(f"{geom.source}: not a closed solid: resting poses are those of its convex hull, with "
                         "the centre of mass taken at the hull's centroid")
        hv = hull.points[hull.vertices]
        com = _centre_of_mass(hull.points, _oriented(hull)[0])
        if com is None:
            com = hv.mean(axis=0)
    return _poses_on_hull(hull, com)


def _oriented(hull):
    """Hull triangles wound outward (their normal along qhull's plane equation), with their neighbours."""
    s = hull.simplices.copy()
    nb = hull.neighbors.copy()
    p = hull.points
    n = np.cross(p[s[:, 1]] - p[s[:, 0]], p[s[:, 2]] - p[s[:, 0]])
    flip = np.einsum("ij,ij->i", n, hull.equations[:, :3]) < 0
    s[flip] = s[flip][:, [0, 2, 1]]
    nb[flip] = nb[flip][:, [0, 2, 1]]
    return s, nb


def _solid_angles(tri: np.ndarray) -> np.ndarray:
    """Solid angle of each triangle (k, 3, 3), seen from the origin (Van Oosterom & Strackee)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb
           + np.einsum("ij,ij->i", b, c) * la)
    return np.abs(2.0 * np.arctan2(num, den))


def _poses_on_hull(hull, com: np.ndarray) -> list[Pose]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    p = hull.points
    s, nb = _oriented(hull)
    k = len(s)
    normal = hull.equations[:, :3]
    offset = hull.equations[:, 3]
    scale = float(np.ptp(p, axis=0).max())
    # coplanar neighbouring triangles form one facet (a CAD face is split into many hull triangles)
    rows = np.repeat(np.arange(k), 3)
    cols = nb.reshape(-1)
    same = (np.einsum("ij,ij->i", normal[rows], normal[cols]) > 1 - 1e-9) & \
           (np.abs(offset[rows] - offset[cols]) < 1e-9 * scale + 1e-12)
    graph = coo_matrix((np.ones(int(same.sum())), (rows[same], cols[same])), shape=(k, k))
    n_facets, label = connected_components(graph, directed=False)
    # one plane per facet: the area-weighted normal of its triangles
    tri = p[s]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn = np.zeros((n_facets, 3))
    np.add.at(fn, label, cross)
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    fd = np.zeros(n_facets)
    fd[label] = np.einsum("ij,ij->i", fn[label], tri[:, 0])
    # where the centre of mass falls on each facet's plane
    proj = com - (np.einsum("ij,j->i", fn, com) - fd)[:, None] * fn
    q = proj[label]  # per triangle, its facet's point
    # inside a triangle: on the inner side of its three edges (outward winding)
    e0, e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]
    tol = -1e-9 * scale * scale
    ins = ((np.einsum("ij,ij->i", np.cross(e0, q - tri[:, 0]), cross) >= tol)
           & (np.einsum("ij,ij->i", np.cross(e1, q - tri[:, 1]), cross) >= tol)
           & (np.einsum("ij,ij->i", np.cross(e2, q - tri[:, 2]), cross) >= tol))
    stable = np.zeros(n_facets, dtype=bool)
    stable[label[ins]] = True
    # an unstable facet tips over the boundary edge where the segment (facet centroid -> projected centre of
    # mass) leaves it, onto the facet across that edge
    area = 0.5 * np.linalg.norm(cross, axis=1)
    centroid = np.zeros((n_facets, 3))
    np.add.at(centroid, label, tri.mean(axis=1) * area[:, None])
    farea = np.bincount(label, weights=area, minlength=n_facets)
    centroid /= np.maximum(farea, 1e-300)[:, None]
    nxt = np.arange(n_facets)
    # edge j of triangle t is opposite its vertex j: from s[t, j+1] to s[t, j+2]; its neighbour is nb[t, j]
    ea = np.concatenate([s[:, 1], s[:, 2], s[:, 0]])
    eb = np.concatenate([s[:, 2], s[:, 0], s[:, 1]])
    et = np.tile(np.arange(k), 3)
    en = np.concatenate([nb[:, 0], nb[:, 1], nb[:, 2]])
    fl = label[et]
    boundary = (label[en] != fl) & ~stable[fl]
    if boundary.any():
        a, b, f_of, other = p[ea[boundary]], p[eb[boundary]], fl[boundary], label[en[boundary]]
        nrm = fn[f_of]
        m = np.cross(b - a, nrm)  # in-plane, pointing out of the facet for outward winding
        g, pc = centroid[f_of], proj[f_of]
        denom = np.einsum("ij,ij->i", m, pc - g)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", m, a - g) / denom
        t = np.where((denom > 0) & np.isfinite(t) & (t >= 0), t, np.inf)
        order = np.lexsort((t, f_of))
        first = np.ones(len(order), dtype=bool)
        first[1:] = f_of[order][1:] != f_of[order][:-1]
        pick = order[first]
        nxt[f_of[pick]] = np.where(np.isfinite(t[pick]), other[pick], f_of[pick])
    for _ in range(64):  # pointer jumping: every facet to the stable facet it rolls to
        after = nxt[nxt]
        if np.array_equal(after, nxt):
            break
        nxt = after
    omega = _solid_angles(tri - com)
    prob = np.bincount(nxt[label], weights=omega, minlength=n_facets) / (4 * np.pi)
    rest = np.flatnonzero(prob > 0)
    prob = prob / prob[rest].sum()
    up = -fn[rest]  # resting on a facet, the gripper comes from the opposite side
    order = np.lexsort((-up[:, 2], -np.round(prob[rest], 6)))
    poses = []
    for i, j in enumerate(rest[order], 1):
        a = -fn[j]
        axis = next((n for n, ax in AXES.items() if float(np.dot(a, ax)) > 1 - 1e-12), None)
        # a face-down pose on an axis turns exactly, as `--approach` with that axis does (the same lattice)
        rot = _AXIS_ROTATIONS[axis] if axis else rotation_to_z(a)
        poses.append(_as_pose(f"stable:{i}", AXES[axis] if axis else a, rot, float(prob[j])))
    return poses


# --- the upward face ---------------------------------------------------------------------------------------------

def footprint_mm(geom, pose: Pose | None = None) -> tuple[float, float, float]:
    """(long side, short side, height) of the part's bounding box as the gripper meets it in `pose`."""
    v = geom.vertices if pose is None or pose.is_identity else geom.vertices @ pose.matrix.T
    ext = np.ptp(v, axis=0)
    return float(max(ext[0], ext[1])), float(min(ext[0], ext[1])), float(ext[2])


def nearest_axis(approach) -> str | None:
    a = np.asarray(approach, dtype=float)
    for name, ax in AXES.items():
        if float(np.dot(a, ax)) > 0.999:
            return name
    return None


CHECK_MAX_POINTS = 300_000  # beyond this the warning's poses come from a subsample's hull (a hint, not an answer)


def _light_poses(geom) -> list[Pose]:
    from scipy.spatial import ConvexHull, QhullError

    v = geom.vertices[np.linspace(0, len(geom.vertices) - 1, CHECK_MAX_POINTS).astype(np.int64)]
    try:
        hull = ConvexHull(v)
    except (QhullError, ValueError):
        return []
    com = _centre_of_mass(hull.points, _oriented(hull)[0])
    return _poses_on_hull(hull, com if com is not None else v.mean(axis=0))


def check_upward_face(geom) -> str | None:
    """A warning when the part as given (+z up) is far narrower than it would be lying in its most likely
    resting pose (a tray modelled with +y up stands on its edge), naming the better approach; else None."""
    if not geom.is_mesh:
        return None
    long_, short, height = footprint_mm(geom)
    if height <= short:  # already lying on its thinnest side (or near it): no pose is much wider
        return None
    try:
        poses = resting_poses(geom) if len(geom.vertices) <= CHECK_MAX_POINTS else _light_poses(geom)
    except WorkbenchError:
        return None
    if not poses:
        return None
    best = poses[0]
    b_long, b_short, b_height = footprint_mm(geom, best)
    if short >= THIN_RATIO * b_short:
        return None
    axis = nearest_axis(best.approach)
    use = f"--approach {axis} or stable" if axis else "--approach stable"
    return (f"{geom.source}: as given (+z up) the part is {long_:.0f} × {short:.0f} mm seen from the gripper and "
            f"{height:.0f} mm high; it most likely rests {b_long:.0f} × {b_short:.0f} mm face up "
            f"(probability {best.probability:.0%}): {use} assesses it as it lies on a table")
