"""Compare and calibrate in the TUI with small known methods on a small dataset: the leave-one-out RMSE shown is
the one computed here by hand, false positives and negatives are marked, columns sort, CSV exports; a
calibration can be cancelled (nothing written) or accepted (written to the gripper's TOML)."""

from __future__ import annotations

import csv
import math
import threading
import time
import tomllib

import numpy as np
import pytest
import trimesh

from test_tui import SIZE, cell_text, plain, settle, switch_to, wait_for_dialog, wait_until
from workbench import plugins
from workbench.hookspecs import hookimpl
from workbench.methods import Method
from workbench.store import Store
from workbench.tui.app import WorkbenchApp

MEASURED = {"plate": 0.30, "square100": 0.25, "square60": 0.20, "cyl80": 0.10}
CATEGORY = {"plate": "flat", "square100": "flat", "square60": "box", "cyl80": "round"}


class Mean(Method):
    """C = the mean of the training values it was fitted on."""

    name = "mean"
    description = "test: mean of the training set"
    needs_training = True

    def fit(self, training, gripper, progress=None):
        return {"mean": float(np.mean([o.c_combined for o in training]))}

    def predict(self, grid, gripper, state, dp_bar=None):
        return self.answer(state["mean"], gripper, dp_bar)


class SlowFit(Mean):
    """A calibratable method whose fit takes `steps` progress steps of 10 ms and reports an RMSE curve."""

    name = "slowfit"
    stores_state = True
    steps = 300
    reached = 0  # the last step a fit got to: a cancelled fit stops short of `steps`

    def fit(self, training, gripper, progress=None):
        for i in range(SlowFit.steps):
            SlowFit.reached = i + 1
            time.sleep(0.01)
            if progress:
                progress(i, SlowFit.steps, "searching")
        state = super().fit(training, gripper)
        state["report"] = {"diameter_mm": [60.0, 90.0, 120.0], "best_rmse_by_diameter_n": {"linear": [30, 20, 25]},
                           "best": {"linear": [90.0, 20.0]}}
        return state


def install_methods(*classes) -> None:
    """A plugin manager with the permeability filter and the given methods only."""
    import workbench_permeability

    class Plugin:
        @hookimpl
        def workbench_register_methods(self, register):
            for cls in classes:
                register(cls)

    m = plugins.Manager(load_entrypoints=False)
    m.register(workbench_permeability, name="permeability")
    m.register(Plugin(), name="test-methods")
    plugins.reset_manager(m)


@pytest.fixture
def lab(fresh_home, tmp_path):
    parts = tmp_path / "parts"
    parts.mkdir()
    trimesh.creation.box((200, 200, 10)).export(parts / "plate.stl")
    trimesh.creation.box((100, 100, 10)).export(parts / "square100.stl")
    trimesh.creation.box((60, 60, 10)).export(parts / "square60.stl")
    trimesh.creation.cylinder(40, 30).export(parts / "cyl80.stl")
    with Store() as s:
        s.add_dataset("lab")
        for name, c in MEASURED.items():
            s.add_object("lab", name, parts / f"{name}.stl", category=CATEGORY[name], split="training")
            s.set_c_combined(name, "default", c, source="test", dataset="lab")
    yield fresh_home
    plugins.reset_manager(None)


def loo_rmse_n(names) -> float:
    c = np.array([MEASURED[n] for n in MEASURED])
    all_names = list(MEASURED)
    pred = np.array([(c.sum() - ci) / (len(c) - 1) for ci in c])  # the mean of the others
    keep = [all_names.index(n) for n in names]
    newtons_per_c = 0.42 * 0.1 * math.pi * 75**2  # Eq. 1 at dp_max
    return newtons_per_c * math.sqrt(np.mean((pred[keep] - c[keep]) ** 2))


async def run_compare(pilot, app, gate: bool):
    from textual.widgets import Checkbox, Select

    screen = await switch_to(pilot, app, "3")
    await wait_until(pilot, lambda: screen.query_one("#dataset").names is not None, what="the datasets read")
    screen.query_one("#dataset", Select).value = "lab"
    screen.query_one("#gate", Checkbox).value = gate
    screen.result = None
    await pilot.press("f5")
    await wait_until(pilot, lambda: screen.result is not None, timeout=60, what="comparison")
    await wait_until(pilot, lambda: scatter_drawn(screen), what="the comparison shown")
    return screen


