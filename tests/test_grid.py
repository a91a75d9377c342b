"""Height grids with known answers (paper steps 0-III, Eq. 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from workbench import builders, cache
from workbench.geometry import Geometry
from workbench.grid import GridParams, HeightGrid, from_heights

RASTER = GridParams()
SAMPLED = GridParams(builder="sampled", sampler="uniform", n_points=300_000, seed=1)


def geom_of(mesh: trimesh.Trimesh) -> Geometry:
    return Geometry(np.asarray(mesh.vertices, float), np.asarray(mesh.faces))


def perforated_plate(size=200.0, thickness=5.0, hole=9.0, pitch=20.0) -> trimesh.Trimesh:
    """A plate with square through-holes: open area fraction (hole/pitch)^2 inside the pattern. Hole centres sit
    on cell centres and the 9 mm holes' edges on cell borders, so the exact answer is representable."""
    plate = trimesh.creation.box((size, size, thickness))
    n = int(size // pitch)
    holes = []
    for i in range(n):
        for j in range(n):
            c = (-size / 2 + pitch / 2 + i * pitch, -size / 2 + pitch / 2 + j * pitch, 0)
            holes.append(trimesh.creation.box((hole, hole, thickness * 3), transform=trimesh.transformations.translation_matrix(c)))
    return trimesh.boolean.difference([plate, trimesh.util.concatenate(holes)], engine="manifold")


@pytest.mark.parametrize("params", [RASTER, SAMPLED], ids=["raster", "sampled"])
def test_flat_plate_larger_than_gripper_has_no_permeable_cell(params):
    g = builders.build(geom_of(trimesh.creation.box((200, 200, 10))), params)
    n_total, n_perm = g.count_in_disc(150)
    assert n_total == pytest.approx(math.pi * 75**2, rel=0.01)
    assert n_perm == 0
    # the bottom face of the closed solid does not pull heights down: all cells at the top, z = 5
    cut = g.cut(150)
    assert np.nanmin(cut.height_mm[cut.inside_mask]) == pytest.approx(5.0, abs=1e-6)


@pytest.mark.parametrize("params", [RASTER, SAMPLED], ids=["raster", "sampled"])
def test_square_60mm_is_79_6_percent_permeable(params):
    g = builders.build(geom_of(trimesh.creation.box((60, 60, 10))), params)
    expected = 1 - 3600 / (math.pi * 75**2)  # 0.796
    assert g.s_a_permeability(150) == pytest.approx(expected, abs=0.01)


@pytest.mark.parametrize("params", [RASTER, SAMPLED], ids=["raster", "sampled"])
def test_perforated_plate_matches_open_area(params):
    g = builders.build(geom_of(perforated_plate()), params)
    # inside a 100 mm square window of whole pattern periods, the open fraction is (9/20)^2 = 0.2025
    cut = g.cut(400)
    x, y = cut.cell_centres_mm()
    window = (x >= -50) & (x < 50) & (y >= -50) & (y < 50)
    frac = cut.permeable[window].mean()
    assert frac == pytest.approx((9 / 20) ** 2, abs=0.005)


def test_builders_agree_on_flat_curved_and_perforated_shapes():
    """raster vs sampled: permeable fraction within 1 point, median |dz| within 0.3 mm on shared cells."""
    shapes = {
        "flat": trimesh.creation.box((180, 180, 10)),
        "cylinder": trimesh.creation.cylinder(radius=60, height=30, sections=96),
        "sphere-cap": trimesh.creation.icosphere(subdivisions=4, radius=80),
        "perforated": perforated_plate(size=160),
    }
    for name, mesh in shapes.items():
        geom = geom_of(mesh)
        a = builders.build(geom, RASTER).cut(150)
        b = builders.build(geom, SAMPLED).cut(150)
        assert a.shape == b.shape, name
        pa, pb = a.permeable[a.inside_mask].mean(), b.permeable[b.inside_mask].mean()
        assert abs(pa - pb) <= 0.01, (name, pa, pb)
        both = a.inside_mask & ~a.permeable & ~b.permeable
        dz = np.abs(a.height_mm[both] - b.height_mm[both])
        assert np.median(dz) <= 0.3, (name, np.median(dz))


def test_sphere_top_is_the_upper_hemisphere():
    g = builders.build(geom_of(trimesh.creation.icosphere(subdivisions=4, radius=50)), RASTER)
    # the gripper meets the top: the centre cell is near +50, never near the bottom -50
    cut = g.cut(20, centre_mm=(0, 0))
    assert np.nanmin(cut.height_mm[cut.inside_mask]) > 45


def test_point_cloud_is_gridded_directly():
    # a camera-like cloud: a 0.5 mm lattice with a little noise in z
    rng = np.random.default_rng(0)
    x, y = np.meshgrid(np.arange(-100, 100, 0.5), np.arange(-100, 100, 0.5))
    pts = np.column_stack([x.ravel(), y.ravel(), 3.0 + rng.normal(0, 0.01, x.size)])
    g = builders.build(Geometry(pts), GridParams())
    assert g.meta["builder"] == "sampled"
    assert g.s_a_permeability(150) < 0.001
    assert np.nanmedian(g.height_mm) == pytest.approx(3.0, abs=0.01)


def _random_plate_cloud(points_per_mm2: float, seed: int = 0, side_mm: float = 120.0, keep=None):
    """Points scattered at random (i.i.d., as a sparse scan) on a flat plate at z = 3 mm; `keep(x, y)` cuts holes."""
    rng = np.random.default_rng(seed)
    n = int(points_per_mm2 * side_mm * side_mm)
    xy = rng.uniform(-side_mm / 2, side_mm / 2, (n, 2))
    if keep is not None:
        xy = xy[keep(xy[:, 0], xy[:, 1])]
    return np.column_stack([xy, np.full(len(xy), 3.0)])


def test_a_sparse_cloud_has_no_chance_holes():
    """At 2 points per mm² about e^-2 = 13.5 % of 1 mm cells get no point: left as they are, a flat plate larger
    than the gripper would read as 13 % air-permeable. Isolated gaps are filled; the plate is closed."""
    pts = _random_plate_cloud(2.0)
    raw = builders.grid_points(pts, GridParams())
    assert 0.10 < raw.s_a_permeability(95) < 0.17  # the chance holes, before filling
    g = builders.build(Geometry(pts), GridParams())
    assert g.meta["points_per_cell"] == pytest.approx(2.0, rel=0.1)
    assert g.meta["gaps_filled"] > 0
    assert g.s_a_permeability(95) < 0.005
    assert np.nanmedian(g.height_mm) == pytest.approx(3.0)


def test_real_holes_in_a_sparse_cloud_stay_holes():
    """A 10 mm hole and a 3 mm slot are not sampling gaps: their cells stay permeable after filling."""
    def keep(x, y):
        hole = (np.abs(x - 20) < 5) & (np.abs(y) < 5)
        slot = (np.abs(x + 20) < 1.5) & (np.abs(y) < 30)
        return ~(hole | slot)

    g = builders.build(Geometry(_random_plate_cloud(2.0, keep=keep)), GridParams())
    x, y = g.cell_centres_mm()
    in_hole = (np.abs(x - 20) < 4) & (np.abs(y) < 4)
    in_slot = (np.abs(x + 20) < 1) & (np.abs(y) < 28)
    assert g.permeable[in_hole].all()
    assert g.permeable[in_slot].all()


@pytest.mark.parametrize("pitch_mm", [1.0, 0.5, 0.45])
def test_one_cell_holes_in_a_regular_lattice_are_kept(pitch_mm):
    """A perforated plate (1 mm holes every 3 mm, 11 % open) scanned on a regular lattice: its counts are nearly
    equal, not random, so every empty cell is a real hole and none is filled."""
    x, y = np.meshgrid(np.arange(-60, 60, pitch_mm) + pitch_mm / 4, np.arange(-60, 60, pitch_mm) + pitch_mm / 4)
    x, y = x.ravel(), y.ravel()
    hole = (np.round(x) % 3 == 0) & (np.round(y) % 3 == 0)
    pts = np.column_stack([x[~hole], y[~hole], np.full(int((~hole).sum()), 3.0)])
    g = builders.build(Geometry(pts), GridParams())
    assert g.meta["gaps_filled"] == 0
    assert g.s_a_permeability(95) == pytest.approx(1 / 9, abs=0.005)


def test_scan_lines_further_apart_than_a_cell_are_said_and_left_open(tmp_path):
    """Rows 1.3 mm apart leave rows of empty 1 mm cells: a regular pattern, so they are not filled, and loading
    says they count as permeable."""
    from workbench import geometry

    x, y = np.meshgrid(np.arange(-60, 60, 0.1), np.arange(-60, 60, 1.3))
    path = tmp_path / "rows.xyz"
    np.savetxt(path, np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 3.0)]), fmt="%.3f")
    geom, noted = geometry.load_noting(path)
    assert len(noted) == 1 and "stay empty and count as air-permeable" in noted[0]
    g = builders.build(geom, GridParams())
    assert g.meta["gaps_filled"] == 0 and g.s_a_permeability(95) > 0.15


