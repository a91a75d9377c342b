"""Built-in geometry readers, registered through the same `workbench_register_formats` hook as a plugin's.

CAD formats: STEP and IGES through OpenCASCADE (the `cascadio` binding, tessellated to GLB in memory), 3MF and
glTF/GLB through trimesh, and any of the mesh formats inside a `.zip`. What a reader may say besides the vertices
(`file_units`, `vertices_units`, `bodies`) is described in `workbench.geometry`.
"""

from __future__ import annotations

import io
import logging
import re
import threading
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .errors import GeometryError
from .geometry import Geometry, note_reader
from .hookspecs import hookimpl


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        msg = record.getMessage().strip()
        if msg not in self.messages:
            self.messages.append(msg)


_trimesh_log_lock = threading.Lock()



def _trimesh_load(path: Path, ext: str):
    """trimesh's load, with what it logs (e.g. "unable to load image!" and its traceback for a PLY whose texture
    is missing) turned into one warning line per message instead of a traceback on stderr."""
    import trimesh

    with open(path, "rb") as fh:
        data = fh.read()
    log = logging.getLogger("trimesh")
    handler = _Collect()
    with _trimesh_log_lock:
        old = log.propagate
        log.addHandler(handler)
        log.propagate = False
        try:
            obj = trimesh.load(io.BytesIO(data), file_type=ext, force=None, process=False)
        finally:
            log.removeHandler(handler)
            log.propagate = old
    if handler.messages:  # geometry.load silences readers' own warnings; it shows these notes as one line each
        for m in handler.messages:
            note_reader(path, f"{path}: the reader said: {m.rstrip('!')} (ignored)")
    return obj


class _Placed(NamedTuple):
    vertices: np.ndarray
    faces: np.ndarray


def _scene_meshes(scene) -> list[tuple[str, _Placed]]:
    """(name, vertices and faces in scene coordinates) for each placed triangle mesh, in the file's order: what
    trimesh's apply_transform gives, without copying each mesh with its colours and caches first (a tenth of a
    second for a STEP assembly of 36 plates)."""
    import trimesh
    from trimesh import transformations

    order = {name: i for i, name in enumerate(scene.geometry)}
    out = []
    nodes = sorted(scene.graph.nodes_geometry, key=lambda n: (order.get(scene.graph[n][1], 0), str(n)))
    for node in nodes:
        transform, gname = scene.graph[node]
        g = scene.geometry.get(gname)
        if isinstance(g, trimesh.Trimesh) and len(g.faces):
            faces = np.asarray(g.faces, dtype=np.int64)
            if transformations.flips_winding(transform):  # a mirroring placement: faces reversed, as trimesh does
                faces = np.ascontiguousarray(np.fliplr(faces))
            out.append((str(node), _Placed(transformations.transform_points(g.vertices, transform), faces)))
    return out


def _meshes_to_geometry(named: list, path: Path, **meta) -> Geometry:
    """One part from several bodies, faces in body order; `meta["bodies"]` says which faces are whose."""
    if not named:
        raise GeometryError(path, "no triangle mesh in the file (a CAD file with curves or points only?)")
    vs, fs, bodies, offset = [], [], [], 0
    for name, m in named:
        vs.append(np.asarray(m.vertices, dtype=float))
        fs.append(np.asarray(m.faces, dtype=np.int64) + offset)
        offset += len(m.vertices)
        bodies.append({"name": name, "faces": int(len(m.faces))})
    geom = Geometry(vertices=np.vstack(vs), faces=np.vstack(fs))
    if len(bodies) > 1:
        geom.meta["bodies"] = bodies
    geom.meta.update({k: v for k, v in meta.items() if v is not None})
    return geom


def _to_geometry(obj, path: Path, mesh_only: bool) -> Geometry:
    import trimesh

    if isinstance(obj, trimesh.Scene):
        named = _scene_meshes(obj) if obj.geometry else []
        if not named:
            clouds = [g for g in obj.geometry.values() if isinstance(g, trimesh.PointCloud)]
            if clouds and not mesh_only:
                return Geometry(vertices=np.vstack([c.vertices for c in clouds]))
            raise GeometryError(path, "mesh has no faces")
        return _meshes_to_geometry(named, path)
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


