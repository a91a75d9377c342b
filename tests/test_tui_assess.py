"""The Assess screen as the operator's one place, at 80 × 24: one recommendation with its reason, the mass and the Δp
it needs, placement when the centre is not the best, warnings that stay, and no state left from the last part."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from test_tui import SIZE, Gate, busy, cell_text, line_at, gate_method, no_training, plain, settle, switch_to, toasts, type_path, wait_until  # noqa: F401
from workbench.tui.app import WorkbenchApp


@pytest.fixture
def acs_validated(monkeypatch):
    """The default gripper with a validated interval for acs alone: acs (fast, needs no training) is recommended."""
    from workbench import gripper

    real = gripper.get

    def get(name="default"):
        g = real(name)
        return dataclasses.replace(g, intervals={"acs": g.intervals["acs"]})

    monkeypatch.setattr(gripper, "get", get)
    return get("default")


def done(screen) -> bool:
    return bool(screen._order) and len(screen._predictions) == len(screen._order)


def next_run_done(screen):
    """A condition: a run started after this call has shown its part and every method of it answered. The last
    part's rows stay on screen (and count as `done`) while the next part loads; they are replaced, a new dict,
    when it is shown."""
    before = screen._predictions
    return lambda: screen._predictions is not before and done(screen)


async def assessed(pilot, app, what="the run"):
    await wait_until(pilot, lambda: done(app.screen), what=what)
    return app.screen


@pytest.fixture
def pocket(tmp_path):
    """A 400 × 200 mm plate (a point cloud) with a 30 mm deep, 120 mm pocket under its centre: acs gives C 0.16 at
    the centre and 0.30 at x = 100 mm, beyond the pocket."""
    x, y = np.meshgrid(np.arange(-200, 200.1, 1.0), np.arange(-100, 100.1, 1.0))
    z = np.zeros_like(x)
    z[(np.abs(x + 40) < 60) & (np.abs(y) < 60)] = -30
    path = tmp_path / "pocket.xyz"
    np.savetxt(path, np.column_stack([x.ravel(), y.ravel(), z.ravel()]), fmt="%.1f")
    return path


async def test_one_recommendation_on_top_with_its_reason_and_enter_opens_a_methods_details(
        shapes_dir, no_training, acs_validated):
    from textual.widgets import DataTable

    from workbench.tui.method_details import MethodDetails

    app = WorkbenchApp(file=str(shapes_dir / "plate.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        table = screen.query_one("#methods", DataTable)
        acs = screen._predictions["acs"]
        rec = plain(screen.query_one("#rec")).splitlines()
        # first line: the method, its decision, C, interval and force; second: why
        assert rec[0].startswith(f"★ acs {acs.decision.upper()} C {acs.c_combined:.3f} [")
        assert f"{acs.force_n:.0f} N" in rec[0]
        assert "acs: best leave-one-out interval (±0.22)" in " ".join(rec[1:])
        assert cell_text(table, "acs", "method") == "★acs"
        assert cell_text(table, "acs", "interval") == f"{acs.interval[0]:.2f}–{acs.interval[1]:.2f}"
        assert cell_text(table, "acs", "decision") == acs.decision
        # the whole table is in 80 columns: nothing to scroll sideways
        assert table.virtual_size.width <= table.scrollable_content_region.width
        table.focus()
        table.move_cursor(row=screen._order.index("acs"))
        await pilot.press("enter")
        await wait_until(pilot, lambda: isinstance(app.screen, MethodDetails) and app.screen.query("#details-text"),
                         what="the details")
        text = plain(app.screen.query_one("#details-text"))
        assert "acs  ★ recommended" in text and "measured: contact over 100% of the disc" in text
        assert "picture layers: Height, Permeable cells, Gripper/porous circles" in text
        await pilot.press("escape")
        await wait_until(pilot, lambda: app.screen is screen, what="back")


async def test_mass_gives_the_required_dp_per_method_and_is_refused_above_dp_max(shapes_dir, no_training,
                                                                                  acs_validated):
    from textual.widgets import DataTable, Input

    app = WorkbenchApp(file=str(shapes_dir / "plate.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        table = screen.query_one("#methods", DataTable)
        c = screen._predictions["acs"].c_combined
        await pilot.click("#mass")
        await pilot.press("2", "enter")
        # dp = m g S / (C A_tmax): 2 kg, safety 2, on pi 75² mm² at 0.1 N/mm² per bar
        need = 2 * 9.81 * 2 / (c * 0.1 * np.pi * 75**2)
        await wait_until(pilot, lambda: cell_text(table, "acs", "dp_req") == f"{need:.3f}", what="Δp req")
        assert f"2 kg×2: Δp {need:.3f} bar" in plain(screen.query_one("#rec"))
        assert screen.query_one("#mass", Input).value == "2"  # the mass re-assessed nothing: no field typed into
        screen.query_one("#mass", Input).value = "30"
        await wait_until(pilot, lambda: cell_text(table, "acs", "dp_req") == "over", what="refused")
        assert "REFUSED" in plain(screen.query_one("#rec"))


async def test_a_failed_load_clears_the_last_parts_results_and_says_why_in_place(shapes_dir, no_training,
                                                                                 tmp_path):
    from textual.widgets import DataTable

    app = WorkbenchApp(file=str(shapes_dir / "plate.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        assert screen.query_one("#picture").rgb is not None
        await pilot.press("ctrl+l", *str(tmp_path / "missing.stl"), "enter")
        await wait_until(pilot, lambda: "does not exist" in plain(screen.query_one("#detail")), what="the error")
        assert screen.query_one("#methods", DataTable).row_count == 0
        assert screen.query_one("#picture").rgb is None and plain(screen.query_one("#rec")) == ""
        assert not toasts(app)


async def test_units_are_per_part_unless_pinned_and_a_change_reassesses(shapes_dir, no_training, acs_validated,
                                                                        tmp_path):
    from textual.widgets import Select

    tiny, small = tmp_path / "tiny.stl", tmp_path / "small.stl"
    trimesh.creation.box((8.0, 8.0, 3.0)).export(tiny)
    trimesh.creation.box((10.0, 10.0, 3.0)).export(small)
    app = WorkbenchApp(file=str(tiny), units="cm")
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        units = screen.query_one("#units", Select)
        assert screen._store.geom.extent_mm[0] == pytest.approx(80)
        # the next part is read in its own units (the file's; mm for an STL), not the last part's: a 300 mm plate
        # read in the last part's inches was "5161 × 7742 mm: too large"
        shown = next_run_done(screen)
        await pilot.press("ctrl+l", *str(small), "enter")
        await wait_until(pilot, lambda: shown() and screen._last_part.endswith("small.stl"), what="next part")
        assert units.value == "file" and screen._store.geom.extent_mm[0] == pytest.approx(10)
        # changing the units re-reads the part on screen at once
        shown = next_run_done(screen)
        units.value = "cm"
        await wait_until(pilot, lambda: shown() and screen._store.geom.extent_mm[0] == pytest.approx(100),
                         timeout=60, what="re-assessed in cm")
        # pinned, the units stay for the next part
        screen.query_one("#pin-units").value = True
        shown = next_run_done(screen)
        await pilot.press("ctrl+l", *str(tiny), "enter")
        await wait_until(pilot, lambda: shown() and screen._last_part.endswith("tiny.stl"), timeout=60,
                         what="pinned")
        assert units.value == "cm" and screen._store.geom.extent_mm[0] == pytest.approx(80)


async def test_a_screen_key_after_enter_switches_screen_instead_of_typing_into_the_path(shapes_dir, no_training):
    from textual.widgets import Input

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        await type_path(pilot, shapes_dir / "plate.stl")
        await assessed(pilot, app)
        await wait_until(pilot, lambda: app.focused is screen.query_one("#path"), what="the path focused")
        await pilot.press("3")
        await wait_until(pilot, lambda: app.current_mode == "compare", what="compare")
        assert screen.query_one("#path", Input).value == str(shapes_dir / "plate.stl")
        # once edited, the field takes digits again
        await pilot.press("1")
        await wait_until(pilot, lambda: app.current_mode == "assess", what="back")
        await pilot.press("ctrl+l", "end", "backspace", "backspace", "t", "3")
        assert screen.query_one("#path", Input).value.endswith("plate.st3")


async def test_check_boxes_read_on_and_off_without_colour(shapes_dir, no_training):
    """The text on the terminal differs (✓ or blank), not only the colour (the box showed X both ways)."""
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        gate = screen.query_one("#gate")
        assert line_at(app, gate).strip().startswith("▐✓▌ gate")
        gate.value = False
        await wait_until(pilot, lambda: line_at(app, gate).strip().startswith("▐ ▌ gate"), what="gate off")
        layers = screen.query_one("#layers")
        assert line_at(app, layers).strip().startswith("▐✓▌ Height")
        layers.deselect("height")
        await wait_until(pilot, lambda: line_at(app, layers).strip().startswith("▐ ▌ Height"), what="layer off")


async def test_a_method_past_its_time_budget_is_cancelled_and_the_others_finish(shapes_dir, gate_method,
                                                                                no_training, fresh_home):
    from textual.widgets import DataTable

    from workbench.workspace import save_setting

    save_setting("budget.time_s", 3)  # the workspace's budget (the default is 180 s)
    app = WorkbenchApp(file=str(shapes_dir / "square60.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app, "every row, the slow one cancelled")
        table = screen.query_one("#methods", DataTable)
        assert cell_text(table, Gate.name, "grasp") == "error"
        assert screen._predictions[Gate.name].error.startswith("cancelled: ran past 3 s")
        others = [p for n, p in screen._predictions.items() if n != Gate.name]
        assert len(others) >= 7 and not any((p.error or "").startswith("cancelled") for p in others)
        assert cell_text(table, "permeability", "grasp") == "no"  # its answer (the square is too small), in time
        assert screen._pool.replaced == 1  # its worker killed, not left running
        Gate.gate.set()  # nothing is left to answer late
        await wait_until(pilot, lambda: not busy(screen, "assess"), what="the run's workers")
        await settle(pilot)
        assert cell_text(table, Gate.name, "grasp") == "error"


async def test_placement_shows_the_best_position_and_its_map_with_axes(pocket, no_training, acs_validated):
    from workbench.tui.assess import PLACE_STEP_MM

    app = WorkbenchApp(file=str(pocket))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        assert screen._rec["method"] == "acs" and screen._rec["decision"] != "grasp"
        await wait_until(pilot, lambda: screen._placement is not None, timeout=120, what="the placement map")
        pm = screen._placement[0]
        best = pm.best()
        assert screen._predictions["acs"].c_combined == pytest.approx(0.156, abs=0.01)  # over the pocket
        assert best["c_combined"] == pytest.approx(0.302, abs=0.01) and best["x_mm"] == 100  # beyond it
        line = plain(screen.query_one("#placement"))
        assert line == f"better at x {best['x_mm']:.0f}, y {best['y_mm']:.0f} mm: C {best['c_combined']:.3f} (m: map)"
        screen.query_one("#methods").focus()
        await pilot.press("m")
        legend = plain(screen.query_one("#legend"))
        assert f"x {pm.x_mm[0]:.0f}…{pm.x_mm[-1]:.0f} mm →" in legend and f"cell {PLACE_STEP_MM:g} mm" in legend
        assert f"workbench place {pocket.name} -m acs" in plain(screen.query_one("#detail"))
        assert screen.query_one("#picture").rgb.shape[:2] == pm.force_n.shape


async def test_the_part_field_is_one_key_away(shapes_dir, no_training):
    app = WorkbenchApp(file=str(shapes_dir / "plate.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        screen.query_one("#layers").focus()
        await pilot.press("ctrl+l")
        assert app.focused is screen.query_one("#path")
        await pilot.press("x")  # the whole path was selected: typing replaces it
        assert screen.query_one("#path").value == "x"


async def test_the_report_uses_the_placement_map_assess_made_and_recomputes_none(pocket, no_training, acs_validated,
                                                                                monkeypatch):
    """F7 writes the map on screen into the report (a map with cushion on a 200 mm plate took 198 s to remake)."""
    from workbench import placement, report

    app = WorkbenchApp(file=str(pocket))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        await wait_until(pilot, lambda: screen._placement is not None, timeout=120, what="the placement map")
        pm = screen._placement[0]
        remade, written = [], []
        real_place, real_context = placement.place, report.context
        monkeypatch.setattr(placement, "place", lambda *a, **k: remade.append(1) or real_place(*a, **k))
        monkeypatch.setattr(report, "context", lambda *a, **k: written.append(real_context(*a, **k)) or written[-1])
        screen.query_one("#methods").focus()
        await pilot.press("f7")
        await wait_until(pilot, lambda: any("report written to" in t for t in toasts(app)), timeout=60,
                         what="the report")
        assert remade == []
        place = written[0]["placement"]
        best = pm.best()
        assert place["best"] == best and place["method"] == pm.method == "acs"
        assert place["n_positions"] == pm.force_n.size and place["step_mm"] == pytest.approx(pm.x_mm[1] - pm.x_mm[0])


async def test_m_while_the_placement_map_is_being_made_says_so(pocket, no_training, acs_validated, monkeypatch):
    """Tried at 80 × 24 on a 500 × 300 mm plate (cushion maps it for minutes): `m` said "No placement map yet
    (p maps it)" while the map was being made."""
    import threading

    from workbench import placement

    release = threading.Event()
    real = placement.place

    def slow_place(*args, **kwargs):
        release.wait(30)
        return real(*args, **kwargs)

    monkeypatch.setattr(placement, "place", slow_place)
    app = WorkbenchApp(file=str(pocket))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        await wait_until(pilot, lambda: "mapping placement" in plain(screen.query_one("#placement")),
                         what="the map under way")
        screen.query_one("#methods").focus()
        await pilot.press("m")
        assert "still being made" in plain(screen.query_one("#detail"))
        release.set()
        await wait_until(pilot, lambda: screen._placement is not None, timeout=120, what="the placement map")
        await pilot.press("m")
        assert "placement map (acs" in plain(screen.query_one("#detail"))


async def test_the_placement_maps_legend_fits_on_an_80_by_24_screen(pocket, no_training, acs_validated):
    """Tried at 80 × 24: with the map on, its legend (axes, scale) sat under the layer list, off the screen."""
    app = WorkbenchApp(file=str(pocket))
    async with app.run_test(size=SIZE) as pilot:
        screen = await assessed(pilot, app)
        await wait_until(pilot, lambda: screen._placement is not None, timeout=120, what="the placement map")
        screen.query_one("#methods").focus()
        await pilot.press("m")
        await pilot.pause()
        legend = screen.query_one("#legend")
        n_lines = len(plain(legend).splitlines())
        assert n_lines == 5 and legend.region.height >= n_lines  # every line of it shown
        assert legend.region.bottom <= SIZE[1] - 1  # above the footer
        await pilot.press("m")  # back to the part: its layers again
        assert screen.query_one("#layers").display


async def test_the_method_workers_start_while_the_operator_picks_a_part(fresh_home):
    """A new app's first assessment waited for its method workers to start: they start as the screen opens."""
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        await wait_until(pilot, lambda: screen._pool is not None and len(screen._pool.pids()) == screen.POOL_WORKERS,
                         what="every method worker up before any run")
        assert screen._run_id == 0
