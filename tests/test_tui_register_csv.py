"""One CSV dialect for the CLI and the TUI (workbench/results.py): a file `workbench results export` writes loads on
the Register screen and saves the same attempts (timestamps and operators kept, loading twice adds nothing), and
the file the Register screen exports registers with `workbench results add --csv`. The screen's store and file work
runs in workers; these tests wait for its outcome, never for a fixed time."""

from __future__ import annotations

import math

from click.testing import CliRunner

from test_tui import SIZE, wait_for_dialog, wait_until
from workbench.store import Store
from workbench.tui.app import WorkbenchApp

A_TMAX_MM2 = math.pi * 75**2  # default gripper, 150 mm
LAB = ("lab", "square60")


def force_n(c, dp_bar):
    return c * dp_bar * 0.1 * A_TMAX_MM2  # Eq. 1 with 1 bar = 0.1 N/mm²


def cli(*args):
    """The real `workbench` in this process; its stdout (a failure shows its stderr)."""
    from workbench.cli import main

    with CliRunner().isolation() as (out, err, _):
        try:
            main(list(args))
        except SystemExit as exc:
            assert not exc.code, err.getvalue().decode()
        return out.getvalue().decode()


def add_lab_object(shapes_dir):
    with Store() as s:
        s.add_dataset("lab")
        s.add_object("lab", "square60", shapes_dir / "square60.stl", category="box", split="validation")


def stored(dataset="lab", name="square60", gripper="default"):
    with Store() as s:
        return [(r.dp_bar, r.force_n, r.dp_reached_bar, r.timestamp, r.operator)
                for r in s.attempts(name, gripper, dataset=dataset)]


async def open_register_on(pilot, app, obj=LAB):
    """The Register screen showing `obj` once its history was read."""
    from textual.widgets import Select

    app.switch_mode("register")
    await wait_until(pilot, lambda: app.screen.MODE == "register" and app.screen.query("#object"),
                     what="the Register screen")
    screen = app.screen
    select = screen.query_one("#object", Select)
    await wait_until(pilot, lambda: offered(select, obj), what="the objects read")
    await wait_until(pilot, lambda: screen.shown[0] == obj and not screen.workers, what="the history read")
    return screen


def offered(select, value) -> bool:
    """Choose `value` in a Select once it is offered."""
    from textual.widgets.select import InvalidSelectValueError

    try:
        select.value = value
    except InvalidSelectValueError:
        return False
    return True


async def answer_path(pilot, app, path) -> None:
    from textual.widgets import Input

    from workbench.tui.dialogs import PathDialog

    await wait_until(pilot, lambda: isinstance(app.screen, PathDialog), what="the path dialog")
    await wait_for_dialog(pilot, app, "PathDialog", "#path-input")  # composed, not only pushed
    app.screen.query_one("#path-input", Input).value = str(path)
    await pilot.press("enter")


def capture_notes(app) -> list[str]:
    notes: list[str] = []
    notify = app.notify

    def keep(message, *args, **kwargs):
        notes.append(str(message))
        return notify(message, *args, **kwargs)

    app.notify = keep
    return notes


async def test_a_cli_export_loads_in_the_tui_and_saves_the_same_attempts(fresh_home, shapes_dir, tmp_path):
    add_lab_object(shapes_dir)
    f1, f2 = force_n(0.2, 0.3), force_n(0.25, 0.4)
    cli("results", "add", "square60", "-d", "lab", "--dp", "0.3", "--force", repr(f1), "--reached", "0.28",
        "--dp", "0.4", "--force", repr(f2), "--reached", "0.4", "--operator", "ann, the \"lab\" one")
    exported = tmp_path / "cli.csv"
    cli("results", "export", "--object", "square60", "-d", "lab", "--out", str(exported))
    before = stored()
    assert len(before) == 2 and before[0][4] == 'ann, the "lab" one'
    cli("results", "delete", "square60", "-d", "lab", "--gripper", "default", "--yes")
    assert stored() == []

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        notes = capture_notes(app)
        screen = await open_register_on(pilot, app)
        await pilot.press("ctrl+l")
        await answer_path(pilot, app, exported)
        await wait_until(pilot, lambda: len(screen.draft.new) == 2, what="the file loaded")
        assert [(a.dp_bar, a.force_n, a.dp_reached_bar) for a in screen.draft.new] == [
            (0.3, f1, 0.28), (0.4, f2, 0.4)]
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: len(screen.draft.saved) == 2 and not screen.draft.new, what="saved")
        assert stored() == before  # the same attempts: values, reached Δp, timestamps, operators
        # the same file again: every row is saved already, nothing is added
        await pilot.press("ctrl+l")
        await answer_path(pilot, app, exported)
        await wait_until(pilot, lambda: any("already saved" in n for n in notes), what="the second load")
        assert screen.draft.new == [] and "0 attempts loaded" in notes[-1] and "2 already saved" in notes[-1]


