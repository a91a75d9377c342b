"""Register results: pull-off attempts (Δp, F) of an object with a gripper. New attempts are typed in (or loaded
from a results CSV, the layout `workbench results add --csv` reads) next to the saved history; the C_combined fit
over both updates with every change (Eq. 1 through the origin, with R²), with a plot of F over Δp and the fitted
line. Save writes the new attempts in one transaction; deleting a saved attempt asks first; ctrl+e exports the
saved attempts as `workbench results export` does.

The attempts are a plain model (models/draft.py); every read and write of the store or a file runs in a thread
worker that posts its answer back, so the screen stays responsive and a problem is shown where it happened."""

from __future__ import annotations

import getpass
import itertools
from pathlib import Path

from rich.cells import cell_len
from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, DataTable, Input, Label, Select, Static

from .common import WorkbenchScreen, error_text, fmt, thread_worker
from .models.draft import Attempt, DraftAttempts
from .widgets.gripper_select import GripperSelect

__all__ = ["Attempt", "RegisterScreen"]

Shown = tuple[tuple[str, str] | None, str | None]  # ((dataset, object), gripper), each None when none is chosen


class ObjectsRead(Message):
    def __init__(self, options: list, problem: str | None, select: tuple[str, str] | None):
        super().__init__()
        self.options, self.problem, self.select = options, problem, select


class HistoryRead(Message):
    """The saved attempts of `shown`, read after a selection, a save or a delete; `saved_n` attempts were just
    saved (their draft rows are dropped), `problem` says why the store could not be read or written."""

    def __init__(self, shown: Shown, saved: list[Attempt] | None, problem: str | None = None, note: str = "",
                 saved_n: int = 0, read: int = 0):
        super().__init__()
        self.shown, self.saved, self.problem, self.note, self.saved_n = shown, saved, problem, note, saved_n
        self.read = read  # the number of the read, in the order reads started


class SaveFailed(Message):
    def __init__(self, problem: str):
        super().__init__()
        self.problem = problem


class ObjectAdded(Message):
    def __init__(self, dataset: str, name: str, problem: str | None = None):
        super().__init__()
        self.dataset, self.name, self.problem = dataset, name, problem


class CsvRead(Message):
    def __init__(self, path: str, rows: list[dict] | None = None, problem: str | None = None):
        super().__init__()
        self.path, self.rows, self.problem = path, rows, problem


class CsvWritten(Message):
    def __init__(self, path: str, n: int = 0, problem: str | None = None):
        super().__init__()
        self.path, self.n, self.problem = path, n, problem


