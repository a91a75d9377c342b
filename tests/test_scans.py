"""Scanner point clouds: the top surface of an all-round cloud, stitched partial views, recentring, coverage."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from workbench import assess, builders, clouds, stitch
from workbench import gripper as gripper_mod
from workbench.errors import GeometryError
from workbench.geometry import Geometry
from workbench.grid import GridParams


def _box_cloud_all_round(size=(92.0, 92.0, 20.0), per_mm2=3.0, seed=0):
    box = trimesh.creation.box(size)
    box.apply_translation((0, 0, size[2] / 2))
    pts, _ = trimesh.sample.sample_surface(box, int(box.area * per_mm2), seed=seed)
    return box, np.asarray(pts)


def test_an_all_round_cloud_is_detected_and_a_top_only_one_is_not():
    _, pts = _box_cloud_all_round()
    assert clouds.covers_more_than_top(pts)
    top = pts[pts[:, 2] > 19.999]
    assert not clouds.covers_more_than_top(top)


def test_the_top_surface_of_an_all_round_cloud_grids_as_the_stl_and_gives_the_same_c():
    box, pts = _box_cloud_all_round()
    kept, report = clouds.prepare(pts)
    assert report.surface == "top" and report.all_round and report.dropped_below_top > 0.5 * len(pts)
    mesh = Geometry(np.asarray(box.vertices, float), np.asarray(box.faces), "box.stl", "box-mesh")
    cloud_all = Geometry(pts, None, "box.xyz", "box-all")
    cloud_top = Geometry(kept, None, "box.xyz", "box-top")
    p = GridParams()
    g_mesh, g_top = builders.build(mesh, p), builders.build(cloud_top, p)
    # the same cells covered, the same heights (the box's top at 20 mm)
    assert abs(int((g_mesh.count > 0).sum()) - int((g_top.count > 0).sum())) <= 0.02 * (g_mesh.count > 0).sum()
    assert np.nanmedian(g_top.height_mm) == pytest.approx(20.0, abs=0.05)
    g = gripper_mod.get("default")
    (acs,) = assess.instantiate(["acs"])
    c_mesh = assess.predict_one(acs, mesh, g).c_combined
    c_top = assess.predict_one(acs, cloud_top, g).c_combined
    c_all = assess.predict_one(acs, cloud_all, g).c_combined
    assert c_top == pytest.approx(c_mesh, abs=0.02)
    assert abs(c_all - c_mesh) > abs(c_top - c_mesh)  # why the top surface is kept


def test_surface_all_grids_every_point():
    _, pts = _box_cloud_all_round(per_mm2=1.0)
    kept, report = clouds.prepare(pts, surface="all")
    assert len(kept) == len(pts) and report.surface == "all" and report.all_round
    assert any("gridded as it is" in n for n in report.notes())
    with pytest.raises(ValueError):
        clouds.prepare(pts, surface="bottom")


def test_a_georeferenced_cloud_grids_the_same_as_its_recentred_copy():
    rng = np.random.default_rng(3)
    local = np.column_stack([rng.uniform(-60, 60, 40_000), rng.uniform(-40, 40, 40_000), rng.uniform(0, 2, 40_000)])
    far = local + np.array([665_187_000.0, 5_648_349_000.0, 312_000.0])  # metres of UTM, in mm
    moved, report = clouds.prepare(far)
    assert any(report.offset_mm) and "georeferenced" in report.notes()[0]
    again, _ = clouds.prepare(local)
    p = GridParams()
    g_far = builders.build(Geometry(moved, None, "far.xyz", "far"), p)
    g_loc = builders.build(Geometry(again, None, "loc.xyz", "loc"), p)
    assert g_far.count.shape == g_loc.count.shape
    assert np.array_equal(g_far.count, g_loc.count)
    np.testing.assert_allclose(g_far.height_mm - np.nanmin(g_far.height_mm),
                               g_loc.height_mm - np.nanmin(g_loc.height_mm), atol=1e-6)


def test_outlier_removal_drops_stray_points_and_says_how_many():
    rng = np.random.default_rng(4)
    surface = np.column_stack([rng.uniform(0, 100, 20_000), rng.uniform(0, 100, 20_000), np.zeros(20_000)])
    strays = rng.uniform(0, 100, (25, 3)) + np.array([0, 0, 40.0])
    kept, report = clouds.prepare(np.vstack([surface, strays]), outliers=True)
    assert report.outliers_removed >= 25 and report.outliers_removed < 100
    assert kept[:, 2].max() < 1.0
    assert "removed" in " ".join(report.notes())


def test_coverage_counts_under_sampled_cells_and_says_when_they_could_change_the_gate():
    from workbench.grid import from_heights

    h = np.zeros((151, 151))
    yy, xx = np.mgrid[-75:76, -75:76]
    h[(xx**2 + yy**2) <= 12**2] = np.nan  # an unseen patch of 24 mm in the centre: 6 % of the 95 mm area
    grid = from_heights(h, 1.0, origin_mm=(-75.0, -75.0))
    cov = clouds.coverage_summary(grid, 150.0, 95.0)
    assert cov["porous"]["share"] == pytest.approx(np.pi * 12**2 / (np.pi * 47.5**2), rel=0.1)
    assert cov["disc"]["share"] < cov["porous"]["share"]
    assert clouds.scan_hint(grid, 95.0) == "scan more of the centre"


def _lattice_plate(hole_radius_mm: float = 0.0, at=(0.0, 0.0)):
    """A 200 mm plate's top seen on a regular 0.5 mm lattice (a camera's pixels), with a patch left unseen."""
    x, y = np.meshgrid(np.arange(-100, 100.01, 0.5), np.arange(-100, 100.01, 0.5))
    keep = (x - at[0]) ** 2 + (y - at[1]) ** 2 > hole_radius_mm**2
    return np.column_stack([x[keep], y[keep], np.full(keep.sum(), 5.0)])


def test_an_unseen_patch_of_a_scan_asks_for_a_rescan_instead_of_calling_the_part_leaky():
    g = gripper_mod.get("default")
    seen = assess.assess(Geometry(_lattice_plate(), None, "full.xyz", "lattice-full"), g, ["acs"])
    assert seen["predictions"]["acs"].graspable and seen["predictions"]["acs"].details["gate"]["passed"]
    assert seen["grid"]["coverage"]["porous"]["under_sampled"] == 0
    res = assess.assess(Geometry(_lattice_plate(12.0), None, "gap.xyz", "lattice-gap"), g, ["acs"])
    p = res["predictions"]["acs"]
    gate = p.details["gate"]
    assert res["openings"]["unseen"] and gate["unknown"] and not gate["passed"]
    assert p.c_combined == 0.0 and p.decision == "test"  # closed (C 0) until a rescan or a pull says which
    assert not p.graspable
    assert "unseen" in gate["reason"] and "scan more of the centre" in gate["reason"]
    assert res["grid"]["coverage"]["porous"]["share"] == pytest.approx(144 / 47.5**2, rel=0.15)
    # a gap that the margin rule alone rejects stays a reject: the unknown cells cannot save it
    gap = _lattice_plate(12.0)
    far = gap[np.abs(gap[:, 1]) <= 30]  # a 60 mm strip: the porous area's margin is open whatever the gap is
    res = assess.assess(Geometry(far, None, "half.xyz", "lattice-half"), g, ["acs"])
    assert res["predictions"]["acs"].decision == "reject"


def _asymmetric_part():
    a = trimesh.creation.box((120, 80, 20))
    a.apply_translation((0, 0, 10))
    b = trimesh.creation.cylinder(radius=15, height=15)
    b.apply_translation((30, 15, 27.5))
    c = trimesh.creation.box((30, 20, 10))
    c.apply_translation((-35, -20, 25))
    w = trimesh.creation.box((40, 50, 12))
    w.apply_translation((-80, 15, 6))
    return trimesh.util.concatenate([a, b, c, w])


def _view(mesh, direction, n, seed):
    """What a camera looking along -direction sees: points on faces turned towards it."""
    pts, fi = trimesh.sample.sample_surface(mesh, n, seed=seed)
    d = np.asarray(direction, float)
    return np.asarray(pts)[mesh.face_normals[fi] @ (d / np.linalg.norm(d)) > 0.2]


def test_three_partial_views_with_known_transforms_stitch_back_to_the_part():
    rng = np.random.default_rng(1)
    mesh = _asymmetric_part()
    views, truth = [], []
    for i, d in enumerate([(0.5, 0, 1), (-0.5, 0.3, 1), (0, -0.6, 1)]):
        p = _view(mesh, d, 150_000, seed=10 + i)
        t = np.eye(4)
        if i:
            t[:3, :3] = Rotation.from_euler("xyz", rng.uniform(-25, 25, 3), degrees=True).as_matrix()
            t[:3, 3] = rng.uniform(-40, 40, 3)
        views.append((f"scan{i}.ply", stitch.apply(t, p) + rng.normal(0, 0.1, p.shape)))
        truth.append((p, t))
    merged, regs = stitch.stitch(views)
    assert [r.source for r in regs] == ["scan0.ply", "scan1.ply", "scan2.ply"]
    for (p, t), r in zip(truth, regs):
        back = stitch.apply(r.transform, stitch.apply(t, p))
        assert np.sqrt(((back - p) ** 2).sum(axis=1).mean()) < 1.0
        assert r.fitness >= stitch.MIN_FITNESS and r.rmse_mm <= stitch.MAX_RMSE_MM
    # the merged cloud is the part: every merged point lies on its surface, and it covers all three views
    from scipy.spatial import cKDTree

    surface = np.asarray(trimesh.sample.sample_surface(mesh, 400_000, seed=99)[0])
    dist, _ = cKDTree(surface).query(merged[::20])
    assert np.median(dist) < 0.3
    assert merged[:, 0].min() < -95 and merged[:, 0].max() > 55


def test_a_scan_that_does_not_register_is_refused_with_its_numbers():
    rng = np.random.default_rng(2)
    mesh = _asymmetric_part()
    good = _view(mesh, (0, 0, 1), 60_000, seed=1)
    other = trimesh.creation.icosphere(subdivisions=3, radius=30)
    unrelated = np.asarray(trimesh.sample.sample_surface(other, 30_000, seed=2)[0]) + rng.uniform(-200, 200, 3)
    with pytest.raises(GeometryError, match=r"other\.ply.*does not register.*fitness"):
        stitch.stitch([("good.ply", good), ("other.ply", unrelated)])
    with pytest.raises(GeometryError, match="at least two"):
        stitch.stitch([("good.ply", good)])


def test_extra_columns_are_ignored_and_a_header_names_x_y_z(tmp_path):
    from workbench import geometry

    rng = np.random.default_rng(5)
    xyz = np.column_stack([rng.uniform(0, 80, 5000), rng.uniform(0, 60, 5000), rng.uniform(0, 1, 5000)])
    rgb = rng.integers(0, 255, (5000, 3))
    plain = tmp_path / "plain.xyz"
    np.savetxt(plain, xyz, fmt="%.4f")
    with_colour = tmp_path / "colour.txt"  # x y z r g b, no header: the first three columns
    np.savetxt(with_colour, np.column_stack([xyz, rgb]), fmt="%.4f")
    colour_first = tmp_path / "colour_first.csv"  # a header says where x, y and z are
    np.savetxt(colour_first, np.column_stack([rgb, xyz]), fmt="%.4f", delimiter=",", header="r,g,b,x,y,z",
               comments="")
    commented = tmp_path / "cc.txt"  # CloudCompare's "//X Y Z R G B" header
    np.savetxt(commented, np.column_stack([rgb, xyz]), fmt="%.4f", header="//R G B X Y Z", comments="")
    ref = geometry.load(plain).vertices
    for f in (with_colour, colour_first, commented):
        np.testing.assert_allclose(geometry.load(f).vertices, ref)


def _write_ply(path, points):
    trimesh.PointCloud(points).export(path)
    return path


def test_predict_stitch_merges_scans_reports_each_registration_and_saves_the_merged_cloud(cli, tmp_path):
    import json

    rng = np.random.default_rng(7)
    mesh = _asymmetric_part()
    files = []
    for i, d in enumerate([(0.5, 0, 1), (-0.5, 0.3, 1), (0, -0.6, 1)]):
        p = _view(mesh, d, 80_000, seed=30 + i)
        t = np.eye(4)
        if i:
            t[:3, :3] = Rotation.from_euler("z", rng.uniform(-40, 40), degrees=True).as_matrix()
            t[:3, 3] = rng.uniform(-30, 30, 3)
        files.append(_write_ply(tmp_path / f"scan{i}.ply", stitch.apply(t, p)))
    merged = tmp_path / "merged.ply"
    r = cli("predict", *files, "--stitch", "--save-merged", merged, "-m", "acs", "--json")
    assert r.returncode == 0, r.stderr
    (res,) = json.loads(r.stdout)
    assert [s["source"] for s in res["stitch"]] == ["scan0.ply", "scan1.ply", "scan2.ply"]
    assert all(s["fitness"] >= stitch.MIN_FITNESS for s in res["stitch"])
    assert res["stitched_from"] == [str(f) for f in files] and res["file"] == str(merged)
    assert merged.is_file() and res["predictions"]["acs"]["c_combined"] is not None
    # the table names each registration's numbers
    r = cli("predict", *files, "--stitch", "-m", "acs")
    assert r.returncode == 0 and "registered scan1.ply onto scan0.ply: fitness" in r.stdout
    # a scan of something else is refused, one line, exit 2
    other = _write_ply(tmp_path / "other.ply", np.asarray(trimesh.sample.sample_surface(
        trimesh.creation.icosphere(subdivisions=3, radius=30), 20_000, seed=3)[0]) + 300.0)
    r = cli("predict", files[0], other, "--stitch", "-m", "acs")
    assert r.returncode == 2 and "does not register" in r.stderr and "Traceback" not in r.stderr
    # a mesh is not a scan
    trimesh.creation.box((50, 50, 5)).export(tmp_path / "x.stl")
    r = cli("predict", files[0], tmp_path / "x.stl", "--stitch")
    assert r.returncode == 2 and "takes point clouds" in r.stderr


def test_predict_surface_option_on_an_all_round_cloud(cli, tmp_path):
    import json

    _, pts = _box_cloud_all_round(per_mm2=3.0, seed=4)
    f = _write_ply(tmp_path / "box_all_round.ply", pts)
    auto = cli("predict", f, "-m", "acs", "--json")
    every = cli("predict", f, "-m", "acs", "--json", "--surface", "all")
    assert auto.returncode == 0 and every.returncode == 0
    c_auto = json.loads(auto.stdout)[0]["predictions"]["acs"]["c_combined"]
    c_all = json.loads(every.stdout)[0]["predictions"]["acs"]["c_combined"]
    assert c_auto == pytest.approx(0.19, abs=0.02) and c_all < c_auto - 0.05
    assert "covers more than the top surface" in auto.stderr