# the least bytes one element of a declared count takes in a file: a header that claims more than the file can hold
# is refused before any reader allocates for it (a 113-byte PCD claiming 10^9 points grew past 8.8 GB)
_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


def _ply_header_check(path: Path, head: bytes, size: int) -> None:
    end = head.find(b"end_header")
    if end < 0:
        if len(head) >= 65536:
            raise GeometryError(path, "PLY header has no end_header in its first 64 KiB")
        raise GeometryError(path, "not a PLY file (no end_header)")
    lines = head[:end].decode("latin-1").splitlines()
    fmt = next((ln.split()[1] for ln in lines if ln.startswith("format ") and len(ln.split()) > 1), "")
    body = size - end - len(b"end_header")
    counts: list[list] = []  # [element, count, least bytes per element in binary, properties]
    for ln in lines:
        parts = ln.split()
        if parts[:1] == ["element"] and len(parts) >= 3:
            try:
                n = int(parts[2])
            except ValueError:
                raise GeometryError(path, f"PLY header: element count {parts[2]!r} is not a number") from None
            if n < 0:
                raise GeometryError(path, f"PLY header: negative element count {n}")
            counts.append([parts[1], n, 0, 0])
        elif parts[:1] == ["property"] and counts and len(parts) >= 2:
            # a list takes at least its own count; a scalar its type's size
            counts[-1][2] += _PLY_SIZES.get(parts[2] if parts[1] == "list" and len(parts) >= 3 else parts[1], 1)
            counts[-1][3] += 1
    # an ASCII value takes at least 2 bytes (a digit and a separator)
    need = sum(n * (per if fmt.startswith("binary") else 2 * props) for _, n, per, props in counts)
    if need > body:
        claims = ", ".join(f"{n} {e}" for e, n, _, _ in counts)
        raise GeometryError(path, f"PLY header claims more data than the file holds ({claims} need at least {need} "
                                  f"bytes, the file has {max(body, 0)} after its header)")


def read_ply(path: Path) -> Geometry:
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if not head[:3] == b"ply":
        raise GeometryError(path, "not a PLY file (no 'ply' header)")
    _ply_header_check(path, head, size)
    return _to_geometry(_trimesh_load(path, "ply"), path, mesh_only=False)


def _pcd_header_check(path: Path, head: bytes, size: int) -> None:
    """POINTS (or WIDTH x HEIGHT) against the file's size: each point takes at least SIZE x COUNT bytes in a
    binary file, 2 bytes per field in an ASCII one."""
    fields: dict[str, list[str]] = {}
    data_at = None
    for m in re.finditer(rb"^[ \t]*([A-Z]+)[ \t]*([^\n]*)$", head, flags=re.M):
        key = m.group(1).decode("ascii")
        fields.setdefault(key, m.group(2).decode("latin-1").split())
        if key == "DATA":
            data_at = m.end()
            break
    if data_at is None:
        raise GeometryError(path, "not a PCD file (no DATA line in its header)")

    def ints(key, default=None):
        try:
            return [int(v) for v in fields[key]] if key in fields else default
        except ValueError:
            raise GeometryError(path, f"PCD header: {key} {' '.join(fields[key])!r} is not whole numbers") from None

    points = (ints("POINTS") or [None])[0]
    if points is None:
        w, h = (ints("WIDTH") or [0])[0], (ints("HEIGHT") or [1])[0]
        points = w * h
    if points < 0:
        raise GeometryError(path, f"PCD header: negative point count {points}")
    sizes = ints("SIZE", [4] * max(1, len(fields.get("FIELDS", ["x", "y", "z"]))))
    counts = ints("COUNT", [1] * len(sizes))
    kind = (fields.get("DATA") or ["ascii"])[0].lower()
    per = sum(s * c for s, c in zip(sizes, counts)) if kind == "binary" else 2 * max(1, sum(counts))
    if kind == "binary_compressed":
        per = 0  # compressed: the size says nothing about the count; open3d checks the sizes it decodes
    body = size - data_at
    if per and points * per > body:
        raise GeometryError(path, f"PCD header claims {points} points ({points * per} bytes at least), the file has "
                                  f"{max(body, 0)} bytes of data")


