"""Coverage of a scan, cell by cell: seen by enough samples, under-sampled, unknown (unseen inside the part) or open
(beyond it); as a picture layer (TUI and `workbench grid --layer coverage`) and as the shares in `grid --json`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench import builders, clouds, render
from workbench import gripper as gripper_mod
from workbench.geometry import Geometry
from workbench.grid import GridParams

GAP_CELLS = 19 * 19  # |x|, |y| < 10 mm left unseen on a 0.5 mm lattice: the 1 mm cells centred at -9 ... 9


def gap_plate(size_mm: float = 120.0) -> np.ndarray:
    """A plate's top seen on a regular 0.5 mm lattice (4 points per 1 mm cell) with a 20 mm square in its centre
    not seen."""
    h = size_mm / 2
    x, y = np.meshgrid(np.arange(-h, h + 0.01, 0.5), np.arange(-h, h + 0.01, 0.5))
    keep = ~((np.abs(x) < 10) & (np.abs(y) < 10))
    return np.column_stack([x[keep], y[keep], np.full(keep.sum(), 5.0)])


def _grid(points, **kw):
    return builders.build(Geometry(points, None, "gap.xyz", f"gap-{len(points)}-{kw}"), GridParams(**kw))


def test_the_unseen_patch_inside_a_scan_is_unknown_and_the_cells_beyond_the_part_are_open():
    grid = _grid(gap_plate())
    cells = clouds.coverage_cells(grid)
    x, y = grid.cell_centres_mm()
    assert int(cells.unknown.sum()) == GAP_CELLS
    assert cells.unknown[(np.abs(x) <= 9) & (np.abs(y) <= 9)].all()
    # every cell is exactly one of the four
    total = cells.seen.astype(int) + cells.thin + cells.unknown + cells.open
    assert (total == 1).all()
    # on the gripper's cut the cells beyond the 120 mm plate are open, the gap still unknown
    g = gripper_mod.get("default")
    cut = grid.cut(g.diameter_mm)
    on_cut = clouds.coverage_cells(grid, cut)
    cx, cy = cut.cell_centres_mm()
    beyond = cut.inside_mask & (np.maximum(np.abs(cx), np.abs(cy)) > 61)
    assert beyond.any() and on_cut.open[beyond].all() and not on_cut.unknown[beyond].any()
    assert int(on_cut.unknown.sum()) == GAP_CELLS
    # a mesh's empty cells are known: open, never unknown, and its legend offers no unknown
    as_mesh = clouds.coverage_cells(grid, cloud=False)
    assert not as_mesh.unknown.any() and as_mesh.open.sum() == cells.open.sum() + GAP_CELLS
    assert not any(label.startswith("unknown") for label, _ in render.coverage_legend(as_mesh))


def test_cells_with_fewer_samples_than_min_count_are_under_sampled_not_unknown():
    grid = _grid(gap_plate(), min_count=5)  # every seen cell holds 4 points: all under-sampled
    cells = clouds.coverage_cells(grid)
    assert not cells.seen.any() and cells.thin.sum() == (grid.count > 0).sum()
    grid3 = _grid(gap_plate(), min_count=3)
    assert clouds.coverage_cells(grid3).seen.sum() == (grid3.count >= 3).sum()


def test_the_coverage_picture_colours_each_kind_and_its_legend_names_them():
    grid = _grid(gap_plate())
    cells = clouds.coverage_cells(grid)
    rgb = render.coverage_rgb(grid, cells)
    flat = rgb.reshape(-1, 3)
    assert int((flat == render.UNKNOWN_RGB).all(axis=1).sum()) == GAP_CELLS
    labels = [label for label, _ in render.coverage_legend(cells)]
    assert any(lb.startswith("unknown") for lb in labels) and any(lb.startswith("open") for lb in labels)
    assert not any(lb.startswith("under-sampled") for lb in labels)  # min_count 1: nothing between
    thin = clouds.coverage_cells(_grid(gap_plate(), min_count=5))
    assert any(lb.startswith("under-sampled: 1-4") for lb, _ in render.coverage_legend(thin))


def test_grid_json_gives_the_under_sampled_and_unknown_shares_of_disc_and_porous_area(cli, tmp_path):
    f = tmp_path / "gap.xyz"
    np.savetxt(f, gap_plate(), fmt="%.2f")
    png = tmp_path / "coverage.png"
    r = cli("grid", f, "--json", "--layer", "coverage", "--png", png)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    porous, disc = out["coverage"]["porous"], out["coverage"]["disc"]
    g = gripper_mod.get("default")
    # the porous area (95 mm) lies on the 120 mm plate: only the gap is under-sampled, and it is unknown
    assert porous["under_sampled"] == porous["unknown"] == GAP_CELLS
    assert porous["share"] == pytest.approx(GAP_CELLS / porous["cells"])
    assert porous["cells"] == pytest.approx(np.pi * (g.porous_diameter_mm / 2) ** 2, rel=0.01)
    # the disc (150 mm) reaches beyond the plate: open there, not unknown; its cells are S_perm's n_total
    assert disc["cells"] == out["n_total"] and disc["unknown"] == GAP_CELLS
    assert disc["under_sampled"] == out["n_perm"] > GAP_CELLS + 1000
    assert disc["share"] == pytest.approx(out["s_a_permeability"])
    assert out["layer"] == "coverage" and png.is_file()
    # the threshold is the option's: at 5 samples every cell of this scan (4 points each) is under-sampled
    r = cli("grid", f, "--json", "--min-count", "5")
    five = json.loads(r.stdout)["coverage"]["porous"]
    assert five["share"] == 1.0 and five["unknown"] == 0 and five["min_count"] == 5
    # the terminal picture says it in one line
    r = cli("grid", f, "--layer", "coverage")
    assert r.returncode == 0 and f"unseen (no sample): {GAP_CELLS / porous['cells']:.1%} of the porous area" in r.stdout
    assert "unknown: unseen inside the part" in r.stdout
