"""The terminal workbench driven with Pilot at 80 × 24: assess (every method's row, pending then filled, known
permeability figures, layers), a bad file, help, screens, grippers (copy + edit, active gripper), quitting."""

from __future__ import annotations

import os
import asyncio
import threading
import tomllib

import numpy as np
import pytest

from workbench.hookspecs import hookimpl
from workbench.methods import Method
from workbench.plugins import get_manager
from workbench.tui.app import WorkbenchApp

SIZE = (80, 24)


POLL_S = 0.02  # how often a wait looks at its condition again (the app runs in between)
MODES = {"1": "assess", "2": "register", "3": "compare", "4": "calibrate", "5": "data"}


async def wait_until(pilot, condition, timeout: float = 30.0, what: str = "condition"):
    """Let the app run until `condition()` holds, looking every POLL_S; fail the test naming `what` if it does not
    within `timeout` seconds (generous: a loaded machine is slow, a met condition returns at once)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not condition():
        if loop.time() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        if pilot.app.is_running:
            await pilot.pause(POLL_S)
        else:  # quitting: no screen left to wait on
            await asyncio.sleep(POLL_S)


async def settle(pilot):
    """Let the app handle every message pending now, and what they post, until it is idle (Textual's own wait, no
    fixed time): before checking that something did NOT happen."""
    await pilot.pause()


def busy(screen, group: str | None = None) -> bool:
    """A worker of this screen (of `group`, when given) is still pending or running (a read, a write, a run)."""
    return any(w.node is screen and not w.is_finished and group in (None, w.group) for w in screen.app.workers)


async def switch_to(pilot, app, key: str):
    """Press a screen's number key as an operator does (from the table, outside any text field); the new screen,
    once it is shown."""
    app.screen.query_one("#methods").focus()
    await pilot.press(key)
    await wait_until(pilot, lambda: app.current_mode == MODES[key] and app.screen.is_mounted,
                     what=f"the {MODES[key]} screen")
    return app.screen


async def type_path(pilot, path) -> None:
    """Click the Assess screen's part field and type `path`, Enter: as an operator assesses a part."""
    await pilot.click("#path")
    await pilot.press(*str(path), "enter")


async def open_copy_gripper_form(pilot, app):
    """Data screen, Grippers tab, `c` on the first gripper: the copy form (returned)."""
    from textual.widgets import DataTable, TabbedContent

    screen = await switch_to(pilot, app, "5")
    await show_grippers_tab(pilot, screen)
    screen.query_one("#grippers", DataTable).focus()
    await pilot.press("c")
    return await wait_for_dialog(pilot, app, "FormDialog", ".form-label")


async def show_grippers_tab(pilot, screen):
    """The Data screen's Grippers tab, once its table is listed and laid out (a hidden table takes no focus)."""
    from textual.widgets import DataTable, TabbedContent

    screen.query_one("#tabs", TabbedContent).active = "tab-grippers"
    table = screen.query_one("#grippers", DataTable)
    await wait_until(pilot, lambda: table.row_count > 0 and table.region.width > 0, what="the grippers tab")
    return table


async def wait_for_dialog(pilot, app, cls_name: str, laid_out: str | None = None):
    """The screen of class `cls_name` on top and mounted, and, when given, every widget matching `laid_out` has
    its place on the terminal: the screen returned."""
    def shown() -> bool:
        s = app.screen
        if type(s).__name__ != cls_name or not s.is_mounted:
            return False
        return laid_out is None or bool(s.query(laid_out)) and all(w.region.width > 0 for w in s.query(laid_out))

    await wait_until(pilot, shown, what=f"the {cls_name}")
    return app.screen


def toasts(app) -> list[str]:
    """The notifications shown (the toasts are drawn on a layer the screen's lines do not include)."""
    return [str(n.message) for n in app._notifications]


def plain(static) -> str:
    """What a Static shows, as plain text."""
    import io

    from rich.console import Console

    content = static.content
    if isinstance(content, str):
        return content
    if hasattr(content, "plain"):
        return content.plain
    console = Console(width=120, file=io.StringIO(), record=True)
    console.print(content)
    return console.export_text()