def scatter_drawn(screen, old=None) -> bool:
    """The comparison's scatter (another one than `old`) is mounted and its legend written: the result is shown
    (the screen shows it in steps after `result` is set)."""
    from textual_plotext import PlotextPlot

    plots = screen.query("#scatter").results(PlotextPlot)
    legend = screen.query("#scatter-legend")
    return any(p is not old for p in plots) and bool(legend) and bool(plain(legend.first()))


async def test_compare_shows_rmse_per_category_and_marks_fp_fn(lab, tmp_path):
    from textual.widgets import DataTable, Input, TabbedContent
    from textual_plotext import PlotextPlot

    install_methods(Mean)
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await run_compare(pilot, app, gate=False)  # the methods' own answers
        objects = screen.query_one("#objects", DataTable)
        assert [r.value for r in objects.rows] == list(MEASURED)
        # the mean of the others, leave-one-out; cyl80 (measured 0.10) predicted 0.25: a false positive
        assert cell_text(objects, "cyl80", "mean") == f"{0.75 / 3:.3f} FP"
        # the permeability filter refuses the 60 mm square that held (measured 0.20): a false negative
        assert cell_text(objects, "square60", "permeability") == "no FN"
        assert cell_text(objects, "plate", "permeability") == "ok"
        screen.query_one("#tabs", TabbedContent).active = "tab-rmse"
        rmse = screen.query_one("#rmse", DataTable)
        await wait_until(pilot, lambda: rmse.row_count and rmse.region.width > 0, what="the RMSE tab")
        assert cell_text(rmse, "mean", "LOO") == f"{loo_rmse_n(MEASURED):.1f}"
        assert cell_text(rmse, "mean", "flat") == f"{loo_rmse_n(['plate', 'square100']):.1f}"
        assert cell_text(rmse, "mean", "round") == f"{loo_rmse_n(['cyl80']):.1f}"
        assert cell_text(rmse, "mean", "FP") == "1" and cell_text(rmse, "mean", "FN") == "0"
        assert cell_text(rmse, "permeability", "LOO") == "–"  # classifies only: no force RMSE
        assert cell_text(rmse, "permeability", "FN") == "1"
        screen.query_one("#tabs", TabbedContent).active = "tab-scatter"
        await wait_until(pilot, lambda: screen.query("#scatter") and screen.query_one("#scatter").region.width > 0,
                         what="the scatter tab")
        assert screen.query_one("#scatter", PlotextPlot)
        # sort by the measured C column, then the other way round
        screen.query_one("#tabs", TabbedContent).active = "tab-objects"
        objects.focus()
        objects.move_cursor(column=3)
        await pilot.press("s")
        assert [r.value for r in objects.rows] == ["cyl80", "square60", "square100", "plate"]
        await pilot.press("s")
        assert [r.value for r in objects.rows] == ["plate", "square100", "square60", "cyl80"]
        # export through the dialog
        out = tmp_path / "cmp.csv"
        await pilot.press("ctrl+e")
        dialog = await wait_for_dialog(pilot, app, "PathDialog", "#path-input")
        dialog.query_one("#path-input", Input).value = str(out)
        await pilot.press("enter")
        await wait_until(pilot, lambda: app.screen is screen and out.exists(), what="the CSV written")
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 2 * len(MEASURED)
    fp = [r for r in rows if r["outcome"] == "FP"]
    assert [(r["object"], r["method"]) for r in fp] == [("cyl80", "mean")]
    assert float(next(r for r in rows if r["object"] == "plate" and r["method"] == "mean")["predicted_c"]) == \
        pytest.approx((0.25 + 0.20 + 0.10) / 3)


async def test_compare_with_the_gate_zeroes_parts_whose_porous_area_is_open(lab):
    """Gated (paper 4.6), the 60 mm square and the 80 mm cylinder leave most of the 95 mm porous area open: every
    method predicts C = 0 for them, so the mean method's false positive becomes a true negative and the square
    that held becomes a false negative."""
    from textual.widgets import DataTable

    install_methods(Mean)
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await run_compare(pilot, app, gate=True)
        objects = screen.query_one("#objects", DataTable)
        assert cell_text(objects, "cyl80", "mean") == "0.000"
        assert cell_text(objects, "square60", "mean") == "0.000 FN"
        assert cell_text(objects, "plate", "mean") == f"{0.55 / 3:.3f}"


