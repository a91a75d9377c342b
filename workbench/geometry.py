"""A part's geometry as read from a file: a triangle mesh or a point cloud, in millimetres, +z towards the gripper.

Readers are registered by file extension through the `workbench_register_formats` hook; the built-in ones live in
`workbench.readers`. This module only holds the data type, validation, unit handling and the choice of body and
pose (`workbench.poses`).

A reader returns a Geometry in the numbers of the file and may say more in `meta`:
* `file_units`: the length unit the file declares (STEP, IGES, 3MF; glTF is metres by its specification);
* `vertices_units`: the unit the returned vertices are in, when a library already converted them (cascadio
  gives STEP in metres); default: `file_units`, else the file's plain numbers;
* `read_as`: for a file that declares no unit, the unit the library took its numbers in (to undo for --units);
* `bodies`: [{"name", "faces"}], the faces of each body in order, when the file holds several solids.
A reader that accepts a `tolerance_mm` keyword tessellates to that chordal deviation.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import GeometryError

UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "um": 0.001, "ft": 304.8}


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
    # where the length unit came from: "file" (declared in it), "option" (--units), "assumed" (mm, unitless format)
    units: dict = field(default_factory=lambda: {"unit": "mm", "source": "assumed"})
    # the face the gripper meets (`workbench.poses.Pose.to_dict`): the vertices are already in this pose
    pose: dict = field(default_factory=lambda: {"name": "+z", "approach": [0.0, 0.0, 1.0],
                                                "rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                                                "probability": None})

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


def validate(geom: Geometry, path: str | Path, units: str | None = "mm") -> Geometry:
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
    if units is None:  # the file declared its unit: no guessing
        pass
    elif np.all(ext < 1.0) and units == "mm":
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


def load_noting(path: str | Path, units: str | None = None, approach: str | None = "+z", body: int | None = None,
                tolerance_mm: float | None = None, surface: str = "auto",
                outliers: bool = False) -> tuple[Geometry, list[str]]:
    """`load`, with the warnings it gave (e.g. "probably in metres", "the file's +z is probably wrong") returned as
    text instead of shown, for results that carry them (`predict --json`, a batch's lines, the TUI)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom = load(path, units, approach=approach, body=body, tolerance_mm=tolerance_mm, surface=surface,
                    outliers=outliers)
    return geom, [str(w.message) for w in caught]


class PoseWarning(UserWarning):
    """The face the gripper meets is probably not the one the part lies on, or poses come from a convex hull."""


def _check_unit(path, units: str | None) -> None:
    if units is not None and units not in UNITS_TO_MM:
        raise GeometryError(path, f"unknown units {units!r} (use one of {', '.join(UNITS_TO_MM)})")


def scale_to_mm(geom: Geometry, units: str) -> Geometry:
    _check_unit(geom.source, units)
    factor = UNITS_TO_MM[units]
    if factor != 1.0:
        geom.vertices = geom.vertices * factor
    geom.meta["units"] = units
    return geom


_READER_NOTES: dict[str, list[str]] = {}


def note_reader(path, message: str) -> None:
    """A reader's library said something while reading `path` (e.g. trimesh's "unable to load image"): `read`
    shows it as one warning line, without the library's traceback."""
    _READER_NOTES.setdefault(str(path), []).append(message)


def read(path: str | Path, tolerance_mm: float | None = None) -> Geometry:
    """The file as its reader returns it (the file's numbers, all bodies, the file's axes), not yet validated."""
    import inspect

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
    kwargs = {}
    if tolerance_mm is not None:
        if not (tolerance_mm > 0 and np.isfinite(tolerance_mm)):
            raise GeometryError(path, f"tessellation tolerance must be a positive length in mm, got {tolerance_mm}")
        try:
            takes = "tolerance_mm" in inspect.signature(reader).parameters
        except (TypeError, ValueError):
            takes = False
        if takes:
            kwargs["tolerance_mm"] = tolerance_mm
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            geom = reader(path, **kwargs)
    except GeometryError:
        raise
    except Exception as exc:  # a reader library's own error is the file's problem, not ours
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GeometryError(path, f"cannot read as .{ext}: {msg[:200]}") from None
    for note in _READER_NOTES.pop(str(path), []):  # a library's log noise: one line each
        warnings.warn(note, InputWarning, stacklevel=2)
    geom.source = str(path)
    return geom


def bodies(geom: Geometry) -> list[dict]:
    """The bodies of a geometry as read: name, triangle count, extent in the file's numbers."""
    spans = geom.meta.get("bodies") or [{"name": "1", "faces": len(geom.faces) if geom.faces is not None else 0}]
    out, start = [], 0
    for i, b in enumerate(spans, 1):
        stop = start + int(b["faces"])
        part = _body(geom, start, stop) if geom.faces is not None else geom.vertices
        ext = np.ptp(part, axis=0) if len(part) else np.zeros(3)
        out.append({"index": i, "name": str(b.get("name") or i), "triangles": stop - start,
                    "extent": [float(x) for x in ext]})
        start = stop
    return out


