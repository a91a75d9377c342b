"""Shape generators: registered through the hook, deterministic, closed, and shaped as their names say."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from workbench.geometry import Geometry
from workbench.grid import GridParams
from workbench.plugins import get_manager


def shapes():
    return get_manager().shapes()


def grid_of(mesh, builder="raster", **kw):
    from workbench import builders

    geom = Geometry(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), "generated")
    return builders.build(geom, GridParams(builder=builder, **kw))


def height_at(grid, x_mm, y_mm):
    ix = int(round((x_mm - grid.origin_mm[0]) / grid.d_grid_mm))
    iy = int(round((y_mm - grid.origin_mm[1]) / grid.d_grid_mm))
    return float(grid.height_mm[iy, ix])


# small but representative parameters for every generator (fast)
CASES = [
    ("plate", {"width_mm": 120.0}),
    ("disc", {"diameter_mm": 70.0}),
    ("cuboid", {"side_mm": 60.0}),
    ("tetrahedron", {"form": "convex"}),
    ("tetrahedron", {"form": "concave"}),
    ("corrugated", {"period_mm": 10.0, "width_mm": 60.0, "depth_mm": 40.0}),
    ("corrugated", {"period_mm": 30.0, "profile": "triangle"}),
    ("beads", {"diameter_mm": 10.0, "spacing": 0.2, "width_mm": 50.0}),
    ("beads", {"diameter_mm": 10.0, "spacing": 0.0, "width_mm": 50.0}),
    ("cylinder", {"diameter_mm": 100.0}),
    ("cylinder", {"diameter_mm": 100.0, "form": "concave"}),
    ("edge", {"angle_deg": 60.0}),
    ("edge", {"angle_deg": 120.0, "form": "concave"}),
    ("orb", {"diameter_mm": 100.0}),
    ("orb", {"diameter_mm": 100.0, "form": "concave"}),
    ("cone", {"angle_deg": 90.0}),
    ("cone", {"angle_deg": 100.0, "form": "concave"}),
    ("pyramid", {"angle_deg": 120.0}),
    ("pyramid", {"angle_deg": 90.0, "form": "concave"}),
    ("perforated_plate", {"region": "under"}),
    ("perforated_plate", {"hole_diameter_mm": 10.0, "pitch_mm": 25.0, "region": "outside"}),
    ("step", {"radius_mm": 5.0}),
    ("egg_crate", {"period_mm": 20.0, "width_mm": 60.0}),
    ("plate", {"width_mm": 120.0, "pedestal_height_mm": 40.0}),
    ("beads", {"diameter_mm": 10.0, "width_mm": 40.0, "pedestal_height_mm": 40.0, "pedestal_diameter_mm": 20.0}),
]


def test_every_family_is_registered_through_the_hook():
    import workbench_shapes
    from workbench_shapes.generators import GENERATORS

    names = set(shapes())
    assert {c[0] for c in CASES} <= names
    assert set(workbench_shapes.NAMES) == set(GENERATORS) <= names  # the lazy names match the generators


@pytest.mark.parametrize("name,params", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_deterministic_and_closed(name, params):
    a = shapes()[name](**params)
    b = shapes()[name](**params)
    sa, sb = a.export(file_type="stl"), b.export(file_type="stl")
    assert hashlib.sha256(sa).digest() == hashlib.sha256(sb).digest()
    assert a.is_watertight and a.is_winding_consistent and a.volume > 0
    import io

    import trimesh

    back = trimesh.load(io.BytesIO(sa), file_type="stl")  # still closed as the file others read
    assert back.is_watertight and back.is_volume
    lo, hi = a.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-4)  # stands on z = 0
    if name != "tetrahedron" or params.get("form") == "concave":
        assert (lo[:2] + hi[:2]) == pytest.approx([0.0, 0.0], abs=1e-3)  # centred in x-y


def test_flat_plate_larger_than_gripper_has_no_permeable_cell_on_its_pedestal():
    plate = shapes()["plate"](width_mm=200.0, depth_mm=200.0, thickness_mm=10.0, pedestal_height_mm=40.0)
    for builder in ("raster", "sampled"):
        g = grid_of(plate, builder, n_points=400_000)
        n_total, n_perm = g.count_in_disc(150.0)
        assert n_total > 17000 and n_perm == 0
        cut = g.cut(150.0)
        h = cut.height_mm[np.isfinite(cut.height_mm)]
        # the pedestal's top is fused away: nothing pulls a cell below the plate's top at z = 50
        assert h.min() == pytest.approx(50.0, abs=1e-3) and h.max() == pytest.approx(50.0, abs=1e-3)


def test_pedestal_is_hidden_under_a_small_part():
    disc = shapes()["disc"](diameter_mm=70.0, pedestal_height_mm=40.0, pedestal_diameter_mm=50.0)
    g = grid_of(disc, "sampled", n_points=200_000)
    h = g.height_mm[np.isfinite(g.height_mm)]
    assert h.min() == pytest.approx(50.0, abs=1e-3)
    n_total, n_perm = g.count_in_disc(150.0)
    # the 70 mm disc covers (70/150)^2 of the gripper disc, plus the ring of 1 mm cells its rim cuts through
    assert (70 / 150) ** 2 <= (n_total - n_perm) / n_total <= (72 / 150) ** 2


def test_corrugated_period_and_height():
    m = shapes()["corrugated"](period_mm=30.0, height_mm=15.0, profile="sine", base_mm=10.0)
    g = grid_of(m, z_stat=0.5)
    assert height_at(g, 0, 0) == pytest.approx(25.0, abs=0.1)  # a crest over the centre
    assert height_at(g, 30, 20) == pytest.approx(25.0, abs=0.1)  # one period on
    assert height_at(g, 15, -20) == pytest.approx(10.0, abs=0.1)  # a trough half a period on
    assert height_at(g, 5, 0) == pytest.approx(10 + 7.5 * (1 + math.cos(math.pi / 3)), abs=0.1)  # a sine
    t = shapes()["corrugated"](period_mm=10.0, height_mm=5.0, profile="triangle", base_mm=10.0)
    gt = grid_of(t, z_stat=0.5)
    assert height_at(gt, 2.0, 0) == pytest.approx(13.0, abs=0.2)  # straight flanks: 15 - 5 * 2 / 5


def test_beads_are_hemispheres_on_a_plate():
    m = shapes()["beads"](diameter_mm=30.0, spacing=0.2, width_mm=200.0, thickness_mm=10.0)
    g = grid_of(m, z_stat=0.5)
    assert height_at(g, 0, 0) == pytest.approx(25.0, abs=0.1)  # bead top over the centre
    assert height_at(g, 36, 36) == pytest.approx(25.0, abs=0.1)  # the next bead, pitch 36 mm
    assert height_at(g, 18, 18) == pytest.approx(10.0, abs=0.05)  # the plate between beads
    assert height_at(g, 9, 0) == pytest.approx(10 + math.sqrt(15**2 - 9**2), abs=0.3)  # spherical
    assert height_at(g, 72, -72) == pytest.approx(25.0, abs=0.1)  # two pitches out: the last whole bead
    assert height_at(g, 96, 0) == pytest.approx(10.0, abs=0.05)  # a third would overhang the plate: none
    assert len(m.split(only_watertight=False)) == 1  # beads and plate are one solid


def test_edges_orbs_and_cylinders_have_their_angles_and_radii():
    e = grid_of(shapes()["edge"](angle_deg=90.0, span_mm=160.0, base_mm=10.0), z_stat=0.5)
    assert height_at(e, 40, 0) == pytest.approx(10 + 40 * math.tan(math.radians(45)), abs=0.3)
    e60 = grid_of(shapes()["edge"](angle_deg=60.0, form="concave", span_mm=160.0, base_mm=10.0), z_stat=0.5)
    assert height_at(e60, 0, 0) == pytest.approx(10.0, abs=0.6)  # the groove's bottom
    assert height_at(e60, 40, 0) == pytest.approx(10 + 40 * math.tan(math.radians(60)), abs=0.5)
    o = grid_of(shapes()["orb"](diameter_mm=100.0, base_mm=10.0), z_stat=0.5)
    assert height_at(o, 30, 0) == pytest.approx(10 + 40.0, abs=0.3)
    oc = grid_of(shapes()["orb"](diameter_mm=150.0, form="concave", base_mm=10.0), z_stat=0.5)
    assert height_at(oc, 45, 0) == pytest.approx(85 - 60.0, abs=0.3)  # top 85, sqrt(75^2 - 45^2) = 60 deep
    c = grid_of(shapes()["cylinder"](diameter_mm=200.0, base_mm=10.0), z_stat=0.5)
    assert height_at(c, 60, 33) == pytest.approx(10 + 80.0, abs=0.3)
    assert height_at(c, 60, -71) == pytest.approx(10 + 80.0, abs=0.3)  # constant along the axis


def test_tetrahedron_is_a_cube_corner():
    m = shapes()["tetrahedron"](base_side_mm=160.0, form="convex", base_mm=10.0)
    apex = m.vertices[np.argmax(m.vertices[:, 2])]
    assert apex[:2] == pytest.approx([0.0, 0.0], abs=1e-6)
    edges = m.vertices[np.isclose(m.vertices[:, 2], 10.0)] - apex
    assert len(edges) == 3
    u = edges / np.linalg.norm(edges, axis=1, keepdims=True)
    assert u @ u.T == pytest.approx(np.eye(3), abs=1e-9)  # three right angles at the apex


def test_perforations_are_where_asked():
    under = grid_of(shapes()["perforated_plate"](hole_diameter_mm=10.0, pitch_mm=25.0, region="under"))
    outside = grid_of(shapes()["perforated_plate"](hole_diameter_mm=10.0, pitch_mm=25.0, region="outside"))
    assert under.s_a_permeability(95.0) > 0 and outside.s_a_permeability(95.0) == 0
    assert outside.s_a_permeability(150.0) > 0
    assert np.isnan(height_at(under, 0, 0)) and np.isnan(height_at(outside, 50, 25))


def test_bad_parameters_are_value_errors():
    with pytest.raises(ValueError):
        shapes()["edge"](angle_deg=190.0)
    with pytest.raises(ValueError):
        shapes()["cylinder"](form="wobbly")
    with pytest.raises(ValueError):
        shapes()["perforated_plate"](region="nowhere")