async def test_calibration_can_be_cancelled_and_writes_nothing(lab):
    from textual.widgets import Button, ProgressBar, Select, Static

    install_methods(SlowFit)
    SlowFit.steps = 3000  # 30 s unless cancelled
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "4")
        await wait_until(pilot, lambda: screen.query_one("#dataset").names is not None, what="the datasets read")
        assert screen.query_one("#method", Select).value == "slowfit"
        screen.query_one("#dataset", Select).value = "lab"
        await pilot.press("f5")
        bar = screen.query_one("#progress", ProgressBar)
        await wait_until(pilot, lambda: (bar.progress or 0) > 5, what="progress")
        assert bar.total == 3000
        await pilot.press("escape")
        status = screen.query_one("#status", Static)
        await wait_until(pilot, lambda: "cancelled" in plain(status), what="cancelled")
        assert SlowFit.reached < SlowFit.steps  # the fit stopped when cancelled, it did not run to the end
        assert screen.query_one("#accept", Button).disabled
    assert not (lab / "grippers" / "default.toml").exists()


async def test_calibration_accepted_is_written_to_the_gripper(lab):
    from textual.widgets import Button, Select
    from textual_plotext import PlotextPlot

    from workbench import gripper as gripper_mod

    install_methods(SlowFit)
    SlowFit.steps = 3
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "4")
        await wait_until(pilot, lambda: screen.query_one("#dataset").names is not None, what="the datasets read")
        screen.query_one("#dataset", Select).value = "lab"
        await pilot.press("f5")
        await wait_until(pilot, lambda: screen.result is not None, what="calibration")
        assert not screen.query_one("#accept", Button).disabled
        # the curve is mounted after the result is set: waited for, as a race with the mount failed once
        await wait_until(pilot, lambda: screen.query("#curve").results(PlotextPlot), what="the calibration curve")
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: "accepted:" in plain(screen.query_one("#status")), what="accepted")
    data = tomllib.loads((lab / "grippers" / "default.toml").read_text())
    assert data["methods"]["slowfit"]["mean"] == pytest.approx(np.mean(list(MEASURED.values())))
    assert "report" not in data["methods"]["slowfit"]
    assert gripper_mod.get("default").calibration("slowfit")["mean"] == pytest.approx(0.2125)


async def test_data_screen_shows_objects_with_measured_c_and_their_grid(lab):
    from textual.widgets import DataTable, Select, Static

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "5")
        table = screen.query_one("#objects", DataTable)
        await wait_until(pilot, lambda: table.row_count == len(MEASURED), what="the objects read")  # in a worker
        assert screen.query_one("#dataset", Select).value == "lab"
        assert [r.value for r in table.rows] == list(MEASURED)
        assert [cell_text(table, n, "c") for n in MEASURED] == [f"{c:.3f}" for c in MEASURED.values()]
        assert cell_text(table, "cyl80", "category") == "round"
        table.focus()
        table.move_cursor(row=3)
        info = screen.query_one("#object-info", Static)
        await wait_until(pilot, lambda: "S_perm" in plain(info) and "cyl80" in plain(info), what="object grid")
        assert screen.query_one("#object-picture").rgb is not None
        # an 80 mm disc in the 95 mm porous area leaves about 1 - (40 / 47.5)² of it open
        porous = float(plain(info).split(",")[1].split("%")[0]) / 100
        assert porous == pytest.approx(1 - (40 / 47.5) ** 2, abs=0.02)


async def test_building_the_paper_dataset_can_be_cancelled(fresh_home, monkeypatch):
    from textual.widgets import ProgressBar, Static

    import workbench.datasets as datasets

    # building all 31 shapes can finish before Escape lands on a fast machine; slow each one down so the cancel
    # is always pressed mid-build
    real_generate = datasets.generate
    pressed = threading.Event()  # Escape is pressed: the objects after the first are built only then
    built = []

    def slow_generate(*args, **kwargs):
        if built:
            assert pressed.wait(30)
        built.append(1)
        return real_generate(*args, **kwargs)

    monkeypatch.setattr(datasets, "generate", slow_generate)
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "5")
        await pilot.press("ctrl+b")
        bar = screen.query_one("#progress", ProgressBar)
        await wait_until(pilot, lambda: (bar.progress or 0) >= 1, what="first object built")
        total = bar.total
        try:
            await pilot.press("escape")
        finally:
            pressed.set()
        status = screen.query_one("#status", Static)
        await wait_until(pilot, lambda: "cancelled" in plain(status), what="cancelled")
    with Store() as s:
        n = len(s.list_objects("paper-training"))
    assert 1 <= n < total


