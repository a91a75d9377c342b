"""Register results in the TUI: type two attempts, see the live Eq. 1 fit, save them in one transaction and find
them in the database; a bad row saves nothing; a CSV loads; deleting a saved attempt asks first."""

from __future__ import annotations

import math

import pytest

from test_tui import (
    SIZE, busy, footer_shows_every_binding, labels_shown_whole, line_at, plain, screen_lines, settle, switch_to, toasts,
    wait_for_dialog, wait_until,
)
from workbench.store import Store
from workbench.tui.app import WorkbenchApp

A_TMAX_MM2 = math.pi * 75**2  # default gripper, 150 mm


def force_n(c, dp_bar):
    return c * dp_bar * 0.1 * A_TMAX_MM2  # Eq. 1 with 1 bar = 0.1 N/mm²


@pytest.fixture
def lab_object(fresh_home, shapes_dir):
    with Store() as s:
        s.add_dataset("lab")
        s.add_object("lab", "square60", shapes_dir / "square60.stl", category="box", split="validation")
    return ("lab", "square60")


async def open_register(pilot, app):
    screen = await switch_to(pilot, app, "2")
    await wait_until(pilot, lambda: screen.objects is not None and settled(screen)
                     and screen.query_one("#attempts").region.width > 0,
                     what="the register screen filled and laid out")
    await settle(pilot)  # its first resize handled (the wide layout adds a column)
    return screen


def settled(screen) -> bool:
    """The Register screen shows the object and gripper its Selects show (or asks about unsaved attempts first),
    and none of its reads or writes is under way."""
    from workbench.tui.dialogs import UnsavedDialog

    asking = isinstance(screen.app.screen, UnsavedDialog)
    return (asking or screen._shown == screen._chosen()) and not busy(screen)


async def choose_object(pilot, screen, value, which: str = "#object"):
    """Set the object (or gripper) Select as the operator does, and wait until the screen followed it."""
    from textual.widgets import Select

    from workbench.tui.dialogs import UnsavedDialog

    screen.query_one(which, Select).value = value
    await wait_until(pilot, lambda: settled(screen), what=f"{which} {value} shown")
    if isinstance(screen.app.screen, UnsavedDialog):  # asked first: the question laid out
        await wait_for_dialog(pilot, screen.app, type(screen.app.screen).__name__, "Button")


async def test_register_two_attempts_and_find_them_in_the_database(lab_object):
    from textual.widgets import DataTable, Select, Static

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        await choose_object(pilot, screen, lab_object)
        await pilot.click("#dp")
        f1, f2 = force_n(0.2, 0.4), force_n(0.2, 0.2)
        await pilot.press(*"0.4", "enter", *f"{f1:.4f}", "enter")
        await pilot.press(*"0.2", "enter", *f"{f2:.4f}", "enter")
        table = screen.query_one("#attempts", DataTable)
        assert table.row_count == 2
        fit = plain(screen.query_one("#fit", Static))
        assert "C_combined 0.2000" in fit and "R² 1.000" in fit and "2 (2 new)" in fit
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: table.row_count == 2 and all(a.saved_id for a in screen.attempts),
                         what="saved")
    with Store() as s:
        rows = s.attempts("square60", "default", dataset="lab")
        res = s.results(object="square60", gripper="default", dataset="lab")
    assert [(r.dp_bar, round(r.force_n, 4)) for r in rows] == [(0.4, round(f1, 4)), (0.2, round(f2, 4))]
    assert rows[0].operator
    assert res[0].c_combined == pytest.approx(0.2, abs=1e-6) and res[0].n_attempts == 2