def read_pcd(path: Path) -> Geometry:
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(8192)
    if b"DATA" not in head or (b"FIELDS" not in head and b"VERSION" not in head):
        raise GeometryError(path, "not a PCD file (no PCD header)")
    _pcd_header_check(path, head, size)
    import open3d as o3d  # slow import: only here

    pcd = o3d.io.read_point_cloud(str(path), format="pcd")
    pts = np.asarray(pcd.points, dtype=float)
    if len(pts) == 0:
        raise GeometryError(path, "point cloud has no points")
    return Geometry(vertices=pts)


XYZ_NAMES = {"x": 0, "y": 1, "z": 2}


def _xyz_columns(header: list[str]) -> list[int] | None:
    """The columns of x, y and z named by a header line ("x,y,z,r,g,b", "//X Y Z Intensity", "r g b x y z"), or
    None when the line names no x, y and z (a header of other words: the first three columns, as without one)."""
    names = [h.strip().strip("/#").lower() for h in header]
    try:
        return [names.index(axis) for axis in XYZ_NAMES]
    except ValueError:
        return None


def read_xyz(path: Path) -> Geometry:
    """`x y z` per line (commas, semicolons or spaces), extra columns (colour, normals, intensity) ignored. A header
    line naming the columns says which ones are x, y and z; without one they are the first three."""
    with open(path, "rb") as fh:
        raw = fh.read()
    if b"\x00" in raw:
        raise GeometryError(path, "binary data, not a text point list")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise GeometryError(path, "not a text point list (not UTF-8)") from None
    rows = []
    cols = [0, 1, 2]
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace(";", " ").split()
        if line.startswith(("#", "//")):
            named = _xyz_columns(parts) if not rows else None
            if named:
                cols = named
            continue
        try:
            vals = [float(parts[c]) for c in cols]
        except ValueError:
            if not rows:  # a header line such as "x,y,z" or "X Y Z R G B"
                cols = _xyz_columns(parts) or cols
                continue
            raise GeometryError(path, f"line {lineno}: not numbers: {line[:60]!r}") from None
        except IndexError:
            raise GeometryError(path, f"line {lineno}: needs x y z, got {len(parts)} values") from None
        rows.append(vals)
    if not rows:
        raise GeometryError(path, "no points")
    return Geometry(vertices=np.array(rows, dtype=np.float64))


# --- CAD: STEP / IGES (OpenCASCADE), 3MF, glTF, zip ---------------------------------------------------------

# chordal deviation of the tessellation: 0.05 mm is a twentieth of a grid cell, and a 500 mm part with fillets
# stays under a million triangles. The angle bound (0.5 rad, OpenCASCADE's usual) only adds segments where the
# chordal bound allows fewer, on radii under 1.6 mm: at 0.3 rad every hole under 4.5 mm radius had more segments
# than 0.05 mm needs, which cost a plate with 256 Ø6 holes 60 % more triangles and a third more kernel time for
# grids identical cell for cell at 1 and 0.5 mm (benchmarks/bench_cad.py, docs/grid.md)
STEP_TOLERANCE_MM = 0.05
STEP_ANGLE_RAD = 0.5
STEP_PARALLEL = True  # the kernel meshes faces on all cores: the same triangles, byte for byte, as one core's

_STEP_UNIT_NAMES = {"INCH": "in", "FOOT": "ft", "MILLIMETRE": "mm", "METRE": "m", "CENTIMETRE": "cm"}
_SI_PREFIX = {"$": "m", ".MILLI.": "mm", ".CENTI.": "cm", ".MICRO.": "um", ".KILO.": None, ".DECI.": None}