def test_a_dense_cloud_is_not_filled():
    g = builders.build(Geometry(_random_plate_cloud(12.0, side_mm=60.0)), GridParams())
    assert g.meta["gaps_filled"] == 0


def test_loading_a_sparse_cloud_warns(tmp_path):
    from workbench import geometry

    sparse, dense = tmp_path / "sparse.xyz", tmp_path / "dense.xyz"
    np.savetxt(sparse, _random_plate_cloud(1.5, side_mm=60.0))
    np.savetxt(dense, _random_plate_cloud(12.0, side_mm=60.0))
    _, noted = geometry.load_noting(sparse)
    assert any("sparse point cloud" in n and "the grid fills them" in n for n in noted)
    _, noted = geometry.load_noting(dense)
    assert not noted
    # a stereo camera's regular lattice at 0.7 mm: one or two points per 1 mm cell and no gap, so no warning
    lattice = tmp_path / "lattice.xyz"
    x, y = np.meshgrid(np.arange(-40, 40, 0.7), np.arange(-40, 40, 0.7))
    np.savetxt(lattice, np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 3.0)]))
    geom, noted = geometry.load_noting(lattice)
    assert not noted
    g = builders.build(geom, GridParams())
    assert g.meta["gaps_filled"] == 0 and g.s_a_permeability(70) == 0.0