def screen_lines(app) -> list[str]:
    """The text on the terminal, line by line, of the screen on top."""
    return [strip.text for strip in app.screen._compositor.render_strips()]


def line_at(app, widget) -> str:
    """The text on the terminal within a widget's first line."""
    r = widget.region
    return screen_lines(app)[r.y][r.x:r.right]


async def footer_shows_every_binding(app, pilot) -> None:
    """Every binding the footer offers shows its key and its whole description (none is cut at the edge). The
    footer recomposes after focus moves, so a loaded machine gets a few tries before the line counts."""
    from textual.widgets import Footer

    offered: dict = {}  # (action, description) -> its items "key description" (the footer shows one key of each)
    for active in app.active_bindings.values():
        if active.binding.show and active.binding.description:
            offered.setdefault((active.binding.action, active.binding.description), []).append(
                f"{app.get_key_display(active.binding)} {active.binding.description}")
    assert offered
    footer = app.screen.query_one(Footer)

    def every_one() -> bool:
        line = screen_lines(app)[footer.region.y]
        return all(any(item in line for item in items) for items in offered.values())

    try:  # the footer recomposes after a focus move: until it shows them all, or the assertion below says what is cut
        await wait_until(pilot, every_one, timeout=10, what="every binding in the footer")
    except AssertionError:
        pass
    text = screen_lines(app)[footer.region.y]
    for items in offered.values():
        assert any(item in text for item in items), f"none of {items} in footer {text!r}"


def labels_shown_whole(app, selector: str = ".form-label") -> None:
    """Each label's whole text is on the terminal (none cut at its width)."""
    labels = list(app.screen.query(selector))
    assert labels
    for label in labels:
        text = plain(label)
        assert line_at(app, label).rstrip() == text, f"label {text!r} shows as {line_at(app, label)!r}"


def row_fully_visible(table, row_key: str) -> bool:
    """The row is inside the table's visible area (below the header), with no scrolling needed."""
    index = table.get_row_index(row_key)
    region = table._get_row_region(index)
    top = region.y - table.scroll_offset.y
    return (top >= table.header_height and top + region.height <= table.scrollable_content_region.height
            and table.region.bottom <= table.screen.region.bottom)


def cell_text(table, row_key: str, col_key: str) -> str:
    value = table.get_cell(row_key, col_key)
    return value.plain if hasattr(value, "plain") else str(value)


class Gate(Method):
    """Answers only once its gate is opened: shows a slow method as pending. Its details carry a contact mask
    (the cells higher than the lowest one) to check the picture's generic mask layers."""

    name = "tui-gate"
    description = "test: waits for a gate, then C = 0.25"
    gate = None  # a FileGate (below): set by the test, seen by the method in its worker process

    def predict(self, grid, gripper, state, dp_bar=None):
        assert Gate.gate.wait(20)
        mask = ~np.isnan(grid.height_mm)
        return self.answer(0.25, gripper, dp_bar, {"mask_contact": mask, "mask_other": np.zeros((2, 2), bool)})


class FileGate:
    """An event the method's worker process sees (methods answer in worker processes, workbench.budget): a file
    that exists while it is set. Unlike multiprocessing's Event, setting it never waits for a waiter the budget
    killed. Its folder is named by the environment: a worker started clean imports this module anew, with the
    test process's environment."""

    ENV = "WORKBENCH_TEST_TUI_GATE"

    def __init__(self):
        import tempfile

        os.environ.setdefault(self.ENV, tempfile.mkdtemp(prefix="tui-gate-"))

    @property
    def path(self):
        from pathlib import Path

        return Path(os.environ[self.ENV]) / "open"

    def set(self):
        self.path.touch()

    def clear(self):
        self.path.unlink(missing_ok=True)

    def is_set(self) -> bool:
        return self.path.exists()

    def wait(self, timeout: float) -> bool:
        import time

        end = time.monotonic() + timeout
        while not self.path.exists():
            if time.monotonic() > end:
                return False
            time.sleep(0.01)
        return True


