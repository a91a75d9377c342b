"""Bad input tried systematically: random meshes and clouds through the builders, corrupted files through the
readers. The answer is a valid grid or the project's own error, never a crash, NaN or hang."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from workbench import builders, geometry
from workbench.errors import WorkbenchError
from workbench.geometry import Geometry
from workbench.grid import GridParams

coords = st.floats(-200, 200, allow_nan=False, allow_infinity=False, width=32)
FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def check_grid(g, z_lo, z_hi):
    assert g.count.shape == g.height_mm.shape and (g.count >= 0).all()
    occupied = g.count >= g.min_count
    assert np.isfinite(g.height_mm[occupied]).all()
    assert np.isnan(g.height_mm[~occupied]).all()
    if occupied.any():
        assert g.height_mm[occupied].min() >= z_lo - 1e-6 and g.height_mm[occupied].max() <= z_hi + 1e-6
    p = g.s_a_permeability(150)
    assert 0.0 <= p <= 1.0


@FAST
@given(v=arrays(np.float64, st.tuples(st.integers(3, 40), st.just(3)), elements=coords),
       seed=st.integers(0, 2**16), d=st.sampled_from([0.5, 1.0, 2.5]), builder=st.sampled_from(["raster", "sampled"]))
def test_random_meshes_give_valid_grids_or_our_error(v, seed, d, builder):
    rng = np.random.default_rng(seed)
    faces = rng.integers(0, len(v), size=(rng.integers(1, 60), 3))
    geom = Geometry(v, faces, source="random")
    try:
        geometry.validate(geom, "random")
        g = builders.build(geom, GridParams(d_grid_mm=d, builder=builder, n_points=5000))
    except WorkbenchError:
        return
    check_grid(g, v[:, 2].min(), v[:, 2].max())


@FAST
@given(v=arrays(np.float64, st.tuples(st.integers(1, 300), st.just(3)), elements=coords),
       q=st.floats(0, 1), min_count=st.integers(1, 4))
def test_random_point_clouds_give_valid_grids_or_our_error(v, q, min_count):
    geom = Geometry(v, None, source="cloud")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", geometry.UnitsWarning)  # tiny random clouds are expected here
            geometry.validate(geom, "cloud")
        g = builders.build(geom, GridParams(z_stat=q, min_count=min_count))
    except WorkbenchError:
        return
    check_grid(g, v[:, 2].min(), v[:, 2].max())


@pytest.fixture(scope="module")
def valid_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    m = trimesh.creation.icosphere(subdivisions=1, radius=30)
    out = {}
    for ext in ("stl", "ply", "obj", "off"):
        p = d / f"ok.{ext}"
        m.export(p)
        out[ext] = p.read_bytes()
    out["stl-ascii"] = trimesh.exchange.stl.export_stl_ascii(m).encode()
    return out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["stl", "stl-ascii", "ply", "obj", "off"]), data=st.data())
def test_fuzzed_files_never_crash_the_readers(valid_files, tmp_path, kind, data):
    raw = bytearray(valid_files[kind])
    ops = data.draw(st.lists(st.tuples(st.sampled_from(["flip", "cut", "insert"]), st.integers(0, len(raw) - 1),
                                       st.integers(0, 255)), min_size=1, max_size=6))
    for op, pos, byte in ops:
        pos = min(pos, max(len(raw) - 1, 0))
        if op == "flip" and raw:
            raw[pos] = byte
        elif op == "cut":
            raw = raw[:pos]
        else:
            raw[pos:pos] = bytes([byte]) * 7
    ext = "stl" if kind.startswith("stl") else kind
    path = tmp_path / f"fuzz.{ext}"
    path.write_bytes(bytes(raw))
    try:
        g = geometry.load(path)
    except WorkbenchError:
        return
    assert np.isfinite(g.vertices).all() and len(g.vertices) > 0
    try:
        grid = builders.build(g, GridParams(d_grid_mm=2.0))
    except WorkbenchError:  # e.g. a flipped exponent made the part kilometres wide
        return
    check_grid(grid, g.vertices[:, 2].min(), g.vertices[:, 2].max())