def step_length_unit(text: str) -> str | None:
    """The length unit a STEP file's geometric context assigns (GLOBAL_UNIT_ASSIGNED_CONTEXT), as a key of
    UNITS_TO_MM; None if it names none or one we do not know."""
    ctx = re.search(r"GLOBAL_UNIT_ASSIGNED_CONTEXT\s*\(\s*\(([^)]*)\)", text)
    if ctx:  # only the few entities the context names (reading all of a 1 MB file's took 0.2 s)
        refs = re.findall(r"#(\d+)", ctx.group(1))
        ents = {}
        for r in refs:
            m = re.search(rf"#{r}\s*=\s*(.*?);\s*(?=#\d+\s*=|ENDSEC)", text, flags=re.S)
            ents[r] = m.group(1) if m else ""
    else:
        ents = {m.group(1): m.group(2)
                for m in re.finditer(r"#(\d+)\s*=\s*(.*?);\s*(?=#\d+\s*=|ENDSEC)", text, flags=re.S)}
        refs = list(ents)
    for r in refs:
        body = ents.get(r, "")
        if "LENGTH_UNIT" not in body:
            continue
        conv = re.search(r"CONVERSION_BASED_UNIT\s*\(\s*'([^']*)'", body)
        if conv:
            return _STEP_UNIT_NAMES.get(conv.group(1).strip().upper())
        si = re.search(r"SI_UNIT\s*\(\s*([^,]*),\s*\.METRE\.", body)
        if si:
            return _SI_PREFIX.get(si.group(1).strip())
    return None


_IGES_UNITS = {1: "in", 2: "mm", 4: "ft", 6: "m", 9: "um", 10: "cm"}


def iges_length_unit(text: str) -> str | None:
    """The unit flag (global parameter 14) of an IGES file's global section."""
    lines = [ln[:72] for ln in text.splitlines() if len(ln) >= 73 and ln[72] == "G"]
    g = "".join(lines)
    params, i, delim = [], 0, ","
    if g.startswith("1H"):
        delim = g[2]
    while i < len(g) and len(params) < 15:
        m = re.match(r"\s*(\d+)H", g[i:])
        if m:  # a Hollerith string may hold the delimiter
            n = int(m.group(1))
            start = i + m.end()
            params.append(g[start:start + n])
            i = start + n
            j = g.find(delim, i)
            i = len(g) if j < 0 else j + 1
            continue
        j = g.find(delim, i)
        k = g.find(";", i)
        end = min(x for x in (j, k, len(g)) if x >= 0)
        params.append(g[i:end].strip())
        if end == k:
            break
        i = end + 1
    try:
        return _IGES_UNITS.get(int(float(params[13])))
    except (IndexError, ValueError):
        return None


def _tessellate(path: Path, kind: str, tol_mm: float) -> bytes:
    """The kernel's GLB of a STEP/IGES file, made in OpenCASCADE's own process (`workbench.cadkernel`): a
    timeout or a crash there is this file's one-line error."""
    from concurrent.futures import TimeoutError as FutureTimeout
    from concurrent.futures.process import BrokenProcessPool

    from . import cadkernel

    try:
        glb = cadkernel.tessellate(str(path), kind, float(tol_mm), STEP_ANGLE_RAD, STEP_PARALLEL)
    except FutureTimeout:
        cadkernel.drop(kill=True)
        raise GeometryError(path, f"OpenCASCADE did not finish tessellating in {cadkernel.TIMEOUT_S} s "
                                  "(try a coarser --tolerance)") from None
    except BrokenProcessPool:
        cadkernel.drop(kill=False)
        raise GeometryError(path, f"OpenCASCADE crashed reading this {kind.upper()} file") from None
    except Exception as exc:  # noqa: BLE001 - the kernel's own error is the file's problem
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GeometryError(path, f"OpenCASCADE could not read this {kind.upper()} file: {msg[:160]}") from None
    if not glb:
        raise GeometryError(path, f"OpenCASCADE could not read or tessellate this {kind.upper()} file")
    return glb