Gate.gate = FileGate()


class _GatePlugin:
    @hookimpl
    def workbench_register_methods(self, register):
        register(Gate)


@pytest.fixture
def gate_method():
    Gate.gate.clear()
    plugin = _GatePlugin()
    get_manager().register(plugin, name="test-tui-gate")
    yield Gate
    Gate.gate.set()
    get_manager().unregister(plugin)


@pytest.fixture
def no_training(monkeypatch):
    """Methods that need training find none (fast, no paper dataset built): they answer with their error."""
    from workbench import datasets, training
    from workbench.methods import TrainingSet

    monkeypatch.setattr(training, "training_set", lambda gripper, dataset=None: TrainingSet())
    # nor is the shipped dataset built on first use behind the screen's back (its CPU slowed the keys under test)
    monkeypatch.setattr(datasets, "ensure_training_data", lambda progress=None: None)


async def test_assess_every_method_gets_a_row_pending_then_filled(tmp_path, gate_method, no_training):
    import trimesh
    from textual.widgets import DataTable, SelectionList, Static

    trimesh.creation.box((100, 100, 10)).export(tmp_path / "square100.stl")
    app = WorkbenchApp(file=str(tmp_path / "square100.stl"))
    async with app.run_test(size=SIZE) as pilot:
        table = app.screen.query_one("#methods", DataTable)
        names = list(get_manager().methods())
        await wait_until(pilot, lambda: table.row_count == len(names), what="a row per method")
        assert [r.value for r in table.rows] == names
        # every method but the gated one answers; the gated one stays pending meanwhile
        await wait_until(pilot, lambda: all(cell_text(table, n, "c") != "pending" for n in names if n != Gate.name),
                         what="the other methods")
        assert cell_text(table, Gate.name, "c") == "pending"
        Gate.gate.set()
        await wait_until(pilot, lambda: cell_text(table, Gate.name, "c") != "pending", what="the gated method")
        assert cell_text(table, Gate.name, "c") == "0.250"
        # Eq. 1: F = C dp A_tmax = 0.25 * 0.42 bar * 0.1 N/mm² * pi 75² mm²
        assert cell_text(table, Gate.name, "force") == f"{0.25 * 0.42 * 0.1 * np.pi * 75**2:.1f}"
        assert cell_text(table, Gate.name, "grasp") == "yes"
        # a 100 mm square under a 150 mm gripper covers 101 × 101 cells of 1 mm (the edge cells are touched):
        # Eq. 2 leaves 1 - 101² / (pi 75²) of the disc open and none of the 95 mm porous area (its corners reach
        # 70 mm from the centre); the permeability filter lets it pass
        s_d = app.screen._predictions["permeability"].details["s_a_permeability"]  # shown on Enter
        assert s_d == pytest.approx(1 - 101**2 / (np.pi * 75**2), abs=0.002)
        assert cell_text(table, "permeability", "s_p") == "0.0%"
        assert cell_text(table, "permeability", "grasp") == "yes"
        for n in names:
            assert cell_text(table, n, "secs").endswith("s")
        # the gated method's contact mask becomes a layer; a mask of another shape is left out
        table.move_cursor(row=names.index(Gate.name))
        layers = app.screen.query_one("#layers", SelectionList)

        def keys():
            return [layers.get_option_at_index(i).value for i in range(layers.option_count)]

        await wait_until(pilot, lambda: "contact" in keys(), what="the contact layer")
        assert keys() == ["height", "permeable", "circles", "contact"]
        assert "contact cells" in str(app.screen.query_one("#legend", Static).render())
        # toggling a layer off redraws without it
        before = app.screen.query_one("#picture").rgb.copy()
        layers.focus()
        layers.highlighted = 3
        await pilot.press("space")
        await wait_until(pilot, lambda: "contact" not in layers.selected
                         and not np.array_equal(before, app.screen.query_one("#picture").rgb),
                         what="the picture redrawn without the contact layer")