async def test_a_bad_row_saves_nothing_and_delete_asks_first(lab_object):
    from textual.widgets import DataTable, Select

    from workbench.tui.dialogs import ConfirmDialog
    from workbench.tui.register import Attempt

    with Store() as s:
        s.add_attempts("square60", "default", [(0.3, force_n(0.1, 0.3))], "earlier", dataset="lab")
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        await choose_object(pilot, screen, lab_object)
        assert [a.saved_id is not None for a in screen.attempts] == [True]
        # the form refuses a Δp above the gripper's range ...
        await pilot.click("#dp")
        await pilot.press(*"0.9", "enter", *"100", "enter")
        assert len(screen.attempts) == 1
        # ... and the store refuses a bad row as a whole (checked by the store, not only by the form)
        screen.attempts += [Attempt(0.2, 50.0), Attempt(0.2, -5.0)]
        screen._refresh()
        shown = len(toasts(app))
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: len(toasts(app)) > shown and settled(screen), what="the refusal")
        with Store() as s:
            assert len(s.attempts("square60", "default", dataset="lab")) == 1
        # delete the saved attempt: a confirmation first; "n" keeps it, "y" deletes it
        screen.attempts = screen.attempts[:1]
        screen._refresh()
        table = screen.query_one("#attempts", DataTable)
        table.focus()
        table.move_cursor(row=0)
        await pilot.press("delete")
        assert isinstance(await wait_for_dialog(pilot, app, "ConfirmDialog", "Button"), ConfirmDialog)
        await pilot.press("n")
        await wait_until(pilot, lambda: app.screen is screen and settled(screen), what="the dialog closed")
        with Store() as s:
            assert len(s.attempts("square60", "default", dataset="lab")) == 1
        await pilot.press("delete")
        await wait_for_dialog(pilot, app, "ConfirmDialog", "Button")
        await pilot.press("y")
        await wait_until(pilot, lambda: app.screen is screen and settled(screen) and not screen.attempts,
                         what="the attempt deleted")
        with Store() as s:
            assert s.attempts("square60", "default", dataset="lab") == []
        assert screen.attempts == []


async def test_add_the_assessed_part_as_an_object(fresh_home, shapes_dir):
    from textual.widgets import Input, Select

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        app.assessed_path = str(shapes_dir / "plate.stl")
        screen = await open_register(pilot, app)
        await pilot.press("ctrl+n")
        form = await wait_for_dialog(pilot, app, "FormDialog", ".form-label")
        labels_shown_whole(app)  # "split (training/validation/unlabelled)" was cut at 24 cells
        assert form.query_one("#f-name", Input).value == "plate"
        form.query_one("#f-category", Input).value = "flat"
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: app.screen is screen and settled(screen)
                         and screen.query_one("#object", Select).value == ("lab", "plate"), what="the new object")
    with Store() as s:
        obj = s.get_object("plate", "lab")
    assert obj.category == "flat" and obj.split == "validation"


# ----------------------------------------------------------------------------- quitting with unsaved attempts


async def type_attempt(pilot, screen, lab_object, dp="0.3", force="120"):
    await choose_object(pilot, screen, lab_object)
    await pilot.click("#dp")
    await pilot.press(*dp, "tab", *force, "enter")
    assert [a.saved_id for a in screen.attempts] == [None]


async def test_quitting_with_unsaved_attempts_asks_first(lab_object):
    """An attempt typed in but not saved was lost silently on ctrl+q."""
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        await type_attempt(pilot, screen, lab_object)
        await pilot.press("ctrl+q")

        from workbench.tui.dialogs import QuitDialog

        assert isinstance(await wait_for_dialog(pilot, app, "QuitDialog", "#quit-text"), QuitDialog)
        assert app.is_running  # not gone yet: it asks
        assert "1 unsaved attempt of lab/square60 with default" in plain(app.screen.query_one("#quit-text"))
        await pilot.press("enter")  # the focus starts on Stay: a stray Enter loses nothing
        await wait_until(pilot, lambda: app.screen is screen, what="back on Register")
        assert app.is_running and len(screen.attempts) == 1
        # from another screen too: the Register screen's attempts are still unsaved
        app.switch_mode("compare")
        await wait_until(pilot, lambda: app.current_mode == "compare" and app.screen.is_mounted, what="compare")
        await pilot.press("ctrl+q")
        await wait_for_dialog(pilot, app, "QuitDialog", "#quit-text")
        assert "1 unsaved attempt" in plain(app.screen.query_one("#quit-text"))
        await pilot.press("escape")
        await wait_until(pilot, lambda: app.current_mode == "compare" and not isinstance(app.screen, QuitDialog),
                         what="the dialog closed")
        app.switch_mode("register")
        await wait_until(pilot, lambda: app.screen is screen, what="register")
        await pilot.press("ctrl+q")
        await wait_for_dialog(pilot, app, "QuitDialog", "#quit-text")
        await pilot.press("escape")  # stay
        await wait_until(pilot, lambda: app.screen is screen, what="back on Register")
        assert app.is_running
        await pilot.press("ctrl+q")
        await wait_for_dialog(pilot, app, "QuitDialog", "#quit-text")
        await pilot.press("d")  # quit without saving, as the operator said
        await wait_until(pilot, lambda: not app.is_running, what="quitting")
    assert app.return_code == 0 and not app.is_running
    with Store() as s:
        assert s.attempts("square60", "default", dataset="lab") == []
    # save and quit: the attempt is in the database once the app has gone
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        await type_attempt(pilot, screen, lab_object)
        await pilot.press("ctrl+q")
        await wait_for_dialog(pilot, app, "QuitDialog", "#quit-text")
        await pilot.press("s")
        await wait_until(pilot, lambda: not app.is_running, what="saving and quitting")
    assert app.return_code == 0 and not app.is_running
    with Store() as s:
        rows = s.attempts("square60", "default", dataset="lab")
    assert [(r.dp_bar, r.force_n) for r in rows] == [(0.3, 120.0)]


