"""The whole operator day at 80 × 24, as one operator does it: open a part, read the one recommendation, enter the
mass, see where to place the gripper, register attempts on the part, find the assessment in the history, write its
report, quit; and a snapshot of the Assess screen with all of it on."""

from __future__ import annotations

import pytest

from test_tui import SIZE, no_training, plain, settle, toasts, type_path, wait_for_dialog, wait_until  # noqa: F401
from test_tui_assess import acs_validated, assessed, pocket  # noqa: F401
from workbench.tui.app import WorkbenchApp


async def test_the_operator_day(fresh_home, pocket, no_training, acs_validated):
    from textual.widgets import DataTable, Select

    from workbench.store import Store
    from workbench.tui.history import HistoryScreen

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        assess = app.screen
        await type_path(pilot, pocket)  # open the part
        await assessed(pilot, app)
        assert plain(assess.query_one("#rec")).startswith("★ acs TEST C 0.156")  # one answer, with its reason
        await pilot.click("#mass")
        await pilot.press("1", "enter")  # its mass: the Δp it needs
        await wait_until(pilot, lambda: "1 kg×2: Δp" in plain(assess.query_one("#rec")), what="Δp for 1 kg")
        await wait_until(pilot, lambda: plain(assess.query_one("#placement")).startswith("better at x 100"),
                         timeout=120, what="placement")
        await pilot.press("m")  # the placement map
        assert "workbench place pocket.xyz -m acs" in plain(assess.query_one("#detail"))
        # register attempts on this part: it becomes an object, two pulls are saved
        await pilot.press("ctrl+n")
        await wait_until(pilot, lambda: app.current_mode == "register", what="register")
        register = app.screen
        await pilot.press("ctrl+n")
        await wait_for_dialog(pilot, app, "FormDialog", "Input")
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: register.query_one("#object", Select).value == ("lab", "pocket"),
                         what="the part as an object")  # the choices are read again in a worker first
        await pilot.click("#dp")
        await pilot.press(*"0.4", "tab", *"200", "enter", *"0.3", "tab", *"150", "enter")
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: register.attempts and all(a.saved_id for a in register.attempts),
                         what="attempts saved")
        # the history has the assessment; its report is written from Assess
        await pilot.press("f6")
        await wait_for_dialog(pilot, app, "HistoryScreen", "#assessments")
        assert isinstance(app.screen, HistoryScreen)
        history = app.screen
        table = history.query_one("#assessments", DataTable)
        await wait_until(pilot, lambda: table.row_count >= 1, what="an assessment on record")
        await pilot.press("escape")
        register.query_one("#attempts").focus()
        await pilot.press("1")
        await wait_until(pilot, lambda: app.current_mode == "assess", what="assess")
        await pilot.press("f7")
        await wait_until(pilot, lambda: any("report written to" in t for t in toasts(app)), timeout=60,
                         what="the report")
        await pilot.press("ctrl+q")  # nothing unsaved: quits at once
        await wait_until(pilot, lambda: not app.is_running, what="quit")
    with Store() as s:
        assert len(s.attempts("pocket", "default")) == 2


def test_snapshot_assess_with_recommendation_mass_and_placement(fresh_home, pocket, no_training, acs_validated,
                                                                snap_compare, monkeypatch, tmp_path):
    """Times differ from run to run: the time column is blanked before the picture is taken."""
    from textual.widgets import Input

    monkeypatch.chdir(tmp_path)
    app = WorkbenchApp(file=str(pocket))

    async def day(pilot):
        screen = app.screen
        await wait_until(pilot, lambda: screen._order and len(screen._predictions) == len(screen._order),
                         what="every method")
        screen.query_one("#mass", Input).value = "1"
        await wait_until(pilot, lambda: screen._placement is not None, timeout=120, what="placement")
        table = screen.query_one("#methods")
        for name in screen._order:
            table.update_cell(name, "secs", "", update_width=True)
        path = screen.query_one("#path", Input)
        path.value = pocket.name  # the temporary folder differs between runs
        for field in screen.query(Input):
            field.cursor_blink = False
        table.focus()
        await settle(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=day)