def test_a_tiny_part_in_mm_warns_it_may_be_in_inches(tmp_path):
    from workbench import geometry

    box = trimesh.creation.box((4.0, 4.0, 1.0))
    path = tmp_path / "inch.stl"
    box.export(path)
    _, noted = geometry.load_noting(path)
    assert any("--units in" in n for n in noted)
    _, noted = geometry.load_noting(path, units="in")
    assert not noted


def test_z_stat_is_the_quantile_of_samples_in_a_cell():
    pts = np.array([[0, 0, z] for z in (0.0, 1.0, 2.0, 3.0, 4.0)] + [[5, 5, 7.0]], float)
    g = builders.grid_points(pts, GridParams(z_stat=0.2))
    x, y = g.cell_centres_mm()
    cell = (x == 0) & (y == 0)
    assert g.count[cell][0] == 5
    assert g.height_mm[cell][0] == pytest.approx(np.quantile([0, 1, 2, 3, 4], 0.2))


def test_min_count_makes_sparse_cells_permeable():
    pts = np.array([[0, 0, 1.0], [0, 0, 1.0], [3, 0, 1.0]], float)
    g = builders.grid_points(pts, GridParams(min_count=2))
    x, y = g.cell_centres_mm()
    assert not g.permeable[(x == 0) & (y == 0)][0]
    assert g.permeable[(x == 3) & (y == 0)][0]


def test_cut_pads_with_permeable_cells_and_counts_the_disc():
    g = from_heights(np.ones((11, 11)), d_grid_mm=1.0, origin_mm=(-5, -5))
    cut = g.cut(40, centre_mm=(0, 0))
    n_total, n_perm = cut.count_in_disc(40, (0, 0))
    assert n_total == int(cut.inside.sum())
    assert n_total - n_perm == 121  # every cell of the 11 x 11 part lies inside the 40 mm disc
    assert n_total == pytest.approx(math.pi * 20**2, rel=0.02)


def test_rotation_about_z_keeps_a_square_and_moves_an_offset_feature():
    h = np.zeros((41, 41))
    h[30:35, 18:23] = 5.0  # a bump north of centre
    g = from_heights(h, origin_mm=(-20, -20))
    r = g.rotated(90, centre_mm=(0, 0))
    x, y = r.cell_centres_mm()
    bump = r.height_mm > 2
    assert np.mean(x[bump]) == pytest.approx(-(np.mean(np.arange(30, 35)) - 20), abs=0.6)  # north -> west
    assert abs(np.mean(y[bump])) < 0.6
    back = r.rotated(-90, centre_mm=(0, 0)).cut(38, (0, 0))
    assert np.nansum(back.height_mm > 2) == np.sum(h > 2)