async def test_unsaved_attempts_without_an_object_cannot_be_saved_on_quit(fresh_home):
    from textual.widgets import Button

    from workbench.tui.dialogs import QuitDialog
    from workbench.tui.register import Attempt

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        screen.attempts.append(Attempt(0.3, 120.0))
        screen._refresh()
        await pilot.press("ctrl+q")
        dialog = await wait_for_dialog(pilot, app, "QuitDialog", "#quit-text")
        assert isinstance(dialog, QuitDialog) and not dialog.query("#save")
        assert "cannot be saved" in plain(dialog.query_one("#quit-text"))
        await pilot.press("s")  # no saving offered: nothing happens
        await settle(pilot)
        assert app.screen is dialog and app.is_running
        assert "without saving" in str(dialog.query_one("#discard", Button).label)
        await pilot.press("n")
        await wait_until(pilot, lambda: app.screen is screen, what="back on Register")
        assert app.is_running


async def test_quitting_while_a_long_job_runs_asks_first(fresh_home):
    """Any screen's worker still running (a compare or a calibration) is named before quitting stops it; an
    assessment's workers are not asked about (redone in seconds)."""
    import threading

    release = threading.Event()
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        worker = screen.run_worker(lambda: release.wait(20), thread=True, group="calibrate")
        try:
            await wait_until(pilot, lambda: worker.is_running, what="the job running")
            await pilot.press("ctrl+q")

            from workbench.tui.dialogs import QuitDialog

            assert isinstance(await wait_for_dialog(pilot, app, "QuitDialog", "#quit-text"), QuitDialog)
            assert app.is_running  # not gone yet: it asks
            assert "calibrate (Register screen)" in plain(app.screen.query_one("#quit-text"))
            assert not app.screen.query("#save")
            await pilot.press("escape")
            await wait_until(pilot, lambda: app.screen is screen, what="back on Register")
            release.set()
            await wait_until(pilot, lambda: worker.is_finished, what="the job done")
            # only an assessment is running now: ctrl+q quits at once
            busy = threading.Event()
            job = screen.run_worker(lambda: busy.wait(20), thread=True, group="assess")
            await wait_until(pilot, lambda: job.is_running, what="the assessment running")
            await pilot.press("ctrl+q")
            await wait_until(pilot, lambda: not app.is_running, what="quitting at once")
            busy.set()
        finally:
            release.set()
    assert app.return_code == 0 and not app.is_running


# ----------------------------------------------------------------------------- the layout at 80 columns


async def test_register_fields_and_columns_fit_at_80_columns(lab_object):
    from textual.widgets import DataTable, Select

    with Store() as s:
        s.add_attempts("square60", "default", [(0.3, force_n(0.1, 0.3))], "a-long-operator-name", dataset="lab")
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        select = screen.query_one("#object", Select)
        await wait_until(pilot, lambda: select.prompt in line_at(app, select), timeout=10,
                         what="the prompt drawn whole")
        # each number field is followed by its unit once (no placeholder repeating it)
        row = line_at(app, screen.query_one("#dp").parent)
        assert row.count("bar") == 1 and row.split("Add")[0].count(" N ") == 1, row
        await choose_object(pilot, screen, lab_object)
        table = screen.query_one("#attempts", DataTable)
        table.focus()
        await settle(pilot)  # laid out with its row
        assert table.row_count == 1 and screen.attempts[0].saved_id
        assert table.max_scroll_x == 0  # every column fits: none is cut
        saved_at = cell_text_of(table, 0, "state")
        assert len(saved_at) == 11  # "12-15 02:30"
        await wait_until(pilot, lambda: any(saved_at in line for line in screen_lines(app)), timeout=10,
                         what=f"the saved time {saved_at} drawn whole")
        await footer_shows_every_binding(app, pilot)
    app = WorkbenchApp()
    async with app.run_test(size=(120, 30)) as pilot:  # wide: the operator ("by") column too, whole
        screen = await open_register(pilot, app)
        await choose_object(pilot, screen, lab_object)
        # the history arrives from a worker: drawn once the table repaints
        await wait_until(pilot, lambda: any("a-long-operator-name" in line for line in screen_lines(app)),
                         what="the operator column drawn whole")
        table = screen.query_one("#attempts", DataTable)
        assert "who" in [c.value for c in table.columns] and table.max_scroll_x == 0