async def test_the_tui_export_registers_with_the_cli(fresh_home, shapes_dir, tmp_path, monkeypatch):
    add_lab_object(shapes_dir)
    with Store() as s:
        s.add_attempts("square60", "default", [(0.3, force_n(0.2, 0.3)), (0.42, force_n(0.21, 0.42), 0.4)],
                       "bob", dataset="lab")
    before = stored()
    out = tmp_path / "tui.csv"
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        await open_register_on(pilot, app)
        await pilot.press("ctrl+e")
        await answer_path(pilot, app, out)
        await wait_until(pilot, lambda: out.exists() and not app.screen.workers, what="the export written")
    # the very file `workbench results export` writes for the same object and gripper
    assert out.read_text(encoding="utf-8") == cli("results", "export", "--object", "square60", "-d", "lab",
                                                  "--gripper", "default")
    # into another workspace with the CLI: the same attempts
    other = tmp_path / "other-home"
    other.mkdir()
    monkeypatch.setenv("WORKBENCH_HOME", str(other))
    add_lab_object(shapes_dir)
    cli("results", "add", "square60", "-d", "lab", "--csv", str(out))
    assert stored() == before


async def test_a_file_in_another_layout_or_for_another_object_loads_nothing(fresh_home, shapes_dir, tmp_path):
    add_lab_object(shapes_dir)
    headerless = tmp_path / "headerless.csv"
    headerless.write_text("0.4,120.5\n0.2,60\n")
    other = tmp_path / "other.csv"
    other.write_text("object,dp_bar,force_n\nsquare60,0.3,100\nplate,0.3,100\n")
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        notes = capture_notes(app)
        screen = await open_register_on(pilot, app)
        for path, expected in ((headerless, "unknown column"), (other, "line 3: object 'plate' is not 'square60'")):
            await pilot.press("ctrl+l")
            await answer_path(pilot, app, path)
            await wait_until(pilot, lambda: any(expected in n for n in notes), what=f"{path.name} refused")
            assert screen.draft.rows == []


async def test_a_store_refusing_the_save_is_shown_and_the_attempts_stay_to_save(fresh_home, shapes_dir, monkeypatch):
    """The save worker's error comes back to the screen: the message shown, nothing written, the attempt still
    unsaved (and saved by the next ctrl+s once the store takes it)."""
    from workbench.tui.register import RegisterScreen

    add_lab_object(shapes_dir)
    real_write = RegisterScreen._write
    monkeypatch.setattr(RegisterScreen, "_write", staticmethod(_refuse))
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        notes = capture_notes(app)
        screen = await open_register_on(pilot, app)
        screen.draft.add("0.3", str(force_n(0.2, 0.3)))
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: any("not saved: disk full" in n for n in notes), what="the refusal")
        assert [a.dp_bar for a in screen.draft.unsaved] == [0.3] and not screen.draft.saving
        assert stored() == []
        monkeypatch.setattr(RegisterScreen, "_write", staticmethod(real_write))
        await pilot.press("ctrl+s")
        await wait_until(pilot, lambda: screen.draft.saved and not screen.draft.new, what="saved")
    assert [r[0] for r in stored()] == [0.3]


def _refuse(obj, grip, rows, operator):
    from workbench.errors import WorkbenchError

    raise WorkbenchError("disk full")


def test_cli_reads_what_results_py_writes(tmp_path):
    """Both sides read and write through workbench/results.py: a field holding a comma, quote or newline and a
    name starting with '#' survive a write and a read."""
    from workbench.results import CSV_COLUMNS, read_results_csv, write_csv

    rows = [{"object": "#3, \"odd\"\nname", "dataset": "lab", "gripper": "default", "dp_bar": "0.3",
             "force_n": "100.5", "operator": "a,b", "timestamp": "2026-12-01T10:00:00+00:00"}]
    path = tmp_path / "x.csv"
    write_csv(path, CSV_COLUMNS, rows)
    back = read_results_csv(path)
    assert [{k: r[k] for k in rows[0]} for r in back] == rows