async def test_small_square_is_too_open_and_a_plate_fully_covered(shapes_dir, no_training):
    """A 60 mm square covers 61 × 61 cells: 1 - 61² / (pi 47.5²) of the porous area stays open, far above the
    permeability limit, so it is not graspable."""
    from textual.widgets import DataTable

    app = WorkbenchApp(file=str(shapes_dir / "square60.stl"))
    async with app.run_test(size=SIZE) as pilot:
        table = app.screen.query_one("#methods", DataTable)
        await wait_until(pilot, lambda: table.row_count and cell_text(table, "permeability", "grasp") != "",
                         what="permeability")
        s_d = app.screen._predictions["permeability"].details["s_a_permeability"]  # shown on Enter
        s_p = float(cell_text(table, "permeability", "s_p").rstrip("%")) / 100
        assert s_d == pytest.approx(1 - 61**2 / (np.pi * 75**2), abs=0.002)
        assert s_p == pytest.approx(1 - 61**2 / (np.pi * 47.5**2), abs=0.002)
        assert cell_text(table, "permeability", "grasp") == "no"


async def test_a_file_opened_in_other_units_is_read_in_them(shapes_dir, no_training, tmp_path):
    """`workbench part.stl --units in`: a 4 × 4 in plate is 101.6 mm square and covers the 95 mm porous area; read
    as millimetres it would be a 4 mm speck."""
    import trimesh
    from textual.widgets import DataTable, Select

    path = tmp_path / "plate_in.stl"
    trimesh.creation.box((4.0, 4.0, 0.4)).export(path)
    app = WorkbenchApp(file=str(path), units="in")
    async with app.run_test(size=SIZE) as pilot:
        assert app.screen.query_one("#units", Select).value == "in"
        table = app.screen.query_one("#methods", DataTable)
        await wait_until(pilot, lambda: table.row_count and cell_text(table, "permeability", "grasp") != "",
                         what="permeability")
        assert cell_text(table, "permeability", "s_p") == "0.0%"
        await settle(pilot)
        assert not any("inches" in m for m in toasts(app))
    # read as millimetres, the loader's warning stays on screen for this part and names the control to fix it
    # (it was a 10 s toast naming the CLI's --units in, over the picture's legend)
    app = WorkbenchApp(file=str(path))
    async with app.run_test(size=SIZE) as pilot:
        box = app.screen.query_one("#warnings")
        await wait_until(pilot, lambda: "set the units box to in" in plain(box), what="the units warning")
        assert box.display and "--units" not in plain(box)
        assert not toasts(app)


async def test_assess_plate_is_fully_covered_and_reassessing_reuses_grids(shapes_dir, no_training):
    from textual.widgets import DataTable, Input

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        await type_path(pilot, shapes_dir / "plate.stl")
        table = screen.query_one("#methods", DataTable)
        await wait_until(pilot, lambda: table.row_count and cell_text(table, "permeability", "grasp") != "",
                         what="permeability")
        assert screen._predictions["permeability"].details["s_a_permeability"] == 0.0
        assert cell_text(table, "permeability", "grasp") == "yes"
        store = screen._store
        # a new Δp: the part and its grids are reused, not read again
        screen.query_one("#dp", Input).value = "0.2"
        before = screen._predictions  # the last run's rows, on screen until the new run's replace them
        await pilot.press("f5")
        await wait_until(pilot, lambda: screen._predictions is not before
                         and cell_text(table, "permeability", "grasp") != "", what="re-assess")
        assert screen._store is store
        assert screen._predictions["permeability"].dp_bar == 0.2