class CountingFit(SlowFit):
    """SlowFit whose every fit is numbered (the summary shows `run = n`): tells a second result from the first."""

    name = "countingfit"
    runs = 0

    def fit(self, training, gripper, progress=None):
        state = super().fit(training, gripper, progress)
        CountingFit.runs += 1
        state["run"] = CountingFit.runs
        return state


class NoCurve(Mean):
    """A calibratable method that reports no RMSE curve (as the ensemble): the screen shows a note instead."""

    name = "nocurve"
    stores_state = True


async def calibrate_once(pilot, screen, method: str, expect_run: int | None = None):
    from textual.widgets import Select, Static

    screen.query_one("#method", Select).value = method
    screen.result = None
    await pilot.press("f5")
    await wait_until(pilot, lambda: screen.result is not None, what=f"calibration {method}")
    await settle(pilot)  # the result shown: its curve (or the note) mounted in place of the old one
    await wait_until(pilot, lambda: plain(screen.query_one("#summary", Static)).startswith(f"{method} for default")
                     and (expect_run is None or f"run = {expect_run}" in plain(screen.query_one("#summary"))),
                     what=f"the summary of calibration {method}")
    summary = plain(screen.query_one("#summary", Static))
    assert summary.startswith(f"{method} for default")
    if expect_run is not None:
        assert f"run = {expect_run}" in summary


async def test_calibrating_twice_replaces_the_curve(lab):
    """A second calibration used to crash the app (DuplicateIds 'curve' / 'curve-empty'): the old curve's removal
    was not awaited before the new one, with the same id, was mounted."""
    from textual.widgets import Select, Static
    from textual_plotext import PlotextPlot

    install_methods(CountingFit, NoCurve)
    SlowFit.steps = 3
    CountingFit.runs = 0
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "4")
        await wait_until(pilot, lambda: screen.query_one("#dataset").names is not None, what="the datasets read")
        screen.query_one("#dataset", Select).value = "lab"
        box = screen.query_one("#curve-box")
        await calibrate_once(pilot, screen, "countingfit", expect_run=1)
        first = screen.query_one("#curve", PlotextPlot)
        await calibrate_once(pilot, screen, "countingfit", expect_run=2)
        assert app.is_running
        curves = list(box.query(PlotextPlot))
        assert len(curves) == 1 and curves[0] is not first  # replaced, not added beside the old one
        await calibrate_once(pilot, screen, "nocurve")
        await calibrate_once(pilot, screen, "nocurve")
        assert app.is_running
        assert [w.id for w in box.children] == ["curve-empty"]
        assert "no RMSE-over-diameter curve" in plain(screen.query_one("#curve-empty", Static))
        await calibrate_once(pilot, screen, "countingfit", expect_run=3)
        assert [w.id for w in box.children] == ["curve", "curve-legend"]
        assert "linear" in plain(screen.query_one("#curve-legend", Static))  # which colour is which fit
        assert "done in" in plain(screen.query_one("#status", Static))
    assert app.return_code in (None, 0)


async def test_comparing_twice_replaces_the_scatter_and_its_legend_is_outside_the_plot(lab):
    from textual.widgets import Static, TabbedContent
    from textual_plotext import PlotextPlot

    install_methods(Mean)
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await run_compare(pilot, app, gate=False)
        first = screen.query_one("#scatter", PlotextPlot)
        screen.query_one("#objects").focus()
        screen.result = None
        await pilot.press("f5")
        await wait_until(pilot, lambda: screen.result is not None, timeout=60, what="second comparison")
        await wait_until(pilot, lambda: scatter_drawn(screen, old=first), what="the second comparison shown")
        await settle(pilot)
        assert app.is_running
        plots = list(screen.query_one("#tab-scatter").query(PlotextPlot))
        assert len(plots) == 1 and plots[0] is not first
        screen.query_one("#tabs", TabbedContent).active = "tab-scatter"
        plot = plots[0]
        await wait_until(pilot, lambda: plot.region.height > 0, what="the scatter tab")
        await settle(pilot)  # drawn at its size
        drawn = plot.render().plain
        # plotext draws its legend in the data area's top-left corner: no method name, no "y = x" in the plot
        assert "mean" not in drawn and "y = x" not in drawn
        legend = plain(screen.query_one("#scatter-legend", Static))
        assert "mean" in legend and "y = x" in legend and "threshold" in legend
        assert "permeability" not in legend  # it classifies only: no point in the scatter
        assert plot.size.height >= 10  # the plot keeps the pane, the legend takes a line under it