class RegisterScreen(WorkbenchScreen):
    MODE = "register"
    CSS_PATH = "register.tcss"
    BINDINGS = [
        Binding("ctrl+s", "save", "Save", id="register.save"),
        Binding("ctrl+l", "load_csv", "CSV", tooltip="Load attempts from a CSV", id="register.csv"),
        # short footer descriptions (80 columns hold them all); help shows the tooltip
        Binding("ctrl+n", "add_part", "Add part", tooltip="Add the assessed part as an object",
                id="register.add-part"),
        Binding("delete,x", "delete", "Delete", tooltip="Delete attempt", id="register.delete"),
        Binding("e", "edit", "Edit", tooltip="Edit attempt", id="register.edit"),
        # as on the Compare screen; a priority binding, so it exports from a field too (End still moves there)
        Binding("ctrl+e", "export_csv", "Export", tooltip="Export the saved attempts as CSV", show=False,
                priority=True, id="register.export"),
        Binding("escape", "leave_field", "Leave field", show=False, id="register.leave-field"),
    ]

    # at least this many columns show the "by" (operator) column of the attempts table
    WIDE = 100

    def __init__(self):
        super().__init__()
        self.draft = DraftAttempts()
        self._fit = None
        # the (object, gripper) the table shows, which the unsaved attempts were typed for; the Selects may
        # differ while the operator is asked what becomes of unsaved attempts (see `_follow_selection`)
        self._shown: Shown = (None, None)
        self._asking = False  # the UnsavedDialog of a selection change is open
        self._switch_after_save = False  # a failed save puts the Selects back on what is shown
        self.objects: list | None = None  # the object choices, once read: ("dataset/object", (dataset, object))
        self._reads = itertools.count(1)  # numbers the history reads (see `_post_history`)
        self._shown_read = 0  # the number of the read shown

    @property
    def shown(self) -> Shown:
        """((dataset, object), gripper) the table shows, each None when none is chosen."""
        return self._shown

    @property
    def attempts(self) -> list[Attempt]:
        """The rows of the table: saved attempts first, then the new ones."""
        return self.draft.rows

    @attempts.setter
    def attempts(self, rows: list[Attempt]) -> None:
        self.draft.rows = list(rows)

    def compose_body(self) -> ComposeResult:
        with Horizontal(classes="row"):
            yield Label("Object ", classes="label")
            yield Select([], id="object", compact=True, prompt="choose (ctrl+n adds the part)")
            yield Label(" Gripper ", classes="label")
            yield GripperSelect(self.app.gripper_name)
        with Horizontal(classes="row"):
            yield Label("Δp ", classes="label")
            yield Input(id="dp", compact=True, classes="number")
            yield Label(" bar  F ", classes="label")
            yield Input(id="force", compact=True, classes="number")
            yield Label(" N ", classes="label")
            yield Button("Add", id="add", compact=True)
            yield Label(" operator ", classes="label")
            yield Input(_user(), id="operator", compact=True)
        with Horizontal(id="body"):
            with Vertical(id="left"):
                yield DataTable(id="attempts", cursor_type="row", zebra_stripes=True)
            yield Vertical(id="plot-box")
        with Horizontal(classes="row"):
            yield Static("", id="fit", classes="status")
            yield Button("Save", id="save", variant="primary", compact=True)

    def on_mount(self) -> None:
        from textual_plotext import PlotextPlot

        self.query_one("#plot-box", Vertical).mount(PlotextPlot(id="plot"))
        self._fill_objects()
        self.query_one("#dp", Input).focus()

    def active_gripper_changed(self) -> None:
        self.reload_grippers()
        self._fill_objects()

    def on_resize(self) -> None:
        if self._wide() != self.has_class("-wide"):
            self._refresh()

    def _wide(self) -> bool:
        return self.size.width >= self.WIDE

    def action_leave_field(self) -> None:
        """Escape in a text field: to the attempts table, where 1-5 switch screens again."""
        if isinstance(self.focused, Input):
            self.query_one("#attempts", DataTable).focus()

    def _operator(self) -> str:
        return self.query_one("#operator", Input).value.strip() or _user()

    # ------------------------------------------------------------------ quitting
    def unsaved_work(self) -> tuple[str, bool] | None:
        """What quitting would lose, and whether `save_unsaved_work` can save it (an object and a gripper are
        chosen); None when nothing is unsaved."""
        n = len(self.draft.unsaved)
        if not n:
            return None
        obj, grip = self._shown
        where = f" of {obj[0]}/{obj[1]} with {grip}" if obj and grip else " (no object chosen: cannot be saved)"
        return f"{n} unsaved attempt{'s' if n > 1 else ''}{where}.", bool(obj and grip)

    async def save_unsaved_work(self) -> str | None:
        """Save the new attempts now (one transaction, in the save worker); None once saved, else the problem."""
        problem = self._save_problem()
        if problem:
            return None if problem == "no new attempts to save" else problem
        return await self._start_save().wait()

    def _save_problem(self) -> str | None:
        if self.draft.saving:
            return "a save is still being written: try again in a moment"
        obj, grip = self._shown
        if self.draft.unsaved and not (obj and grip):
            return "choose an object and a gripper first"
        if not self.draft.unsaved:
            return "no new attempts to save"
        return None

    # ------------------------------------------------------------------ objects and history
    def _fill_objects(self, select_name: tuple[str, str] | None = None) -> None:
        # after the next refresh: on the screen's first mount and resume its Selects are not composed yet
        self.call_after_refresh(self._read_objects, select_name)

    @thread_worker("register-read", ask_before_quit=False)
    def _read_objects(self, select_name: tuple[str, str] | None) -> None:
        from .data_access import object_choices

        try:
            options, problem = object_choices(), None
        except Exception as exc:  # noqa: BLE001 - an unreadable store is a message
            options, problem = [], f"results store: {error_text(exc)}"
        self.post_message(ObjectsRead(options, problem, select_name))

    def on_objects_read(self, message: ObjectsRead) -> None:
        if message.problem:
            self.notify(message.problem, severity="error")
        select = self.query_one("#object", Select)
        current = message.select or (select.value if isinstance(select.value, tuple) else None)
        select.set_options(message.options)
        self.objects = message.options
        if current in [v for _, v in message.options]:
            select.value = current
        self._follow_selection(reload=True)

    def _chosen(self) -> Shown:
        """((dataset, object), gripper) the Selects show, each None when nothing is."""
        obj = self.query_one("#object", Select).value
        return (obj if isinstance(obj, tuple) else None, self.query_one("#gripper", GripperSelect).gripper)

    @on(Select.Changed, "#object")
    @on(Select.Changed, "#gripper")
    def _selection_changed(self) -> None:
        self._follow_selection()

    def _follow_selection(self, reload: bool = False) -> None:
        """Show the attempts of the object and gripper the Selects show. Unsaved attempts never move to another
        object or gripper: the operator is asked first (save them where they were typed, discard them, or
        stay). The Selects' values are read now, not taken from the event: filling a Select posts changes
        through a blank value, and putting a value back posts one too, which then asks nothing."""
        chosen = self._chosen()
        if chosen == self._shown:
            if reload:
                self._load_history()
            return
        if self.draft.saving:  # the attempts shown are being written for the object shown: switch after that
            return  # (the save's end follows the Selects)
        new = self.draft.unsaved
        old_obj, old_grip = self._shown
        if not new or (old_obj is None and old_grip == chosen[1]):
            # nothing unsaved; or attempts typed before any object was chosen: they are for the one chosen now
            self._load_history()
            return
        if self._asking:
            return  # the open question is answered for whatever the Selects show then
        self._asking = True
        self.app.push_screen(self._unsaved_dialog(len(new), chosen), self._switch_answered)

    def _unsaved_dialog(self, n: int, chosen: Shown):
        from .dialogs import UnsavedDialog

        def where(obj, grip) -> str:
            return f"{'/'.join(obj) if obj else 'no object'} with {grip or 'no gripper'}"

        old_obj, old_grip = self._shown
        can_save = bool(old_obj and old_grip)
        text = (f"{n} unsaved attempt{'s' if n > 1 else ''} of {where(old_obj, old_grip)}"
                + ("" if can_save else " (no object chosen: cannot be saved)") + ".\n"
                + ("Save them there, or discard them," if can_save else "Discard them")
                + f" before showing {where(*chosen)}?")
        return UnsavedDialog("Switch with unsaved attempts?", text, can_save)

    def _switch_answered(self, choice: str | None) -> None:
        self._asking = False
        if choice == "save":
            problem = self._save_problem()  # for the object and gripper they were typed for
            if problem:
                self.notify(f"not saved, not switched: {problem}", severity="error", timeout=10)
                self._restore_selection()
                return
            self._switch_after_save = True
            self._start_save()  # once saved, the history read shows what the Selects show now
        elif choice == "discard":
            n = self.draft.discard_unsaved()
            self.notify(f"{n} unsaved attempt{'s' if n > 1 else ''} discarded", timeout=4)
            self._follow_selection(reload=True)
        else:
            self._restore_selection()

    def _restore_selection(self) -> None:
        """Put the Selects back on the object and gripper shown (their change events then match and ask
        nothing)."""
        from textual.widgets.select import InvalidSelectValueError

        obj, grip = self._shown
        for select, value in ((self.query_one("#object", Select), obj), (self.query_one("#gripper", Select), grip)):
            try:
                if value is None:
                    select.clear()  # raises InvalidSelectValueError where a blank is not allowed
                elif select.value != value:
                    select.value = value
            except InvalidSelectValueError:  # gone from the choices meanwhile
                self.notify(f"{value} is no longer offered", severity="warning")

    def _load_history(self) -> None:
        """Show the object and gripper the Selects show: their saved attempts are read in a worker, kept ahead of
        the unsaved ones (which are then theirs: callers ask the operator first when those were typed for
        another)."""
        from ..errors import WorkbenchError
        from ..gripper import get

        chosen = self._chosen()
        if chosen != self._shown:
            self.draft.show_saved([])  # another object's history is not shown while this one's is read
        self._shown = obj, grip = chosen
        try:
            self.draft.gripper = get(grip) if grip else None
        except WorkbenchError:
            self.draft.gripper = None  # the fit line says why
        self._refresh()
        if obj and grip:
            self._read_history(chosen)

    @thread_worker("register-read", ask_before_quit=False)
    def _read_history(self, shown: Shown) -> None:
        self._post_history(shown)

    def _post_history(self, shown: Shown, note: str = "", saved_n: int = 0) -> None:
        """Read the saved attempts of `shown` (in a worker) and post them. Reads are numbered as they start, so
        a read that started earlier and arrives later never replaces a newer one."""
        from .data_access import saved_attempts

        read = next(self._reads)
        (dataset, name), grip = shown
        try:
            saved, problem = saved_attempts(dataset, name, grip), None
        except Exception as exc:  # noqa: BLE001 - an unreadable store is a message
            saved, problem = None, f"results store: {error_text(exc)}"
        self.post_message(HistoryRead(shown, saved, problem, note, saved_n, read))

    def on_history_read(self, message: HistoryRead) -> None:
        if message.saved_n:
            self.draft.save_done()
            self._switch_after_save = False
        if message.note:
            self.notify(message.note)
        if message.problem:
            self.notify(message.problem, severity="error", timeout=10)
        if message.saved is not None and message.shown == self._shown and message.read > self._shown_read:
            self.draft.show_saved(message.saved)
            self._shown_read = message.read
        self._refresh()
        if message.saved_n:
            self._follow_selection()  # a save before a switch: now show what the Selects show
            from .refit_dialog import offer_refit  # "N new results since the last fit — refit?"

            offer_refit(self.app, message.shown[1])

    # ------------------------------------------------------------------ editing
    @on(Button.Pressed, "#add")
    def _add_pressed(self) -> None:
        self._add_from_inputs()

    @on(Input.Submitted, "#dp")
    def _dp_submitted(self) -> None:
        self.query_one("#force", Input).focus()

    @on(Input.Submitted, "#force")
    def _force_submitted(self) -> None:
        if self._add_from_inputs():
            self.query_one("#dp", Input).focus()

    def _add_from_inputs(self) -> bool:
        from ..errors import WorkbenchError

        dp_in, f_in = self.query_one("#dp", Input), self.query_one("#force", Input)
        try:
            self.draft.add(dp_in.value, f_in.value)
        except WorkbenchError as exc:
            self.notify(str(exc), severity="error")
            return False
        f_in.value = ""
        self._refresh()
        return True

    def _cursor_attempt(self) -> int | None:
        table = self.query_one("#attempts", DataTable)
        if not table.row_count or not 0 <= table.cursor_row < len(self.draft):
            return None
        return table.cursor_row

    def action_edit(self) -> None:
        from ..errors import WorkbenchError
        from .dialogs import FormDialog

        i = self._cursor_attempt()
        if i is None:
            return
        a = self.draft.rows[i]
        if a.saved:
            self.notify("saved attempts are not edited: delete it and add the corrected one", severity="warning")
            return

        def check(values: dict) -> str | None:
            try:
                self.draft.check(values["dp"], values["force"])
            except WorkbenchError as exc:
                return str(exc)
            return None

        def done(values: dict | None) -> None:
            if values:
                self.draft.edit(i, values["dp"], values["force"])
                self._refresh()

        self.app.push_screen(FormDialog("Edit attempt", [("dp", "Δp / bar", f"{a.dp_bar:g}"),
                                                         ("force", "force / N", f"{a.force_n:g}")], check), done)

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        self.action_edit()

    def action_delete(self) -> None:
        from .dialogs import ConfirmDialog

        i = self._cursor_attempt()
        if i is None:
            return
        a = self.draft.rows[i]
        if not a.saved:
            self.draft.remove(i)
            self._refresh()
            return

        def answer(yes: bool | None) -> None:
            if yes:
                self._delete_saved(a.saved_id, self._shown)

        self.app.push_screen(ConfirmDialog(f"Delete the saved attempt Δp = {a.dp_bar:g} bar, F = {a.force_n:g} N "
                                           f"({a.timestamp or 'no time'}) from the database?", "Delete", "Keep"),
                             answer)

    @thread_worker("register-write")
    def _delete_saved(self, attempt_id: int, shown: Shown) -> None:
        from .data_access import opened

        try:
            with opened() as s:
                s.delete_attempt(attempt_id)  # the store refits C_combined from the rest
        except Exception as exc:  # noqa: BLE001 - nothing was deleted; shown on the screen
            self.post_message(HistoryRead(shown, None, error_text(exc)))
            return
        self._post_history(shown, note="attempt deleted")

    # ------------------------------------------------------------------ CSV and new objects
    def action_load_csv(self) -> None:
        from .dialogs import PathDialog

        def chosen(path: str | None) -> None:
            if path:
                self._read_csv(path)

        self.app.push_screen(PathDialog("Load attempts from a results CSV (columns dp_bar, force_n; as "
                                        "`workbench results export` writes)", "", "attempts.csv"), chosen)

    @thread_worker("register-read", ask_before_quit=False)
    def _read_csv(self, path: str) -> None:
        from ..results import read_results_csv

        try:
            rows = read_results_csv(Path(path).expanduser())
        except Exception as exc:  # noqa: BLE001 - names the file and line
            self.post_message(CsvRead(path, problem=error_text(exc)))
            return
        self.post_message(CsvRead(path, rows))

    def on_csv_read(self, message: CsvRead) -> None:
        from ..errors import WorkbenchError

        if message.problem:
            self.notify(message.problem, severity="error", timeout=8)
            return
        obj, grip = self._shown
        try:
            added, skipped, direct = self.draft.load_rows(message.rows, obj[1] if obj else None,
                                                          obj[0] if obj else None, grip, where=message.path)
        except WorkbenchError as exc:
            self.notify(f"nothing loaded: {exc}", severity="error", timeout=10)
            return
        notes = [f"{added} attempt{'s' if added != 1 else ''} loaded from {message.path} (not saved yet)"]
        if skipped:
            notes.append(f"{skipped} already saved, skipped")
        if direct:
            notes.append(f"{direct} direct C_combined row{'s' if direct > 1 else ''} left out (`workbench results "
                         "add OBJECT --c` registers one)")
        self.notify("; ".join(notes), timeout=8)
        self._refresh()

    def action_export_csv(self) -> None:
        from .dialogs import PathDialog

        obj, grip = self._shown
        if not obj or not grip:
            self.notify("choose an object and a gripper first", severity="error")
            return

        def chosen(path: str | None) -> None:
            if path:
                self._write_csv(path, self._shown)

        self.app.push_screen(PathDialog(f"Export the saved attempts of {obj[1]} with {grip} as CSV",
                                        f"{obj[1]}-{grip}.csv"), chosen)

    @thread_worker("register-write")
    def _write_csv(self, path: str, shown: Shown) -> None:
        from ..datasets import write_results_csv
        from .data_access import opened

        (dataset, name), grip = shown
        try:
            with opened() as s:  # the very file `workbench results export --object --gripper --dataset` writes
                n = write_results_csv(Path(path).expanduser(), s, dataset=dataset, object=name, gripper=grip)
        except Exception as exc:  # noqa: BLE001 - shown on the screen
            self.post_message(CsvWritten(path, problem=error_text(exc)))
            return
        self.post_message(CsvWritten(path, n))

    def on_csv_written(self, message: CsvWritten) -> None:
        if message.problem:
            self.notify(f"not exported: {message.problem}", severity="error", timeout=8)
        else:
            self.notify(f"{message.n} row{'s' if message.n != 1 else ''} written to {message.path}")

    def action_add_part(self) -> None:
        from .dialogs import FormDialog

        path = self.app.assessed_path
        if not path:
            self.notify("assess a part first (screen 1): it can then be added as an object", severity="warning")
            return
        stem = Path(path).stem

        def check(values: dict) -> str | None:
            if not values["name"].strip():
                return "the object needs a name"
            if not values["dataset"].strip():
                return "the object needs a dataset"
            if values["split"].strip() not in ("training", "validation", "unlabelled"):
                return "split is training, validation or unlabelled"
            return None

        def done(values: dict | None) -> None:
            if values:
                self._add_object(path, {k: v.strip() for k, v in values.items()})

        self.app.push_screen(FormDialog(f"Add {Path(path).name} as an object", [
            ("name", "name", stem), ("dataset", "dataset", "lab"), ("category", "category", "lab"),
            ("split", "split (training/validation/unlabelled)", "validation"), ("notes", "notes", "")], check, "Add"), done)

    @thread_worker("register-write")
    def _add_object(self, path: str, v: dict) -> None:
        from .data_access import opened

        try:
            with opened() as s:
                s.add_dataset(v["dataset"])  # a no-op for an existing dataset
                s.add_object(v["dataset"], v["name"], str(Path(path).resolve()), v["category"], v["split"],
                             v["notes"])
        except Exception as exc:  # noqa: BLE001 - shown on the screen
            self.post_message(ObjectAdded(v["dataset"], v["name"], error_text(exc)))
            return
        self.post_message(ObjectAdded(v["dataset"], v["name"]))

    def on_object_added(self, message: ObjectAdded) -> None:
        if message.problem:
            self.notify(message.problem, severity="error", timeout=8)
            return
        self.notify(f"object {message.name} added to {message.dataset}")
        self._fill_objects(select_name=(message.dataset, message.name))

    # ------------------------------------------------------------------ save
    @on(Button.Pressed, "#save")
    def action_save(self) -> None:
        problem = self._save_problem()
        if problem:
            self.notify(problem, severity="warning" if problem.startswith(("no new", "a save")) else "error")
            return
        self._start_save()

    def _start_save(self):
        """The save worker for the unsaved attempts of what is shown (the caller checked there are some)."""
        obj, grip = self._shown
        batch = self.draft.begin_save()
        operator = self._operator()
        return self._save(self._shown, self.draft.entries(batch, obj[1], obj[0], grip, operator), operator)

    @staticmethod
    def _write(obj: tuple[str, str], grip: str, rows: list[dict], operator: str) -> None:
        from .data_access import opened

        with opened() as s:
            # one transaction: all rows or none; the store refits C_combined over every attempt
            s.add_entries(rows, dataset=obj[0], gripper_default=grip, operator=operator)

    @thread_worker("register-write", exclusive=True)
    def _save(self, shown: Shown, entries: list[dict], operator: str) -> str | None:
        """Write, then read the history back for the screen; returns the problem (None once saved)."""
        obj, grip = shown
        try:
            self._write(obj, grip, entries, operator)
        except Exception as exc:  # noqa: BLE001 - the store names the bad row; nothing was written
            self.post_message(SaveFailed(error_text(exc)))
            return error_text(exc)
        self._post_history(shown, note=f"{len(entries)} attempts of {obj[1]} with {grip} saved",
                           saved_n=len(entries))
        return None

    def on_save_failed(self, message: SaveFailed) -> None:
        self.draft.save_failed()
        switching, self._switch_after_save = self._switch_after_save, False
        self.notify(("not saved, not switched: " if switching else "not saved: ") + message.problem,
                    severity="error", timeout=10)
        if switching:
            self._restore_selection()

    # ------------------------------------------------------------------ table, fit and plot
    def _refresh(self) -> None:
        table = self.query_one("#attempts", DataTable)
        row = table.cursor_row
        # the operator ("by") column only where the table is wide enough for it (the plot takes the rest)
        wide = self._wide()
        self.set_class(wide, "-wide")
        table.clear(columns=True)
        columns = [("n", "#"), ("dp", "Δp bar"), ("f", "F N"), ("state", "saved at")]
        if wide:
            columns.append(("who", "by"))
        rows = []
        for k, a in enumerate(self.draft.rows, 1):
            state = (Text(_short_time(a.timestamp) or "saved", style="green") if a.saved
                     else Text("new", style="bold yellow"))
            rows.append([str(k), f"{a.dp_bar:g}", f"{a.force_n:g}", state, a.operator][:len(columns)])
        # widths given, not measured later: a table as wide as its rows (wide: width auto) is laid out at once
        for i, (key, label) in enumerate(columns):
            width = max([cell_len(label)] + [cell_len(str(r[i])) for r in rows])
            table.add_column(label, key=key, width=width)
        for r in rows:
            table.add_row(*r)
        if self.draft.rows:
            table.move_cursor(row=min(max(row, 0), len(self.draft) - 1))
        self._update_fit()

    def _update_fit(self) -> None:
        from ..errors import WorkbenchError

        label = self.query_one("#fit", Static)
        self._fit = None
        n_new = len(self.draft.new)
        grip = self._shown[1]
        if not self.draft.rows:
            label.update(Text("no attempts: type Δp and F (Enter adds), or load a CSV with ctrl+l", style="dim"))
        elif self.draft.gripper is None and grip:
            label.update(Text(f"gripper {grip!r} cannot be read: no fit", style="red"))
        else:
            try:
                self._fit = f = self.draft.fit()
            except WorkbenchError as exc:
                label.update(Text(str(exc), style="red"))
            else:
                label.update(Text.assemble(("C_combined ", "dim"), (f"{f.c_combined:.4f}", "bold"),
                                           ("  R² ", "dim"), fmt(f.r2, ".3f"), ("  SE ", "dim"), fmt(f.se, ".4f"),
                                           ("  n ", "dim"), f"{f.n_attempts} ({n_new} new)"))
        self._plot(self.draft.gripper)

    def _plot(self, g) -> None:
        from textual_plotext import PlotextPlot

        plots = self.query("#plot").results(PlotextPlot)
        plot = next(plots, None)
        if plot is None:
            return  # not mounted yet
        plt = plot.plt
        plt.clear_data()
        plt.title("F over Δp")
        plt.xlabel("Δp / bar")
        plt.ylabel("F / N")
        saved, new = self.draft.saved, self.draft.new
        if saved:
            plt.scatter([a.dp_bar for a in saved], [a.force_n for a in saved], label="saved", color="cyan")
        if new:
            plt.scatter([a.dp_bar for a in new], [a.force_n for a in new], label="new", color="yellow")
        if self._fit is not None and g is not None:
            top = max([a.dp_bar for a in self.draft.rows] + [g.dp_max_bar])
            # Eq. 1: F = C_combined * dp * A_tmax
            plt.plot([0.0, top], [0.0, g.force_n(self._fit.c_combined, top)], label="fit", color="red")
            plt.xlim(0.0, top * 1.05)
        plot.refresh()


def _short_time(iso: str) -> str:
    """'2026-12-14T21:30:05+00:00' -> '12-14 21:30' (the table is narrow)."""
    return iso[5:16].replace("T", " ") if len(iso) >= 16 else iso


def _user() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 - no user name in some containers
        return ""