async def test_zoom_hides_the_table_and_keys_still_reach_the_screen(shapes_dir, no_training):
    """Zooming hid the focused table and the part path: typed keys went on into the hidden path."""
    from textual.widgets import DataTable, Input

    app = WorkbenchApp(file=str(shapes_dir / "plate.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        table = screen.query_one("#methods", DataTable)
        # every method answered: the end of an assessment hands the focus back to the part path
        await wait_until(pilot, lambda: table.row_count and not [n for n in screen._order if n not in screen._predictions],
                         what="every method")
        await wait_until(pilot, lambda: app.focused is not None and app.focused.id == "path", what="focus on path")
        path = screen.query_one("#path", Input).value
        table.focus()
        await pilot.press("z")
        await wait_until(pilot, lambda: screen.has_class("-zoom"), what="zoomed")
        assert not table.display
        assert app.focused is not None and app.focused.id == "layers" and app.focused.display
        await pilot.press("z")  # back
        assert not screen.has_class("-zoom") and app.focused is table
        await pilot.press("z", "3")  # from the zoomed picture straight to another screen
        await wait_until(pilot, lambda: app.current_mode == "compare", what="the compare screen")
        assert screen.query_one("#path", Input).value == path  # nothing typed into the hidden path


async def test_a_bad_file_gives_a_message_not_a_crash(tmp_path, no_training):
    from textual.widgets import Static

    bad = tmp_path / "broken.stl"
    bad.write_text("solid nothing\nendsolid\n")
    (tmp_path / "part.xyz123").write_text("1 2 3\n")
    for path, expected in [(bad, "broken.stl"), (tmp_path / "missing.stl", "does not exist"),
                           (tmp_path / "part.xyz123", "unsupported format")]:
        app = WorkbenchApp(file=str(path))
        async with app.run_test(size=SIZE) as pilot:
            detail = app.screen.query_one("#detail", Static)
            await wait_until(pilot, lambda: expected in str(detail.render()), what=f"message for {path.name}")
            assert app.is_running


async def test_dp_outside_the_gripper_range_is_refused(shapes_dir):
    from textual.widgets import DataTable, Input, Static

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        screen.query_one("#path", Input).value = str(shapes_dir / "plate.stl")
        screen.query_one("#dp", Input).value = "0.9"
        await pilot.press("f5")
        await wait_until(pilot, lambda: "Δp must be ≤ 0.42" in str(screen.query_one("#detail", Static).render()),
                         what="the Δp refusal")
        assert screen.query_one("#methods", DataTable).row_count == 0


async def test_screens_switch_help_opens_and_only_ctrl_q_quits():
    from workbench.tui.help import HelpScreen

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        app.screen.query_one("#methods").focus()
        for key, mode in [("2", "register"), ("3", "compare"), ("4", "calibrate"), ("5", "data"), ("1", "assess")]:
            await pilot.press(key)
            await wait_until(pilot, lambda: app.current_mode == mode, what=f"the {mode} screen")
            app.screen.set_focus(None)
        await pilot.press("question_mark")
        await wait_for_dialog(pilot, app, "HelpScreen", "#help-intro")
        assert isinstance(app.screen, HelpScreen)
        text = " ".join(plain(s) for s in app.screen.query(".help-table"))
        for description in ("Open file", "Save", "Export CSV", "Cancel", "Copy gripper", "Quit", "Delete attempt",
                            "Register results"):
            assert description in text
        assert "ctrl+q quits" in plain(app.screen.query_one("#help-intro"))
        await pilot.press("escape")
        assert not isinstance(app.screen, HelpScreen)
        # a plain `q` outside a text field is no hotkey (a path typed there must not quit); ctrl+q quits
        app.screen.query_one("#methods").focus()
        await pilot.press("q")
        await settle(pilot)
        assert app.is_running
        await pilot.press("ctrl+q")
        await wait_until(pilot, lambda: not app.is_running, what="ctrl+q quitting")
    assert app.return_code == 0
    assert not app.is_running


async def test_command_palette_switches_screen():
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        from textual.command import CommandPalette

        await pilot.press("ctrl+p")
        palette = await wait_for_dialog(pilot, app, "CommandPalette", "Input")
        assert isinstance(palette, CommandPalette)
        await pilot.press(*"Go to Calibrate")
        commands = palette.query_one("CommandList")
        await wait_until(pilot, lambda: commands.highlighted_option is not None
                         and "Calibrate" in str(commands.highlighted_option.prompt), what="Go to Calibrate offered")
        await pilot.press("enter")
        await wait_until(pilot, lambda: app.current_mode == "calibrate", what="calibrate screen")


async def test_copy_a_gripper_edit_it_and_make_it_active(fresh_home):
    from textual.widgets import DataTable, Input, Static, TabbedContent

    from workbench import gripper as gripper_mod

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "5")
        table = await show_grippers_tab(pilot, screen)
        table.focus()
        await pilot.press("c")
        form = await wait_for_dialog(pilot, app, "FormDialog", ".form-label")
        labels_shown_whole(app)  # "A_tmax / mm² (blank: auto)" was cut at 80 columns
        form.query_one("#f-name", Input).value = "soft-membrane"
        form.query_one("#f-diameter_mm", Input).value = "120"
        form.query_one("#f-porous_diameter_mm", Input).value = "130"  # invalid: larger than the gripper
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: "porous_diameter_mm cannot exceed diameter_mm" in str(
            form.query_one("#form-problem", Static).render()), what="the form's refusal")
        assert app.screen is form
        form.query_one("#f-porous_diameter_mm", Input).value = "80"
        await pilot.press("ctrl+s")
        path = fresh_home / "grippers" / "soft-membrane.toml"
        await wait_until(pilot, lambda: app.screen is screen and path.exists(), what="the gripper saved")
        data = tomllib.loads(path.read_text())
        assert data["diameter_mm"] == 120 and data["porous_diameter_mm"] == 80
        assert data["a_tmax_mm2"] == pytest.approx(np.pi * 60**2)  # recomputed from the new diameter
        assert gripper_mod.get("soft-membrane").dp_max_bar == 0.42
        # a 120 mm cushion is another gripper: default's calibrations are not its own
        assert not data.get("methods") and not data.get("intervals")
        # Enter on the new row makes it the active gripper, shown in the top bar and on the assess screen
        assert table.get_row_at(table.cursor_row)[1] == "soft-membrane"
        await pilot.press("enter")
        await wait_until(pilot, lambda: app.gripper_name == "soft-membrane", what="the gripper made active")
        await pilot.press("1")
        await wait_until(pilot, lambda: app.current_mode == "assess"
                         and app.screen.query_one("#gripper").value == "soft-membrane", what="assess with it")
        assert "soft-membrane" in str(app.screen.query_one("#topbar", Static).render())
    # the next session starts with the gripper made active last
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, lambda: app.screen.query("#gripper")
                         and app.screen.query_one("#gripper").value == "soft-membrane", what="the gripper shown")
        assert app.gripper_name == "soft-membrane"
    # ... unless it has gone since: then `default`, with a message
    path.unlink()
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, lambda: any("soft-membrane" in m for m in toasts(app)), what="the message")
        assert app.gripper_name == "default"