async def test_compare_progress_says_which_method_and_fold(lab, monkeypatch):
    """The status named only the running fit's counter ("slowfit: searching 12/40"), over and over for every fold
    of every method: it now says the method (k of n), the leave-one-out fold and the fit's counter, with the time
    it has run, and the bar moves within a fold."""
    from textual.widgets import ProgressBar, Select, Static

    from workbench import validate

    # the folds fitted in turn, as this status shows them: a 0.4 s fit that a loaded machine stretches past
    # PREFIT_MIN_SECONDS had its folds fitted ahead in worker processes ("fold fits 2/16"), and this test waited
    # for a fold's line that never came
    monkeypatch.setattr(validate, "PREFIT_MIN_SECONDS", float("inf"))
    install_methods(SlowFit)  # permeability first, then slowfit: 2 methods, 4 training objects, no validation
    SlowFit.steps = 40  # 0.4 s a fit, 5 fits
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "3")
        await wait_until(pilot, lambda: screen.query_one("#dataset").names is not None, what="the datasets read")
        screen.query_one("#dataset", Select).value = "lab"
        status = screen.query_one("#status", Static)
        bar = screen.query_one("#progress", ProgressBar)
        seen = []
        await pilot.press("f5")
        await wait_until(pilot, lambda: seen.append(plain(status)) or "leave-one-out 2/4 · searching" in seen[-1],
                         timeout=30, what="a fold's status")
        text = seen[-1]
        assert text.startswith("slowfit (2/2) · leave-one-out 2/4 · searching ")
        assert text.endswith("elapsed")
        assert bar.total == 2 * (1 + 4)
        assert bar.progress == 7  # slowfit's second fold (step 8 of 10) is running
        await wait_until(pilot, lambda: screen.result is not None, timeout=60, what="comparison")
        assert plain(status).startswith("4 training, 0 validation objects")


class StubbornFit(SlowFit):
    """A fit with a long step that does not look at cancel (as a solver call): cancelling waits for it."""

    name = "stubbornfit"
    in_long_step = False
    release = threading.Event()  # the long step ends when the test has watched the status long enough

    def fit(self, training, gripper, progress=None):
        for i in range(5):
            time.sleep(0.01)
            if progress:
                progress(i, 10, "warming up")
        StubbornFit.in_long_step = True
        StubbornFit.release.wait(30)
        StubbornFit.in_long_step = False
        if progress:
            progress(5, 10, "warming up")  # raises Cancelled once cancelled
        return Mean.fit(self, training, gripper)


async def test_compare_keeps_saying_it_is_cancelling_until_the_run_ends(lab):
    """After Escape the status said "cancelling after the current step …" for less than a second: the 1 s ticker
    (and the progress messages) wrote the run's position over it."""
    import asyncio

    from textual.widgets import Select, Static

    install_methods(StubbornFit)
    StubbornFit.in_long_step = False
    StubbornFit.release.clear()
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "3")
        await wait_until(pilot, lambda: screen.query_one("#dataset").names is not None, what="the datasets read")
        screen.query_one("#dataset", Select).value = "lab"
        status = screen.query_one("#status", Static)
        await pilot.press("f5")
        try:
            await wait_until(pilot, lambda: StubbornFit.in_long_step, what="the long step")
            await pilot.press("escape")
            await wait_until(pilot, lambda: plain(status).startswith("cancelling"), what="cancelling")
            loop = asyncio.get_running_loop()
            end = loop.time() + 2.2  # past the 1 s ticker's next two ticks, within the long step
            seen = []
            while loop.time() < end:  # the status as the operator watches it (a sample every 50 ms)
                seen.append(plain(status))
                await pilot.pause(0.05)
        finally:
            StubbornFit.release.set()
        assert len(seen) > 10 and all(s.startswith("cancelling after the current step") for s in seen), seen
        assert seen[-1].endswith("elapsed")
        await wait_until(pilot, lambda: "cancelled after" in plain(status), what="cancelled")
        assert screen.result is None