def cell_text_of(table, row: int, col_key: str) -> str:
    value = table.get_cell(table.coordinate_to_cell_key((row, 0)).row_key, col_key)
    return value.plain if hasattr(value, "plain") else str(value)


# ----------------------------------------------------------------------------- changing object or gripper


@pytest.fixture
def two_objects(lab_object, shapes_dir):
    """lab/square60 and lab/plate, and a second gripper `small` (100 mm, so another A_tmax)."""
    from workbench import gripper as gripper_mod

    with Store() as s:
        s.add_object("lab", "plate", shapes_dir / "plate.stl", category="flat", split="validation")
    gripper_mod.save(gripper_mod.Gripper("small", diameter_mm=100.0, porous_diameter_mm=60.0))
    return ("lab", "square60"), ("lab", "plate")


def stored(obj: str, grip: str = "default") -> list[tuple[float, float]]:
    with Store() as s:
        return [(r.dp_bar, r.force_n) for r in s.attempts(obj, grip, dataset="lab")]


async def change_select(pilot, screen, which: str, value):
    await choose_object(pilot, screen, value, which)


async def type_one_and_switch(pilot, app, typed_for, which: str, other):
    """On Register: one unsaved attempt typed for `typed_for`, then `which` Select changed to `other`; the
    question it raises is on screen. Returns the Register screen."""
    from workbench.tui.dialogs import UnsavedDialog

    screen = await open_register(pilot, app)
    await type_attempt(pilot, screen, typed_for, "0.35", "140")
    await change_select(pilot, screen, which, other)
    assert isinstance(app.screen, UnsavedDialog)
    return screen


@pytest.mark.parametrize("which", ["#object", "#gripper"])
async def test_changing_object_or_gripper_with_unsaved_attempts_asks_and_stay_keeps_them(two_objects, which):
    """An unsaved attempt typed for one object moved silently to the next object (or gripper) chosen, and ctrl+s
    then saved it for that one: now the operator is asked, and Stay puts the selection back without asking
    again."""
    from textual.widgets import Select

    from workbench.tui.dialogs import UnsavedDialog

    square, plate = two_objects
    other = plate if which == "#object" else "small"
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        await type_attempt(pilot, screen, square, "0.35", "140")
        fit_before = plain(screen.query_one("#fit"))
        await change_select(pilot, screen, which, other)
        dialog = app.screen
        assert isinstance(dialog, UnsavedDialog)
        text = plain(dialog.query_one("#unsaved-text"))
        assert "1 unsaved attempt of lab/square60 with default" in text
        assert ("lab/plate with default" if which == "#object" else "lab/square60 with small") in text
        assert all(any(str(b.label) in line for line in screen_lines(app)) for b in dialog.query("Button"))
        await pilot.press("enter")  # the focus starts on Stay: a stray Enter loses nothing
        await wait_until(pilot, lambda: app.screen is screen and settled(screen), what="back on Register")
        await settle(pilot)  # the Selects put back post their changes: they must not ask again
        assert app.screen is screen  # asked once: putting the selection back asks nothing
        assert screen.query_one("#object", Select).value == square
        assert screen.query_one("#gripper", Select).value == "default"
        assert [(a.dp_bar, a.force_n, a.saved_id) for a in screen.attempts] == [(0.35, 140.0, None)]
        assert plain(screen.query_one("#fit")) == fit_before  # C with the default gripper's A_tmax still
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: screen.attempts and screen.attempts[0].saved_id, what="saved")
    assert stored("square60") == [(0.35, 140.0)]
    assert stored("plate") == [] and stored("square60", "small") == []