async def test_a_copy_differing_only_in_settings_keeps_the_calibrations(fresh_home):
    """A stricter threshold or a lower Δp limit does not change C_combined: the copy keeps default's tables."""
    from textual.widgets import Input

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        form = await open_copy_gripper_form(pilot, app)
        form.query_one("#f-name", Input).value = "strict"
        form.query_one("#f-threshold_c", Input).value = "0.25"
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: (fresh_home / "grippers" / "strict.toml").exists(), what="the copy saved")
    data = tomllib.loads((fresh_home / "grippers" / "strict.toml").read_text())
    assert data["threshold_c"] == 0.25 and "acs" in data["methods"] and "acs" in data["intervals"]


async def test_file_browser_is_rooted_at_the_working_directory(shapes_dir, tmp_path, monkeypatch, no_training):
    import shutil

    from textual.widgets import DataTable, Input

    from workbench.tui.dialogs import FileBrowser

    for name in ("plate.stl", "square60.stl"):
        shutil.copy(shapes_dir / name, tmp_path / name)
    (tmp_path / "notes.docx").write_text("not a part")
    monkeypatch.chdir(tmp_path)
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("ctrl+o")
        await wait_for_dialog(pilot, app, "FileBrowser", "#tree")
        assert isinstance(app.screen, FileBrowser)
        tree = app.screen.query_one("#tree")
        await wait_until(pilot, lambda: len(tree.root.children) >= 2, what="directory listing")
        labels = [str(n.label) for n in tree.root.children]
        assert labels == ["plate.stl", "square60.stl"]  # only readable formats
        await pilot.press("down", "enter")  # the first file
        await wait_until(pilot, lambda: not isinstance(app.screen, FileBrowser), what="the browser closed")
        assert app.screen.query_one("#path", Input).value == str(tmp_path / "plate.stl")
        table = app.screen.query_one("#methods", DataTable)
        await wait_until(pilot, lambda: table.row_count > 0, what="assessment started")


