"""A part's geometry as read from a file: a triangle mesh or a point cloud, in millimetres, +z towards the gripper.

Readers are registered by file extension through the `workbench_register_formats` hook; the built-in ones live in
`workbench.readers`. This module only holds the data type, validation and unit handling.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import GeometryError

UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}


class UnitsWarning(UserWarning):
    """The geometry is suspiciously small for the units it was read in."""


class InputWarning(UserWarning):
    """Something in the input was left out (e.g. a stereo camera's NaN points)."""


@dataclass
class Geometry:
    """Vertices (N, 3) in mm and, for a mesh, faces (M, 3); `faces is None` means a point cloud."""

    vertices: np.ndarray
    faces: np.ndarray | None = None
    source: str = ""
    content_hash: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def is_mesh(self) -> bool:
        return self.faces is not None

    @property
    def bounds_mm(self) -> np.ndarray:
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def extent_mm(self) -> np.ndarray:
        b = self.bounds_mm
        return b[1] - b[0]

    def face_normals(self) -> np.ndarray:
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        return n

    def face_areas_mm2(self) -> np.ndarray:
        return 0.5 * np.linalg.norm(self.face_normals(), axis=1)


def file_hash(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def validate(geom: Geometry, path: str | Path, units: str = "mm") -> Geometry:
    """Reject geometry no method can use, with a message naming the file and the problem."""
    v = np.asarray(geom.vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise GeometryError(path, "no vertices or points")
    finite = np.isfinite(v).all(axis=1)
    if geom.faces is None and not finite.all():
        # a stereo camera marks pixels without depth as NaN: those points are not there, the rest is the cloud
        n_bad, v = int((~finite).sum()), v[finite]
        if len(v) < 3:
            raise GeometryError(path, f"point cloud has fewer than 3 points with finite coordinates "
                                      f"({n_bad} with NaN or infinite values)")
        warnings.warn(f"{path}: left out {n_bad} of {n_bad + len(v)} points with NaN or infinite coordinates",
                      InputWarning, stacklevel=2)
    elif not finite.all():  # a mesh's faces refer to its vertices: one bad vertex spoils its triangles
        raise GeometryError(path, "coordinates contain NaN or infinite values")
    geom.vertices = v
    if geom.faces is not None:
        f = np.asarray(geom.faces)
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise GeometryError(path, "mesh has no faces")
        if f.min() < 0 or f.max() >= len(v):
            raise GeometryError(path, "faces refer to vertices that do not exist")
        geom.faces = f.astype(np.int64)
        if float(geom.face_areas_mm2().sum()) <= 0.0:
            raise GeometryError(path, "mesh has zero surface area")
    elif len(v) < 3:
        raise GeometryError(path, "point cloud has fewer than 3 points")
    ext = geom.extent_mm
    if np.all(ext < 1.0) and units == "mm":
        warnings.warn(
            f"{path}: extent {ext.max():.3g} is under 1 unit on every axis; the part is probably in metres "
            "(use --units m)",
            UnitsWarning,
            stacklevel=2,
        )
    if float(ext[0]) <= 0 or float(ext[1]) <= 0:
        raise GeometryError(path, "geometry has no extent in the x-y plane")
    if units == "mm" and 1.0 <= float(ext.max()) < SMALL_PART_UNITS:
        warnings.warn(f"{path}: the part is only {ext.max():.3g} mm across; if the file is in inches or "
                      "centimetres, use --units in or --units cm", UnitsWarning, stacklevel=2)
    if geom.faces is None:
        _warn_if_sparse(geom, path)
    return geom


SMALL_PART_UNITS = 20.0  # under this in every direction a part in mm is tiny for a gripper; in inches it is not


def _warn_if_sparse(geom: Geometry, path) -> None:
    """Empty 1 mm cells nearly surrounded by points: say so when they are more than 1 % of the surface, and what
    the grid builder does with them (the same decision, `lattice.chance_gaps`)."""
    from .lattice import gap_report

    try:
        share, filled = gap_report(geom.vertices)
    except GeometryError:
        return  # too large a grid: the builder says so itself
    if share <= 0.01:
        return
    what = ("they are chance gaps of randomly scattered points and the grid fills them" if filled else
            "the points lie on a regular pattern, so they stay empty and count as air-permeable")
    warnings.warn(f"{path}: sparse point cloud: empty 1 mm cells nearly surrounded by points make up {share:.0%} of "
                  f"its surface; {what} (a denser cloud is exact)", InputWarning, stacklevel=2)


def load_noting(path: str | Path, units: str = "mm") -> tuple[Geometry, list[str]]:
    """`load`, with the warnings it gave (e.g. "probably in metres") returned as text instead of shown, for
    results that carry them (`predict --json`, a batch's lines)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom = load(path, units)
    return geom, [str(w.message) for w in caught]


def scale_to_mm(geom: Geometry, units: str) -> Geometry:
    try:
        factor = UNITS_TO_MM[units]
    except KeyError:
        raise GeometryError(geom.source, f"unknown units {units!r} (use one of {', '.join(UNITS_TO_MM)})") from None
    if factor != 1.0:
        geom.vertices = geom.vertices * factor
    geom.meta["units"] = units
    return geom


def load(path: str | Path, units: str = "mm") -> Geometry:
    """Read a mesh or point cloud by its extension, convert to mm and validate it."""
    from .plugins import get_manager

    path = Path(path)
    if not path.exists():
        raise GeometryError(path, "file does not exist")
    if path.is_dir():
        raise GeometryError(path, "is a directory, not a geometry file")
    if path.stat().st_size == 0:
        raise GeometryError(path, "file is empty")
    readers = get_manager().formats()
    ext = path.suffix.lower().lstrip(".")
    reader = readers.get(ext)
    if reader is None:
        raise GeometryError(path, f"unsupported format .{ext} (supported: {', '.join(sorted(readers))})")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            geom = reader(path)
    except GeometryError:
        raise
    except Exception as exc:  # a reader library's own error is the file's problem, not ours
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GeometryError(path, f"cannot read as .{ext}: {msg[:200]}") from None
    if units not in UNITS_TO_MM:
        raise GeometryError(path, f"unknown units {units!r} (use one of {', '.join(UNITS_TO_MM)})")
    geom.source = str(path)
    # the caches key on this hash: the same file read in other units is another part (mm keeps the file's hash)
    h = file_hash(path)
    geom.content_hash = h if UNITS_TO_MM[units] == 1.0 else hashlib.sha256(f"{h}|{units}".encode()).hexdigest()
    geom = scale_to_mm(geom, units)
    return validate(geom, path, units)
