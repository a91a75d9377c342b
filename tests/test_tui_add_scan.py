"""Add scan on the Assess screen: a second partial scan of a known part, with a known rigid transform, stitched onto
the cloud on screen (each registration's fitness and RMSE shown), the merged part assessed and saved; a scan that
does not register refused with its numbers, the part left as it was; the coverage layer of a cloud with a hole."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from test_coverage import GAP_CELLS, gap_plate
from test_scans import _asymmetric_part, _view
from test_tui import SIZE, no_training, plain, wait_for_dialog, wait_until  # noqa: F401
from workbench import stitch
from workbench.tui.app import WorkbenchApp

# the second scan: the part turned 30° about z (and tilted a little) and moved, as between two shots
TURN = Rotation.from_euler("xyz", (4, -3, 30), degrees=True).as_matrix()
MOVE = np.array([25.0, -15.0, 5.0])


def _transform():
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = TURN, MOVE
    return t


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Two partial top views of the asymmetric part, overlapping over 120 mm: scan0 sees x < 50 mm, scan1
    x > -70 mm (in the part's frame) and was taken with the part turned and moved (`_transform`). (Over a 60 mm
    overlap, mostly the flat top, the registration can slide into a wrong pose that still overlaps well.)"""
    d = tmp_path_factory.mktemp("scans")
    mesh = _asymmetric_part()
    rng = np.random.default_rng(11)
    left = _view(mesh, (0.4, 0.2, 1), 120_000, seed=21)
    right = _view(mesh, (-0.4, -0.2, 1), 120_000, seed=22)
    left, right = left[left[:, 0] < 50], right[right[:, 0] > -70]
    trimesh.PointCloud(left + rng.normal(0, 0.05, left.shape)).export(d / "scan0.ply")
    trimesh.PointCloud(stitch.apply(_transform(), right) + rng.normal(0, 0.05, right.shape)).export(d / "scan1.ply")
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=30)
    other = np.asarray(trimesh.sample.sample_surface(sphere, 30_000, seed=3)[0]) + 250.0
    trimesh.PointCloud(other).export(d / "other.ply")
    return {"dir": d, "mesh": mesh, "right": right}


def done(screen) -> bool:
    return bool(screen._order) and len(screen._predictions) == len(screen._order)


async def open_dialog(pilot, app, screen):
    from workbench.tui.add_scan import AddScanDialog

    screen.query_one("#methods").focus()
    await pilot.press("a")
    await wait_until(pilot, lambda: isinstance(app.screen, AddScanDialog), what="the add-scan dialog")
    return await wait_for_dialog(pilot, app, "AddScanDialog", "#scan-path")  # composed, not only pushed


async def test_a_second_scan_is_stitched_onto_the_cloud_on_screen_and_the_merged_part_assessed_and_saved(
        scans, no_training, tmp_path):
    from textual.widgets import Input

    d = scans["dir"]
    app = WorkbenchApp(file=str(d / "scan0.ply"))
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        await wait_until(pilot, lambda: done(screen), what="scan0 assessed")
        one_scan = screen._store.geom
        dialog = await open_dialog(pilot, app, screen)
        assert "scan0.ply: the part on screen" in plain(dialog.query_one("#scan-list"))
        assert dialog.query_one("#save-path", Input).disabled  # one scan: nothing merged to save
        dialog.query_one("#scan-path", Input).value = str(d / "scan1.ply")
        scan0_rows = screen._predictions  # shown (and done) until the merged part's rows replace them
        await pilot.press("enter")
        await wait_until(pilot, lambda: app.screen is screen and screen.scan_set is not None, timeout=120,
                         what="the stitch")
        merged_path = screen.scan_set.merged_path
        await wait_until(pilot, lambda: screen._predictions is not scan0_rows and done(screen)
                         and screen._store.geom.source == merged_path, timeout=60, what="the merged part assessed")
        # the registration undoes the known transform: scan1's points land where the part has them
        reg = screen.scan_set.registrations[1]
        back = stitch.apply(reg.transform, stitch.apply(_transform(), scans["right"]))
        assert np.sqrt(((back - scans["right"]) ** 2).sum(axis=1).mean()) < 1.0
        assert reg.fitness >= stitch.MIN_FITNESS and reg.rmse_mm <= stitch.MAX_RMSE_MM
        # its numbers stay on screen with the merged part
        shown = plain(screen.query_one("#warnings"))
        assert "stitched from 2 scans" in shown
        assert f"scan1.ply fitness {reg.fitness:.2f}, RMSE {reg.rmse_mm:.2f} mm" in shown.splitlines()[0]
        # the merged part is the whole part: from x -100 to 60 mm where scan0 alone ended at 50 mm
        merged = screen._store.geom
        assert one_scan.vertices[:, 0].max() < 51
        assert merged.vertices[:, 0].min() == pytest.approx(-100, abs=1.5)
        assert merged.vertices[:, 0].max() == pytest.approx(60, abs=1.5)
        assert screen.query_one("#path", Input).value == merged_path
        # save merged: the cloud as assessed, as `predict --save-merged` writes it
        dialog = await open_dialog(pilot, app, screen)
        assert "fitness" in plain(dialog.query_one("#scan-list"))
        out = tmp_path / "merged.ply"
        dialog.query_one("#save-path", Input).value = str(out)
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: "written to" in plain(dialog.query_one("#scan-status")), what="saved")
        saved = np.asarray(trimesh.load(out).vertices)
        assert len(saved) == len(merged.vertices)
        np.testing.assert_allclose(saved, merged.vertices, atol=1e-3)
        await pilot.press("escape")
        await wait_until(pilot, lambda: app.screen is screen, what="back on Assess")