async def test_an_unknown_gripper_falls_back_to_default_with_a_message(monkeypatch):
    # the messages as notified (the toast itself goes after 8 s: a loaded machine starting the app took longer)
    notified = []
    real_notify = WorkbenchApp.notify

    def notify(self, message, *args, **kwargs):
        notified.append((str(message), kwargs.get("severity")))
        return real_notify(self, message, *args, **kwargs)

    monkeypatch.setattr(WorkbenchApp, "notify", notify)
    app = WorkbenchApp(gripper_name="no-such-gripper")
    async with app.run_test(size=SIZE) as pilot:
        await wait_until(pilot, lambda: any("no-such-gripper" in m for m, _ in notified), what="the message")
        assert app.gripper_name == "default"
        assert [s for m, s in notified if "no-such-gripper" in m] == ["error"]
        await wait_until(pilot, lambda: app.screen.query("#gripper"), what="the assess screen")
        assert app.screen.query_one("#gripper").value == "default"


async def test_the_gate_checkbox_decides_whether_the_permeability_check_gates_methods(shapes_dir, gate_method,
                                                                                      no_training):
    """A 60 mm square leaves ~48 % of the porous area open: gated, every method says C = 0 (paper 4.6); with the
    gate off the method's own answer shows."""
    from textual.widgets import Checkbox, DataTable

    Gate.gate.set()
    app = WorkbenchApp(file=str(shapes_dir / "square60.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        table = screen.query_one("#methods", DataTable)
        await wait_until(pilot, lambda: Gate.name in screen._predictions, what="gated answer")
        assert cell_text(table, Gate.name, "c") == "0.000"
        assert screen._predictions[Gate.name].details["gate"]["passed"] is False
        screen.query_one("#gate", Checkbox).value = False
        await wait_until(pilot, lambda: Gate.name in screen._predictions
                         and screen._predictions[Gate.name].c_combined == 0.25, what="ungated answer")
        assert cell_text(table, Gate.name, "c") == "0.250"


# ----------------------------------------------------------------------------- focus, quitting, layout at 80 × 24


@pytest.mark.parametrize("content", [b"", b"this is a text file, not a mesh\n"])
async def test_after_a_load_error_the_part_path_has_the_focus_again(tmp_path, no_training, content):
    """A failed load left the focus on the results table: the letters of a retyped path ran as hotkeys (and `q`,
    as in /home/quality, quit)."""
    from textual.widgets import Input, Static

    bad = tmp_path / "x.stl"
    bad.write_bytes(content)
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        path = app.screen.query_one("#path", Input)
        await type_path(pilot, bad)
        detail = app.screen.query_one("#detail", Static)
        await wait_until(pilot, lambda: "x.stl" in plain(detail) and "loading" not in plain(detail),
                         what="the load error")
        await wait_until(pilot, lambda: app.focused is path, timeout=5, what="focus back on the path")
        path.value = ""
        retyped = "/home/quality/parts/box.stl"
        await pilot.press(*retyped)
        await wait_until(pilot, lambda: path.value == retyped or not app.is_running, what="the path typed")
        assert app.is_running and app.current_mode == "assess"
        assert path.value == retyped


async def test_after_an_assessment_the_part_path_has_the_focus_and_escape_leaves_it(shapes_dir, no_training):
    from textual.widgets import DataTable, Input

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        path = screen.query_one("#path", Input)
        await type_path(pilot, shapes_dir / "plate.stl")
        table = screen.query_one("#methods", DataTable)
        await wait_until(pilot, lambda: screen._order and len(screen._predictions) == len(screen._order),
                         what="every method")
        await wait_until(pilot, lambda: app.focused is path, timeout=5, what="focus back on the path")
        # Escape leaves the text field for the results table, where 1-5 switch screens again
        await pilot.press("escape")
        assert app.focused is table
        await pilot.press("2")
        await wait_until(pilot, lambda: app.current_mode == "register", what="the register screen")


async def test_the_focus_stays_where_the_operator_moved_it_during_a_run(shapes_dir, gate_method, no_training):
    from textual.widgets import DataTable

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        await type_path(pilot, shapes_dir / "plate.stl")
        table = screen.query_one("#methods", DataTable)
        await wait_until(pilot, lambda: table.row_count == len(get_manager().methods()), what="the rows")
        # the gated method still runs past PARK_AFTER_S: the focus waits on the results
        await wait_until(pilot, lambda: app.focused is table, what="the focus on the results during a long run")
        await pilot.press("down")  # browsing the rows while the gated method still runs
        Gate.gate.set()
        await wait_until(pilot, lambda: len(screen._predictions) == len(screen._order), what="every method")
        await settle(pilot)  # the run's end has handed the focus on, if it does
        assert app.focused is table and table.cursor_row == 1


async def test_a_run_that_answers_quickly_leaves_the_focus_in_the_field(shapes_dir, no_training, monkeypatch):
    """Parking the focus on the results and back rebuilt the footer twice per run, most of a re-assessment's own
    work on the screen: a run that answers before PARK_AFTER_S never moves it."""
    from textual.widgets import Input

    from workbench.tui.assess import AssessScreen

    monkeypatch.setattr(AssessScreen, "PARK_AFTER_S", 30.0)  # "quickly", whatever the machine's load
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        path = screen.query_one("#path", Input)
        seen = []
        screen.watch(screen, "focused", lambda widget: seen.append(widget), init=False)
        await type_path(pilot, shapes_dir / "plate.stl")
        await wait_until(pilot, lambda: screen._order and len(screen._predictions) == len(screen._order),
                         what="every method")
        await settle(pilot)
        assert app.focused is path and all(w is path for w in seen), seen


@pytest.mark.parametrize("size", [SIZE, (120, 40)])
async def test_every_method_row_is_visible_without_scrolling(shapes_dir, no_training, size):
    from textual.widgets import DataTable

    app = WorkbenchApp(file=str(shapes_dir / "plate.stl"))
    async with app.run_test(size=size) as pilot:
        table = app.screen.query_one("#methods", DataTable)
        names = list(get_manager().methods())
        await wait_until(pilot, lambda: table.row_count == len(names), what="a row per method")
        await settle(pilot)  # laid out
        hidden = [n for n in names if not row_fully_visible(table, n)]
        assert not hidden, f"rows needing a scroll at {size}: {hidden}"
        assert app.screen.query_one("#picture").region.height >= 4  # the picture keeps some room


async def test_the_footer_shows_every_binding_whole(shapes_dir, no_training):
    from textual.widgets import DataTable

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        for mode, focus in [("assess", "#methods"), ("register", "#attempts"), ("compare", "#objects"),
                            ("calibrate", None), ("data", None)]:
            app.switch_mode(mode)
            await wait_until(pilot, lambda: app.current_mode == mode and app.screen.is_mounted, what=mode)
            if focus:
                app.screen.query_one(focus, DataTable).focus()  # outside a text field every binding is offered
            await settle(pilot)
            await footer_shows_every_binding(app, pilot)
            assert any(b.binding.action == "quit" and b.binding.show for b in app.active_bindings.values())