def _read_brep(path: Path, kind: str, tolerance_mm: float | None) -> Geometry:
    import importlib.util

    if importlib.util.find_spec("cascadio") is None:
        raise GeometryError(path, f"reading .{path.suffix.lstrip('.')} needs the OpenCASCADE binding: "
                                  "pip install cascadio")
    data = path.read_bytes()
    head = data[:4096].decode("latin-1", "replace")
    if kind == "step" and "ISO-10303-21" not in head:
        raise GeometryError(path, "not a STEP file (no ISO-10303-21 header)")
    glb = _tessellate(path, kind, STEP_TOLERANCE_MM if tolerance_mm is None else float(tolerance_mm))
    named = _kernel_glb_meshes(glb)
    if named is None:  # placements, instances or anything else beyond the plain layout: trimesh's reader
        import trimesh

        named = _scene_meshes(trimesh.load(io.BytesIO(glb), file_type="glb", process=False, force="scene"))
    text = data.decode("latin-1", "replace")
    if kind == "step":
        # the kernel converts the file's unit and writes glTF in metres, so the unit is the file's, not assumed
        # (a file without a unit record the kernel reads as mm)
        return _meshes_to_geometry(named, path, file_units=step_length_unit(text), read_as="mm",
                                   vertices_units="m")
    # for IGES the kernel's glTF holds millimetres (its IGES reader sets no length unit on the document)
    return _meshes_to_geometry(named, path, file_units=iges_length_unit(text), read_as="mm", vertices_units="mm")


_GLB_INDEX_TYPES = {5121: "<u1", 5123: "<u2", 5125: "<u4"}
_NODE_TRANSFORM_KEYS = ("matrix", "translation", "rotation", "scale")


def _kernel_glb_meshes(glb: bytes) -> list[tuple[str, _Placed]] | None:
    """(node name, vertices and faces) from the GLB the kernel writes, read with numpy alone: what
    `_scene_meshes(trimesh.load(...))` gives for it (importing trimesh was 0.6 of the first STEP's CPU seconds),
    or None when the file is not the plain layout (a node placed or a mesh instanced twice, names repeated, a
    primitive other than one list of triangles): trimesh then reads it."""
    import json
    import struct

    try:
        magic, _version, _length = struct.unpack_from("<4sII", glb, 0)
        json_len, json_type = struct.unpack_from("<II", glb, 12)
        if magic != b"glTF" or json_type != 0x4E4F534A:
            return None
        doc = json.loads(glb[20:20 + json_len])
        at = 20 + json_len
        bin_len, bin_type = struct.unpack_from("<II", glb, at)
        if bin_type != 0x004E4942:
            return None
        binary = memoryview(glb)[at + 8:at + 8 + bin_len]
        nodes, meshes = doc.get("nodes", []), doc.get("meshes", [])
        if any(k in n for n in nodes for k in _NODE_TRANSFORM_KEYS) or len(doc.get("buffers", [])) != 1:
            return None
        placed = [(i, n) for i, n in enumerate(nodes) if "mesh" in n]
        names = [n.get("name") for _, n in placed]
        if None in names or len(set(names)) != len(names) or len({n["mesh"] for _, n in placed}) != len(placed):
            return None

        def accessor(k: int, dtype: str, width: int) -> np.ndarray:
            a = doc["accessors"][k]
            view = doc["bufferViews"][a["bufferView"]]
            if "sparse" in a or view.get("byteStride", np.dtype(dtype).itemsize * width) != np.dtype(dtype).itemsize * width:
                raise ValueError("not packed")
            start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
            return np.frombuffer(binary, dtype=dtype, count=a["count"] * width, offset=start).reshape(-1, width)

        out = []
        for _, node in sorted(placed, key=lambda p: p[1]["mesh"]):  # trimesh's order: the meshes'
            prims = meshes[node["mesh"]]["primitives"]
            if len(prims) != 1 or prims[0].get("mode", 4) != 4 or "indices" not in prims[0]:
                return None
            prim = prims[0]
            pos = doc["accessors"][prim["attributes"]["POSITION"]]
            idx = doc["accessors"][prim["indices"]]
            if pos["componentType"] != 5126 or idx["componentType"] not in _GLB_INDEX_TYPES:
                return None
            v = accessor(prim["attributes"]["POSITION"], "<f4", 3).astype(np.float64)
            f = accessor(prim["indices"], _GLB_INDEX_TYPES[idx["componentType"]], 1).reshape(-1, 3).astype(np.int64)
            if len(f):
                out.append((str(node["name"]), _Placed(v, f)))
        return out
    except (KeyError, IndexError, TypeError, ValueError, struct.error):
        return None