@pytest.mark.parametrize("which", ["#object", "#gripper"])
async def test_changing_object_or_gripper_can_save_the_attempts_where_they_were_typed(two_objects, which):
    from textual.widgets import Select

    square, plate = two_objects
    other = plate if which == "#object" else "small"
    with Store() as s:  # the other one's history is shown after the switch, without the new attempt
        s.add_attempts(*(("plate", "default") if which == "#object" else ("square60", "small")),
                       [(0.2, 50.0)], "earlier", dataset="lab")
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await type_one_and_switch(pilot, app, square, which, other)
        await pilot.press("s")
        await wait_until(pilot, lambda: app.screen is screen and settled(screen), what="saved and switched")
        assert app.screen is screen
        assert screen.query_one(which, Select).value == other
        assert [(a.dp_bar, a.force_n, a.saved_id is not None) for a in screen.attempts] == [(0.2, 50.0, True)]
        await pilot.press("ctrl+s")  # nothing new to save for the other one
        await settle(pilot)
        await wait_until(pilot, lambda: settled(screen), what="nothing under way")
    assert stored("square60") == [(0.35, 140.0)]
    assert stored("plate") == ([(0.2, 50.0)] if which == "#object" else [])
    assert stored("square60", "small") == ([] if which == "#object" else [(0.2, 50.0)])


@pytest.mark.parametrize("which", ["#object", "#gripper"])
async def test_changing_object_or_gripper_can_discard_the_attempts(two_objects, which):
    from textual.widgets import Select

    square, plate = two_objects
    other = plate if which == "#object" else "small"
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await type_one_and_switch(pilot, app, square, which, other)
        await pilot.press("d")
        await wait_until(pilot, lambda: app.screen is screen and settled(screen), what="discarded and switched")
        assert app.screen is screen
        assert screen.query_one(which, Select).value == other
        assert screen.attempts == []
        # and back: nothing is unsaved now, so nothing asks
        await change_select(pilot, screen, which, square if which == "#object" else "default")
        assert app.screen is screen
        assert screen.attempts == []
    assert stored("square60") == [] and stored("plate") == [] and stored("square60", "small") == []


async def test_attempts_typed_before_any_object_is_chosen_go_to_the_object_chosen(two_objects):
    from workbench.tui.register import Attempt

    square, _ = two_objects
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        screen.attempts.append(Attempt(0.3, 120.0))
        screen._refresh()
        await change_select(pilot, screen, "#object", square)
        assert app.screen is screen  # not typed for any other object: nothing to ask
        assert [a.saved_id for a in screen.attempts] == [None]
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: screen.attempts[0].saved_id, what="saved")
    assert stored("square60") == [(0.3, 120.0)]


async def test_add_part_form_takes_the_first_keys_typed(fresh_home, shapes_dir):
    """The form opened with no field focused: what the operator typed first went nowhere."""
    from textual.widgets import Input

    from workbench.tui.dialogs import FormDialog

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        app.assessed_path = str(shapes_dir / "plate.stl")
        await open_register(pilot, app)
        await pilot.press("ctrl+n")
        form = await wait_for_dialog(pilot, app, "FormDialog", "Input")
        await settle(pilot)
        assert isinstance(form, FormDialog)
        assert app.focused is form.query_one("#f-name", Input)
        await pilot.press(*"disc")  # the initial name is selected: typing replaces it
        assert form.query_one("#f-name", Input).value == "disc"


async def test_attempts_being_saved_are_not_saved_twice_and_one_typed_meanwhile_stays(lab_object, monkeypatch):
    """While the save worker writes, a second save (ctrl+s, or the quit dialog's) is refused, and an attempt typed
    meanwhile is neither written with them nor dropped when they are."""
    import threading

    from textual.widgets import Select

    from workbench.tui.register import Attempt, RegisterScreen

    release = threading.Event()
    real_write = RegisterScreen._write

    def slow_write(obj, grip, rows, operator):
        release.wait(20)
        real_write(obj, grip, rows, operator)

    monkeypatch.setattr(RegisterScreen, "_write", staticmethod(slow_write))
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        await choose_object(pilot, screen, lab_object)
        screen.attempts.append(Attempt(0.3, force_n(0.2, 0.3)))
        screen._refresh()
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: busy(screen), what="the save worker writing")
        assert await screen.save_unsaved_work() == "a save is still being written: try again in a moment"
        screen.attempts.append(Attempt(0.4, force_n(0.2, 0.4)))  # typed while the first is written
        assert screen.unsaved_work()[0].startswith("1 unsaved attempt ")
        release.set()
        await wait_until(pilot, lambda: not screen.draft.saving, what="save done")
        await wait_until(pilot, lambda: settled(screen), what="the saved attempts shown")
        assert [a.dp_bar for a in screen.attempts if a.saved_id is None] == [0.4]
    with Store() as s:
        assert [r.dp_bar for r in s.attempts("square60", "default", dataset="lab")] == [0.3]