async def test_a_scan_that_does_not_register_is_refused_with_its_numbers_and_the_part_stays(scans, no_training):
    from textual.widgets import Input

    d = scans["dir"]
    app = WorkbenchApp(file=str(d / "scan0.ply"))
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        await wait_until(pilot, lambda: done(screen), what="scan0 assessed")
        store, predictions, run = screen._store, screen._predictions, screen._run_id
        dialog = await open_dialog(pilot, app, screen)
        dialog.query_one("#scan-path", Input).value = str(d / "other.ply")
        await pilot.press("enter")
        status = dialog.query_one("#scan-status")
        await wait_until(pilot, lambda: "refused" in plain(status), timeout=120, what="the refusal")
        text = plain(status)
        assert "other.ply" in text and "does not register" in text
        assert "fitness" in text and "inlier RMSE" in text and "mm" in text
        # the same scan twice is not a second scan
        dialog.query_one("#scan-path", Input).value = str(d / "scan0.ply")
        await pilot.press("enter")
        await wait_until(pilot, lambda: "already one of this part's scans" in plain(status), what="the same scan")
        await pilot.press("escape")
        await wait_until(pilot, lambda: app.screen is screen, what="back on Assess")
        assert screen.scan_set is None and screen._store is store and screen._predictions is predictions
        assert screen._run_id == run and screen.query_one("#path", Input).value == str(d / "scan0.ply")


async def test_add_scan_needs_a_point_cloud_on_screen(shapes_dir, no_training):
    from workbench.tui.add_scan import AddScanDialog

    app = WorkbenchApp(file=str(shapes_dir / "plate.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        await wait_until(pilot, lambda: done(screen), what="the plate assessed")
        screen.query_one("#methods").focus()
        await pilot.press("a")
        await wait_until(pilot, lambda: "is a mesh" in plain(screen.query_one("#detail")), what="the refusal")
        assert not isinstance(app.screen, AddScanDialog)


async def test_the_coverage_layer_marks_the_unseen_cells_of_a_cloud_with_a_hole(no_training, tmp_path):
    from textual.widgets import SelectionList

    from workbench import render

    f = tmp_path / "gap.xyz"
    np.savetxt(f, gap_plate(), fmt="%.2f")
    app = WorkbenchApp(file=str(f))
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        await wait_until(pilot, lambda: done(screen) and screen._shown is not None, what="the gap plate assessed")
        layers = screen.query_one("#layers", SelectionList)
        keys = [layers.get_option_at_index(i).value for i in range(layers.option_count)]
        assert "coverage" in keys and "coverage" not in layers.selected  # offered for a cloud, off at first
        picture = screen.query_one("#picture")
        unknown = np.array(render.UNKNOWN_RGB)
        assert not (picture.rgb.reshape(-1, 3) == unknown).all(axis=1).any()
        layers.select("coverage")
        await wait_until(pilot, lambda: "unknown: unseen inside the part" in plain(screen.query_one("#legend")),
                         what="the coverage legend")
        flat = picture.rgb.reshape(-1, 3)
        assert int((flat == unknown).all(axis=1).sum()) == GAP_CELLS  # exactly the unseen square
        assert (flat == np.array(render.PERMEABLE_RGB)).all(axis=1).any()  # the disc beyond the plate: open
        legend = plain(screen.query_one("#legend"))
        assert "open: beyond the part" in legend and "seen: 1 sample (min_count)" in legend
        layers.deselect("coverage")
        await wait_until(pilot, lambda: "unknown" not in plain(screen.query_one("#legend")), what="heights again")
