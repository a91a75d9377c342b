"""Built-in geometry readers, registered through the same `workbench_register_formats` hook as a plugin's."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .errors import GeometryError
from .geometry import Geometry
from .hookspecs import hookimpl


def _trimesh_load(path: Path, ext: str):
    import trimesh

    with open(path, "rb") as fh:
        data = fh.read()
    return trimesh.load(io.BytesIO(data), file_type=ext, force=None, process=False)


def _to_geometry(obj, path: Path, mesh_only: bool) -> Geometry:
    import trimesh

    if isinstance(obj, trimesh.Scene):
        meshes = [g for g in obj.dump() if isinstance(g, trimesh.Trimesh)] if obj.geometry else []
        if not meshes:
            clouds = [g for g in obj.geometry.values() if isinstance(g, trimesh.PointCloud)]
            if clouds and not mesh_only:
                return Geometry(vertices=np.vstack([c.vertices for c in clouds]))
            raise GeometryError(path, "mesh has no faces")
        obj = trimesh.util.concatenate(meshes)
    if isinstance(obj, trimesh.Trimesh):
        if len(obj.faces) == 0:
            if mesh_only or len(obj.vertices) == 0:
                raise GeometryError(path, "mesh has no faces")
            return Geometry(vertices=np.asarray(obj.vertices, dtype=float))
        return Geometry(vertices=np.asarray(obj.vertices, dtype=float), faces=np.asarray(obj.faces))
    if isinstance(obj, trimesh.PointCloud):
        if mesh_only:
            raise GeometryError(path, "mesh has no faces")
        return Geometry(vertices=np.asarray(obj.vertices, dtype=float))
    raise GeometryError(path, "no geometry found")


def read_mesh(path: Path) -> Geometry:
    ext = path.suffix.lower().lstrip(".")
    if ext == "stl" and _check_stl(path) == "binary":
        return _read_binary_stl(path)
    return _to_geometry(_trimesh_load(path, ext), path, mesh_only=True)


_STL_RECORD = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _read_binary_stl(path: Path) -> Geometry:
    """Straight into numpy, unmerged (3 vertices per face): the builders need no shared vertices, and this
    reads 5 million triangles in a second where a general loader takes many."""
    rec = np.fromfile(path, dtype=_STL_RECORD, offset=84)
    v = rec["v"].reshape(-1, 3).astype(np.float64)
    del rec
    faces = np.arange(len(v), dtype=np.int64).reshape(-1, 3)
    return Geometry(vertices=v, faces=faces)


def _check_stl(path: Path) -> str:
    """'ascii' or 'binary'; trimesh accepts some random bytes as a binary STL, so check the triangle count."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(84)
    if head.lstrip().lower().startswith(b"solid"):
        with open(path, "rb") as fh:
            text = fh.read(4096)
        if b"facet" in text or b"endsolid" in text:
            return "ascii"
    if size < 84:
        raise GeometryError(path, "not an STL file (too short for a binary STL, no ASCII 'solid' header)")
    n = int(np.frombuffer(head[80:84], dtype="<u4")[0])
    if 84 + 50 * n != size:
        raise GeometryError(path, f"not a valid STL file (header says {n} triangles, size is {size} bytes)")
    if n == 0:
        raise GeometryError(path, "mesh has no faces")
    return "binary"


def read_ply(path: Path) -> Geometry:
    with open(path, "rb") as fh:
        if not fh.read(3) == b"ply":
            raise GeometryError(path, "not a PLY file (no 'ply' header)")
    return _to_geometry(_trimesh_load(path, "ply"), path, mesh_only=False)


def read_pcd(path: Path) -> Geometry:
    with open(path, "rb") as fh:
        head = fh.read(2048)
    if b"DATA" not in head or (b"FIELDS" not in head and b"VERSION" not in head):
        raise GeometryError(path, "not a PCD file (no PCD header)")
    import open3d as o3d  # slow import: only here

    pcd = o3d.io.read_point_cloud(str(path), format="pcd")
    pts = np.asarray(pcd.points, dtype=float)
    if len(pts) == 0:
        raise GeometryError(path, "point cloud has no points")
    return Geometry(vertices=pts)


def read_xyz(path: Path) -> Geometry:
    with open(path, "rb") as fh:
        raw = fh.read()
    if b"\x00" in raw:
        raise GeometryError(path, "binary data, not a text point list")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise GeometryError(path, "not a text point list (not UTF-8)") from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").replace(";", " ").split()
        try:
            vals = [float(p) for p in parts[:3]]
        except ValueError:
            if not rows:  # a header line such as "x,y,z"
                continue
            raise GeometryError(path, f"line {lineno}: not numbers: {line[:60]!r}") from None
        if len(vals) < 3:
            raise GeometryError(path, f"line {lineno}: needs x y z, got {len(vals)} values")
        rows.append(vals)
    if not rows:
        raise GeometryError(path, "no points")
    return Geometry(vertices=np.array(rows, dtype=float))


@hookimpl
def workbench_register_formats(register):
    for ext in ("stl", "obj", "off"):
        register(ext, read_mesh)
    register("ply", read_ply)
    register("pcd", read_pcd)
    for ext in ("xyz", "csv", "txt", "pts"):
        register(ext, read_xyz)