def test_normalised_centres_and_zeroes_the_minimum():
    h = np.full((5, 5), 10.0)
    h[0, 0] = 7.0
    g = from_heights(h, origin_mm=(100, 200))
    n = g.normalised()
    assert np.nanmin(n.height_mm) == 0.0
    assert n.reference_centre_mm() == pytest.approx([0, 0])
    assert n.to_points()[:, :2].mean(axis=0) == pytest.approx([0, 0])


def test_grid_round_trips_through_npz_without_pickle(tmp_path):
    g = builders.build(geom_of(trimesh.creation.box((50, 40, 5))), RASTER).cut(60)
    g.save(tmp_path / "g.npz")
    back = HeightGrid.load(tmp_path / "g.npz")
    assert np.array_equal(back.count, g.count)
    assert np.allclose(back.height_mm, g.height_mm, equal_nan=True)
    assert np.array_equal(back.inside, g.inside)
    assert back.meta == g.meta
    with np.load(tmp_path / "g.npz", allow_pickle=False) as z:  # loads with pickle off
        assert "height_mm" in z.files


def test_cached_grid_is_not_rebuilt(fresh_home, monkeypatch):
    geom = geom_of(trimesh.creation.box((50, 50, 5)))
    first = cache.grid_for(geom, RASTER)
    calls = []
    monkeypatch.setattr(builders, "build", lambda *a, **k: calls.append(1))
    second = cache.grid_for(geom, RASTER)
    assert calls == []
    assert np.array_equal(first.count, second.count)


def test_grid_params_key_ignores_settings_that_do_not_change_the_grid():
    assert GridParams(seed=1).key() == GridParams(seed=2).key()  # raster ignores the seed
    assert GridParams(builder="sampled", seed=1).key() != GridParams(builder="sampled", seed=2).key()
    assert GridParams(d_grid_mm=1).key() != GridParams(d_grid_mm=2).key()


def test_sampling_is_reproducible():
    geom = geom_of(trimesh.creation.cylinder(radius=40, height=10))
    a = builders.build(geom, SAMPLED.with_(n_points=20_000))
    b = builders.build(geom, SAMPLED.with_(n_points=20_000))
    assert np.array_equal(a.count, b.count)


def test_a_cut_never_carries_the_key_of_the_whole_grid():
    """Caches key on meta["source_hash"] (CPD's pair cache): a cut, a rotation or a shift must name its own
    content, stably, or every placement window shares the whole part's cached answer."""
    h = np.full((81, 121), 10.0)
    h[:, 60:] += 5.0  # two different halves: the windows differ
    whole = from_heights(h, 1.0, (-60, -40), meta={"source_hash": "part-abc"})
    left, right = whole.cut(40, (-30, 0)), whole.cut(40, (30, 0))
    keys = {whole.meta["source_hash"], left.meta["source_hash"], right.meta["source_hash"],
            whole.cut(30, (-30, 0)).meta["source_hash"], whole.cut(40, (-30.5, 0)).meta["source_hash"],
            whole.rotated(90).meta["source_hash"], whole.normalised().meta["source_hash"]}
    assert len(keys) == 7 and "part-abc" in keys
    assert left.meta["part_hash"] == right.meta["part_hash"] == "part-abc"
    # a pure function of the parent's key and the window: the same in another run, through a cut of a cut
    again = from_heights(h.copy(), 1.0, (-60, -40), meta={"source_hash": "part-abc"})
    assert again.cut(40, (-30, 0)).meta["source_hash"] == left.meta["source_hash"]
    assert left.cut(20).meta["source_hash"] == again.cut(40, (-30, 0)).cut(20).meta["source_hash"]
    assert left.cut(20).meta["source_hash"] != left.meta["source_hash"]
    assert HeightGrid.from_bytes(left.to_bytes()).meta["source_hash"] == left.meta["source_hash"]
    # a hand-made grid has no key, and a cut does not invent one
    assert "source_hash" not in from_heights(h).cut(40).meta


def test_cached_grid_keeps_the_content_hash_and_its_cut_derives_one(fresh_home):
    geom = geom_of(trimesh.creation.box((200, 100, 5)))
    g = cache.grid_for(geom, RASTER)
    assert g.meta["source_hash"] == cache.geometry_hash(geom)
    assert cache.grid_for(geom, RASTER).meta["source_hash"] == g.meta["source_hash"]  # from the disk cache
    assert g.cut(150).meta["source_hash"] not in (g.meta["source_hash"], g.cut(150, (10, 0)).meta["source_hash"])