def _body(geom: Geometry, start: int, stop: int) -> np.ndarray:
    return geom.vertices[np.unique(geom.faces[start:stop])]


def select_body(geom: Geometry, body: int | None) -> Geometry:
    """Body N (from 1) of a multi-body file; None keeps them all, merged into one part."""
    if body is None:
        return geom
    spans = geom.meta.get("bodies") or [{"faces": len(geom.faces) if geom.faces is not None else 0}]
    if not 1 <= body <= len(spans):
        raise GeometryError(geom.source, f"--body {body}: the file has {len(spans)} bod"
                                         f"{'y' if len(spans) == 1 else 'ies'} (see `workbench info FILE`)")
    if geom.faces is None or len(spans) == 1:
        return geom
    start = sum(int(b["faces"]) for b in spans[:body - 1])
    stop = start + int(spans[body - 1]["faces"])
    used, inv = np.unique(geom.faces[start:stop], return_inverse=True)
    geom.vertices = geom.vertices[used]
    geom.faces = inv.reshape(-1, 3)
    geom.meta["body"] = {"index": body, "name": spans[body - 1].get("name"), "of": len(spans)}
    geom.meta["bodies"] = [spans[body - 1]]
    return geom


def resolve_units(geom: Geometry, units: str | None) -> tuple[float, dict, str | None]:
    """(factor from the reader's numbers to mm, the units record, a warning or None)."""
    declared = geom.meta.get("file_units")
    read_as = declared or geom.meta.get("read_as")  # the unit a library took the file's numbers in
    held = geom.meta.get("vertices_units") or read_as
    to_file = UNITS_TO_MM[held] / UNITS_TO_MM[read_as] if read_as else 1.0  # back to the file's own numbers
    if units is None:
        if declared:
            return UNITS_TO_MM[held], {"unit": declared, "source": "file"}, None
        return to_file, {"unit": "mm", "source": "assumed"}, None
    note = None
    if declared and declared != units:
        note = (f"{geom.source}: the file declares its unit as {declared}, --units reads its numbers as {units} "
                f"instead (the part comes out {UNITS_TO_MM[units] / UNITS_TO_MM[declared]:g} × the size the file "
                "says)")
    return to_file * UNITS_TO_MM[units], {"unit": units, "source": "option"}, note


def load(path: str | Path, units: str | None = None, approach: str | None = "+z", body: int | None = None,
         tolerance_mm: float | None = None, *, check_pose: bool = True, surface: str = "auto",
         outliers: bool = False) -> Geometry:
    """Read a mesh or point cloud by its extension, in the unit the file declares (else `units`, else mm), pick
    a body, turn it so that the gripper comes from `approach` (`workbench.poses`) and validate it. A point cloud
    then keeps the surface the gripper meets (`surface`, `workbench.clouds`), without outliers if asked."""
    from . import poses

    path = Path(path)
    _check_unit(path, units)
    pose_spec = poses.parse(approach)  # a bad --approach is refused before the file is read
    geom = read(path, tolerance_mm)
    geom = select_body(geom, body)
    factor, unit_rec, note = resolve_units(geom, units)
    if note:
        warnings.warn(note, UnitsWarning, stacklevel=2)
    if factor != 1.0:
        geom.vertices = geom.vertices * factor
    geom.units = unit_rec
    geom.meta["units"] = unit_rec["unit"]
    # the caches key on this hash: the same file read in other units, another body or at another tessellation
    # is another part (the file as it is, in mm, keeps the file's own hash, so stored training objects match)
    h = file_hash(path)
    extra = []
    if unit_rec["unit"] != "mm":
        extra.append(unit_rec["unit"])
    if body is not None:
        extra.append(f"body={body}")
    if tolerance_mm is not None:
        extra.append(f"tol={tolerance_mm:g}")
    geom.content_hash = h if not extra else hashlib.sha256("|".join([h, *extra]).encode()).hexdigest()
    # the size guesses ("probably in metres") only where the unit is an assumption or the option says mm
    geom = validate(geom, path, None if unit_rec["source"] == "file" else unit_rec["unit"])
    if pose_spec[0] == "stable":
        notes: list[str] = []
        found = poses.resting_poses(geom, notes)
        for n in notes:
            warnings.warn(n, PoseWarning, stacklevel=2)
        if pose_spec[1] > len(found):
            raise GeometryError(path, f"--approach stable:{pose_spec[1]}: the part has {len(found)} resting pose(s)")
        pose = found[pose_spec[1] - 1]
    else:
        pose = poses.resolve(geom, approach)
        if check_pose and pose.is_identity and approach in (None, "+z", "z"):
            msg = poses.check_upward_face(geom)
            if msg:
                warnings.warn(msg, PoseWarning, stacklevel=2)
    geom = poses.apply(geom, pose)
    if geom.faces is None:  # after the pose: the top is the side the gripper comes from
        from . import clouds

        clouds.prepare_geometry(geom, surface, outliers)
    return geom