def read_step(path: Path, tolerance_mm: float | None = None) -> Geometry:
    return _read_brep(path, "step", tolerance_mm)


def read_iges(path: Path, tolerance_mm: float | None = None) -> Geometry:
    return _read_brep(path, "iges", tolerance_mm)


_3MF_UNITS = {"micron": "um", "millimeter": "mm", "centimeter": "cm", "inch": "in", "foot": "ft", "meter": "m"}


def read_3mf(path: Path) -> Geometry:
    import zipfile
    from xml.etree import ElementTree

    import trimesh

    try:
        with zipfile.ZipFile(path) as z:
            model = next((n for n in z.namelist() if n.lower().endswith(".model")), None)
            if model is None:
                raise GeometryError(path, "not a 3MF file (no 3D model inside)")
            root = ElementTree.fromstring(z.read(model))
    except zipfile.BadZipFile:
        raise GeometryError(path, "not a 3MF file (not a zip archive)") from None
    unit_attr = (root.attrib.get("unit") or "millimeter").strip().lower()  # millimetre by the 3MF specification
    unit = _3MF_UNITS.get(unit_attr)
    if unit is None:
        raise GeometryError(path, f"3MF unit {unit_attr!r} is not one of {', '.join(_3MF_UNITS)}")
    scene = trimesh.load(str(path), file_type="3mf", process=False, force="scene")
    return _meshes_to_geometry(_scene_meshes(scene), path, file_units=unit)


def read_gltf(path: Path) -> Geometry:
    """glTF is metres and +y up by its specification: turned so that its up is our +z (the gripper's side)."""
    import trimesh

    scene = trimesh.load(str(path), process=False, force="scene")
    geom = _meshes_to_geometry(_scene_meshes(scene), path, file_units="m")
    v = geom.vertices
    geom.vertices = np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    return geom


_NOTES_TOO = {"txt", "csv"}  # point-list formats that in a zip from design are more often notes


def read_zip(path: Path, tolerance_mm: float | None = None) -> Geometry:
    """The one part inside a zip archive, read by the reader of its own extension."""
    import tempfile
    import zipfile

    from .geometry import read
    from .plugins import get_manager

    exts = {e for e in get_manager().formats() if e != "zip"}
    try:
        with zipfile.ZipFile(path) as z:
            names = [n for n in z.namelist() if not n.endswith("/") and "__MACOSX" not in n
                     and not Path(n).name.startswith(".") and Path(n).suffix.lower().lstrip(".") in exts]
            # a README.txt or a parts list .csv beside the model is not a second part
            shapes = [n for n in names if Path(n).suffix.lower().lstrip(".") not in _NOTES_TOO]
            names = shapes or names
            if not names:
                raise GeometryError(path, f"the zip holds no part (looked for {', '.join('.' + e for e in sorted(exts))})")
            if len(names) > 1:
                shown = ", ".join(names[:5]) + (" …" if len(names) > 5 else "")
                raise GeometryError(path, f"the zip holds {len(names)} parts ({shown}): unzip it and give one")
            with tempfile.TemporaryDirectory() as tmp:
                member = Path(tmp) / Path(names[0]).name
                member.write_bytes(z.read(names[0]))
                try:
                    geom = read(member, tolerance_mm)
                except GeometryError as exc:  # name the archive and the member, not a temporary file
                    raise GeometryError(path, f"{names[0]} in the zip: {exc.problem}") from None
    except zipfile.BadZipFile:
        raise GeometryError(path, "not a zip archive") from None
    geom.meta["zip_member"] = names[0]
    return geom


@hookimpl
def workbench_register_formats(register):
    for ext in ("stl", "obj", "off"):
        register(ext, read_mesh)
    for ext in ("step", "stp"):
        register(ext, read_step)
    for ext in ("iges", "igs"):
        register(ext, read_iges)
    register("3mf", read_3mf)
    for ext in ("glb", "gltf"):
        register(ext, read_gltf)
    register("zip", read_zip)
    register("ply", read_ply)
    register("pcd", read_pcd)
    for ext in ("xyz", "csv", "txt", "pts"):
        register(ext, read_xyz)
