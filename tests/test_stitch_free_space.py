"""Stitching partial views that overlap mostly on one flat face: fitness alone accepts a view slid along the face
(sliding a flat top onto itself overlaps more than the true pose), so a pose that puts one view's points where the
other saw empty space above the part is refused with its numbers; views that overlap enough still stitch."""

from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from test_scans import _asymmetric_part, _view
from workbench import stitch
from workbench.errors import GeometryError

# the second view was taken with the part turned and moved, as between two shots (as in test_tui_add_scan)
TRUTH = np.eye(4)
TRUTH[:3, :3] = Rotation.from_euler("xyz", (4, -3, 30), degrees=True).as_matrix()
TRUTH[:3, 3] = (25.0, -15.0, 5.0)


def _two_top_views(overlap_mm: float, seed: int = 11):
    """Two top views of the 160 mm long asymmetric part (x -100…60 mm), one seeing its left end and one its right,
    overlapping over `overlap_mm` in x about the part's middle; the second in its own (turned, moved) frame."""
    mesh = _asymmetric_part()
    rng = np.random.default_rng(seed)
    left = _view(mesh, (0.4, 0.2, 1), 120_000, seed=21)
    right = _view(mesh, (-0.4, -0.2, 1), 120_000, seed=22)
    left, right = left[left[:, 0] < -10 + overlap_mm / 2], right[right[:, 0] > -10 - overlap_mm / 2]
    return (left + rng.normal(0, 0.05, left.shape),
            stitch.apply(TRUTH, right) + rng.normal(0, 0.05, right.shape), right)


def _plate_with_a_block(shift_mm: float = 0.0):
    """A camera's 1 mm lattice over a 100 mm plate's top (z 0) with a 20 mm block's top at z 10 in its middle."""
    x, y = np.meshgrid(np.arange(-50, 50.5, 1.0), np.arange(-50, 50.5, 1.0))
    z = np.where((np.abs(x) <= 10) & (np.abs(y) <= 10), 10.0, 0.0)
    return np.column_stack([x.ravel() + shift_mm, y.ravel(), z.ravel()])


def test_the_free_space_share_of_a_view_slid_along_a_flat_face_is_its_raised_part_over_the_overlap():
    a = _plate_with_a_block()
    assert stitch.free_space_share(a, a) == 0.0  # the right pose: nothing above what the other saw
    # slid by 30 mm: each view's block top lies 10 mm above the other's plate, 21 x 21 points of the 71 x 101
    # points of a view over the other's columns (whole 2 mm columns: the overlap's edge column counts whole)
    share = stitch.free_space_share(_plate_with_a_block(30.0), a)
    assert share == pytest.approx(21 * 21 / (71 * 101), rel=0.1)
    assert share > stitch.MAX_FREE_SPACE
    # seen from below, each block is a pit under the other's plate, and only the pit's inside counts: its edge
    # columns have the plate beside them (a column is judged by the highest point in it and the 8 around it)
    below = stitch.free_space_share(_plate_with_a_block(30.0), a, up=(0, 0, -1))
    assert below == pytest.approx(16 * 16 / (71 * 101), rel=0.15)
    # a step lower than the tolerance (noise, a wall's edge) is not free space
    low, slid = a.copy(), _plate_with_a_block(30.0)
    low[:, 2] *= (stitch.FREE_SPACE_TOL_MM - 0.5) / 10
    slid[:, 2] = low[:, 2]
    assert stitch.free_space_share(slid, low) == 0.0


@pytest.mark.parametrize("overlap_mm", [60, 100])
def test_views_overlapping_mostly_on_a_flat_face_are_refused_with_the_numbers_and_what_to_do(overlap_mm):
    s0, s1, right = _two_top_views(overlap_mm)
    # the true pose keeps the free space: the check refuses what fitness cannot tell, not the right answer
    assert stitch.free_space_share(stitch.apply(np.linalg.inv(TRUTH), s1), s0) < stitch.MAX_FREE_SPACE / 2
    with pytest.raises(GeometryError) as err:
        stitch.stitch([("scan0.ply", s0), ("scan1.ply", s1)])
    text = str(err.value)
    assert "scan1.ply" in text and "does not register consistently onto scan0.ply" in text
    assert "flat face" in text and "rescan with more overlap" in text and "feature" in text
    fitness = float(re.search(r"fitness (\d\.\d+)", text).group(1))
    share = float(re.search(r"puts (\d+)% of the points", text).group(1)) / 100
    assert fitness >= stitch.MIN_FITNESS  # fitness alone would have accepted it (developer 17: 21 mm off at 100)
    assert share > stitch.MAX_FREE_SPACE


def test_views_overlapping_over_three_quarters_still_stitch_to_the_truth():
    s0, s1, right = _two_top_views(120)
    merged, regs = stitch.stitch([("scan0.ply", s0), ("scan1.ply", s1)])
    r = regs[1]
    back = stitch.apply(r.transform, stitch.apply(TRUTH, right))
    assert np.sqrt(((back - right) ** 2).sum(axis=1).mean()) < 1.0
    assert r.free_space < stitch.MAX_FREE_SPACE / 2 and r.to_dict()["free_space"] == round(r.free_space, 4)


def test_predict_stitch_refuses_views_slid_along_a_flat_face_in_one_line(cli, tmp_path):
    s0, s1, _ = _two_top_views(100)
    files = [tmp_path / "scan0.ply", tmp_path / "scan1.ply"]
    for f, pts in zip(files, (s0, s1)):
        trimesh.PointCloud(pts).export(f)
    r = cli("predict", *files, "--stitch", "-m", "acs")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "scan1.ply" in r.stderr and "flat face" in r.stderr and "rescan with more overlap" in r.stderr
