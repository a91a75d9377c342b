"""Holes through a part versus the uncovered margin, and the gate's two rules on known parts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import assess, gripper, openings
from workbench.geometry import Geometry
from workbench.grid import GridParams, from_heights
from workbench.methods import Method

G = gripper.get("default")  # 150 mm gripper, 95 mm porous area


def field(d=1.0, half_mm=110):
    x = np.arange(-half_mm, half_mm + d, d)
    return np.meshgrid(x, x), x[0]


def plate_with_holes(centres, hole_diameter_mm=4.0, side_mm=200.0):
    (X, Y), x0 = field()
    h = np.where((np.abs(X) <= side_mm / 2) & (np.abs(Y) <= side_mm / 2), 10.0, np.nan)
    for cx, cy in centres:
        h[np.hypot(X - cx, Y - cy) <= hole_diameter_mm / 2] = np.nan
    return from_heights(h, 1.0, (x0, x0))


def ring(n, radius_mm, phase=0.0):
    """n hole centres on a circle, on cell centres (so each 4 mm hole is 13 cells of the 1 mm grid)."""
    a = 2 * math.pi * np.arange(n) / n + phase
    return list(zip(np.rint(radius_mm * np.cos(a)), np.rint(radius_mm * np.sin(a))))


TWENTY_UNDER = ring(12, 35.0) + ring(8, 20.0, 0.2)  # 20 holes of 4 mm, all within the 95 mm porous disc
TWENTY_OUTSIDE = ring(20, 60.0)  # under the cushion ring: 49.5 .. 73 mm from the centre


def square(side_mm):
    (X, Y), x0 = field()
    return from_heights(np.where((np.abs(X) <= side_mm / 2) & (np.abs(Y) <= side_mm / 2), 10.0, np.nan), 1.0,
                        (x0, x0))


class Fixed(Method):
    """A method that always answers C = 0.3 (well above the 0.15 threshold)."""

    name = "fixed"
    description = "C = 0.3"

    def predict(self, grid, gripper, state=None, dp_bar=None):
        return self.answer(0.3, gripper, dp_bar)


def finish(grid, g=G, geom=None):
    pred = Fixed().predict(grid, g)
    return assess.finish(pred, g, grid.s_a_permeability(g.porous_diameter_mm), assess.Options(),
                         openings.measure(grid, g, geom))


def test_twenty_4mm_holes_under_the_porous_area_are_holes_and_reject_the_part():
    grid = plate_with_holes(TWENTY_UNDER)
    op = openings.measure(grid, G)
    assert op["n_holes"] == 20 and op["source"] == "grid"
    assert op["porous"]["margin_mm2"] == 0.0 and op["rest"]["holes_mm2"] == 0.0
    assert op["porous"]["holes_mm2"] == pytest.approx(20 * 13.0)  # 13 cell centres within 2 mm of each centre
    assert op["porous"]["holes_fraction"] == pytest.approx(260 / op["porous"]["area_mm2"])
    assert op["porous"]["holes_fraction"] < G.gate_max_porous_permeability  # today's 10 % rule let it through
    p = finish(grid)
    assert p.c_combined == 0.0 and p.graspable is False and p.decision == "reject"
    assert p.details["gate"]["ungated_c_combined"] == 0.3
    assert "holes" in p.details["gate"]["reason"] and p.details["gate"]["openings"]["n_holes"] == 20


def test_the_same_holes_under_the_cushion_ring_leave_the_part_graspable():
    grid = plate_with_holes(TWENTY_OUTSIDE)
    op = openings.measure(grid, G)
    assert op["n_holes"] == 0 and op["porous"]["holes_mm2"] == 0.0
    assert op["rest"]["holes_mm2"] == pytest.approx(20 * 13.0)
    assert op["rest"]["holes_fraction"] == pytest.approx(260 / op["rest"]["area_mm2"])
    p = finish(grid)
    assert p.c_combined == 0.3 and p.graspable is True and p.decision == "grasp"


@pytest.mark.parametrize("side", [100, 120])
def test_cuboids_covering_the_porous_area_are_unchanged(side):
    grid = square(side)
    op = openings.measure(grid, G)
    assert op["n_holes"] == 0 and op["porous"]["holes_mm2"] == 0.0 and op["rest"]["holes_mm2"] == 0.0
    assert op["porous"]["margin_mm2"] == 0.0 and op["rest"]["margin_mm2"] > 0  # the part ends under the cushion
    p = finish(grid)
    assert p.c_combined == 0.3 and p.details["gate"]["passed"] is True


def test_a_part_ending_inside_the_porous_area_keeps_the_10_percent_rule():
    for side, passed in ((88, True), (60, False)):  # 88 mm: the disc's edges stick out a few %; 60 mm: ~48 %
        grid = square(side)
        op = openings.measure(grid, G)
        assert op["n_holes"] == 0 and op["porous"]["holes_mm2"] == 0.0 and op["porous"]["margin_mm2"] > 0
        assert finish(grid).details["gate"]["passed"] is passed


def test_a_slot_open_to_the_part_edge_is_margin_a_closed_slot_a_hole():
    (X, Y), x0 = field()
    base = np.where((np.abs(X) <= 100) & (np.abs(Y) <= 100), 10.0, np.nan)
    open_slot, closed_slot = base.copy(), base.copy()
    open_slot[(np.abs(Y) <= 1) & (X >= 0)] = np.nan  # from the centre out through the plate's edge
    closed_slot[(np.abs(Y) <= 1) & (X >= 0) & (X <= 90)] = np.nan  # ends 10 mm short of the edge
    op_open = openings.measure(from_heights(open_slot, 1.0, (x0, x0)), G)
    op_closed = openings.measure(from_heights(closed_slot, 1.0, (x0, x0)), G)
    assert op_open["n_holes"] == 0 and op_open["porous"]["margin_mm2"] == pytest.approx(3 * 48)
    assert op_closed["n_holes"] == 1 and op_closed["porous"]["holes_mm2"] == pytest.approx(3 * 48)
    assert op_closed["rest"]["holes_mm2"] == pytest.approx(28 + 2 * 27)  # 48 .. 75 mm of the slot, under the cushion


def test_a_single_open_cell_is_below_the_noise_floor():
    grid = plate_with_holes([(0.0, 0.0)], hole_diameter_mm=1.0)  # one cell centre within 0.5 mm
    op = openings.measure(grid, G)
    assert openings.noise_floor_mm2(1.0) == 2.0
    assert op["n_holes"] == 0 and op["holes_below_floor_mm2"] == 1.0
    assert finish(grid).details["gate"]["passed"] is True


def test_masks_split_the_open_cells_for_the_picture():
    grid = plate_with_holes(TWENTY_UNDER, side_mm=130.0)  # the plate ends under the cushion: a margin there
    cut, holes, margin = openings.masks(grid, G)
    assert holes.shape == cut.shape == margin.shape
    assert holes.sum() == 20 * 13 and margin.sum() > 0 and not (holes & margin).any()
    assert ((holes | margin) == (cut.permeable & cut.inside_mask)).all()


# -- exact areas from a mesh's top-face outline ------------------------------------------------------------------
def _mesh_geom(mesh, name):
    return Geometry(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), name, f"test-{name}")


def _grid(geom):
    from workbench import builders

    grid = builders.build(geom, GridParams())
    grid.meta["source_hash"] = geom.content_hash
    return grid


def _ngon_area(r, n):
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


@pytest.fixture(scope="module")
def holed_plate():
    """A 160 mm plate, 5 mm thick, with four 10 mm holes under the porous area and one under the cushion."""
    import workbench_shapes.meshes as M

    centres = [(20.0, 0.0), (-20.0, 0.0), (0.0, 25.0), (0.0, -30.0), (60.0, 0.0)]
    cutters = [M.cylinder_z(5.0, -1.0, 6.0, sections=48, xy_mm=c) for c in centres]
    return _mesh_geom(M.difference(M.block(160, 160, 0, 5, cell_mm=20), cutters), "holed")


def test_exact_hole_areas_from_the_mesh_outline_within_2_percent(holed_plate):
    import shapely

    op = openings.measure(_grid(holed_plate), G, holed_plate)
    assert op["source"] == "mesh outline" and op["n_holes"] == 4
    assert op["porous"]["holes_mm2"] == pytest.approx(4 * _ngon_area(5.0, 48), rel=0.02)
    assert op["rest"]["holes_mm2"] == pytest.approx(_ngon_area(5.0, 48), rel=0.02)
    disc = shapely.Point(0, 0).buffer(47.5, quad_segs=256).area
    assert op["porous"]["area_mm2"] == pytest.approx(disc, rel=1e-6)
    assert op["porous"]["holes_fraction"] == pytest.approx(4 * _ngon_area(5.0, 48) / disc, rel=0.02)
    grid_only = openings.measure(_grid(holed_plate), G)
    assert grid_only["porous"]["holes_mm2"] < 0.95 * op["porous"]["holes_mm2"]  # the grid loses the hole walls


def test_a_ring_gap_is_a_hole_and_its_exact_area_is_the_annulus():
    import trimesh
    import workbench_shapes.meshes as M

    outer = M.difference(M.block(160, 160, 0, 5, cell_mm=20), [M.cylinder_z(30.0, -1.0, 6.0, sections=96)])
    geom = _mesh_geom(trimesh.util.concatenate([outer, M.cylinder_z(25.0, 0.0, 5.0, sections=96)]), "ring-gap")
    op = openings.measure(_grid(geom), G, geom)
    assert op["n_holes"] == 1
    assert op["porous"]["holes_mm2"] == pytest.approx(_ngon_area(30.0, 96) - _ngon_area(25.0, 96), rel=0.02)
    assert op["porous"]["margin_mm2"] == pytest.approx(0.0, abs=1e-6)


def test_one_2mm_hole_is_above_the_floor_on_a_mesh_and_below_it_on_the_grid():
    """A 2 mm hole (3.1 mm²) exceeds the 2 mm² floor when its area is exact: without pump data the part is
    rejected. The 1 mm raster reads it as 0-1 open cells, which the grid cannot tell from noise."""
    import workbench_shapes.meshes as M

    geom = _mesh_geom(M.difference(M.block(160, 160, 0, 5, cell_mm=20),
                                   [M.cylinder_z(1.0, -1.0, 6.0, sections=48, xy_mm=(0.3, 0.1))]), "one-2mm")
    grid = _grid(geom)
    exact = openings.measure(grid, G, geom)
    assert exact["n_holes"] == 1 and exact["porous"]["holes_mm2"] == pytest.approx(_ngon_area(1.0, 48), rel=0.02)
    assert finish(grid, geom=geom).decision == "reject"
    assert openings.measure(grid, G)["n_holes"] == 0


def test_predict_reports_openings_and_rejects_a_holed_plate(holed_plate):
    res = assess.assess(holed_plate, G, [Fixed(), *assess.instantiate(["permeability"])])
    assert res["openings"]["n_holes"] == 4 and res["openings"]["source"] == "mesh outline"
    fixed, perm = res["predictions"]["fixed"], res["predictions"]["permeability"]
    assert fixed.decision == "reject" and fixed.c_combined == 0.0
    assert perm.graspable is False and "holes" in perm.details["summary"]
    assert perm.details["mask_holes"].sum() > 0


def test_the_permeability_layer_draws_holes_apart_from_the_margin():
    from workbench.tui.picture import display_grid, method_masks, picture

    grid = plate_with_holes(TWENTY_UNDER, side_mm=130.0)
    pred = assess.instantiate(["permeability"])[0].predict(grid, G)
    shown = display_grid(grid, G)
    masks = method_masks(pred.details, grid, G, shown)
    assert set(masks) == {"holes", "margin"} and masks["holes"].sum() == 20 * 13
    rgb, legend = picture(shown, G, {"height": True, "permeable": True, "circles": True}, masks)
    colours = dict(legend)
    assert colours["holes cells"] != colours["margin cells"]
    iy, ix = np.argwhere(masks["holes"])[0]
    r = shown.radius_mm()
    jy, jx = np.argwhere(masks["margin"] & (np.abs(r - 70) < 1))[0]  # between the circles the picture draws
    assert rgb.shape[:2] == shown.shape
    assert tuple(rgb[iy, ix][:3]) == tuple(colours["holes cells"])
    assert tuple(rgb[jy, jx][:3]) == tuple(colours["margin cells"])


def test_the_issue_plate_twenty_4mm_holes_as_a_mesh_reads_3_5_percent_and_is_rejected():
    import workbench_shapes.meshes as M

    cutters = [M.cylinder_z(2.0, -1.0, 6.0, sections=48, xy_mm=c) for c in TWENTY_UNDER]
    # 160 mm covers the gripper's disc as the issue's 200 mm plate does, and rasterises faster
    geom = _mesh_geom(M.difference(M.block(160, 160, 0, 5, cell_mm=20), cutters), "twenty-4mm")
    grid = _grid(geom)
    op = openings.measure(grid, G, geom)
    assert op["n_holes"] == 20 and op["porous"]["holes_fraction"] == pytest.approx(0.035, abs=0.001)
    assert openings.measure(grid, G)["porous"]["holes_fraction"] < 0.03  # the grid's reading
    p = finish(grid, geom=geom)
    assert p.decision == "reject" and p.c_combined == 0.0
