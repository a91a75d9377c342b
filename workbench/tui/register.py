"""Register results: pull-off attempts (Δp, F) of an object with a gripper. New attempts are typed in (or loaded
from a CSV) next to the saved history; the C_combined fit over both updates with every change (Eq. 1 through the
origin, with R²), with a plot of F over Δp and the fitted line. Save writes the new attempts in one transaction;
deleting a saved attempt asks first."""

from __future__ import annotations

import csv
import getpass
from dataclasses import dataclass
from pathlib import Path

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.widgets import Button, DataTable, Input, Label, Select, Static

from .common import (
    WorkbenchScreen, error_text, fmt, gripper_select, parse_float, refresh_gripper_select, thread_worker,
)
from .data_access import field, opened


@dataclass
class Attempt:
    dp_bar: float
    force_n: float
    saved_id: int | None = None  # the store's id of a saved attempt; None for a new one
    timestamp: str = ""
    operator: str = ""


def read_attempts_csv(path: str | Path) -> list[tuple[float, float]]:
    """(dp_bar, force_n) rows of a CSV: columns named dp_bar and force_n, or the first two columns; a header row is
    skipped. A bad row raises ValueError naming its line."""
    path = Path(path).expanduser()
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from None
    sample = text[:2048]
    try:
        dialect = csv.Sniffer().sniff(sample, delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    rows = list(csv.reader(text.splitlines(), dialect))
    out: list[tuple[float, float]] = []
    i_dp, i_f = 0, 1
    for lineno, row in enumerate(rows, 1):
        cells = [c.strip() for c in row]
        if not any(cells) or cells[0].startswith("#"):
            continue
        if lineno == 1 or not out and not _numeric(cells[0]):
            names = [c.lower() for c in cells]
            if not _numeric(cells[0]):  # a header
                i_dp = next((k for k, n in enumerate(names) if n.startswith(("dp", "δp", "delta"))), 0)
                i_f = next((k for k, n in enumerate(names) if n.startswith(("force", "f_", "f "))
                            or n == "f"), 1)
                continue
        if len(cells) <= max(i_dp, i_f):
            raise ValueError(f"{path}:{lineno}: expected a pressure difference and a force")
        try:
            dp = parse_float(cells[i_dp], f"line {lineno}: Δp", 0.0)
            force = parse_float(cells[i_f], f"line {lineno}: force", 0.0, low_open=False)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        out.append((dp, force))
    if not out:
        raise ValueError(f"{path}: no attempts found")
    return out


def _numeric(text: str) -> bool:
    try:
        float(text.replace(",", "."))
        return True
    except ValueError:
        return False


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
        Binding("escape", "leave_field", "Leave field", show=False, id="register.leave-field"),
    ]

    # at least this many columns show the "by" (operator) column of the attempts table
    WIDE = 100

    def __init__(self):
        super().__init__()
        self.attempts: list[Attempt] = []
        self._fit = None
        # the (object, gripper) the table shows, which the unsaved attempts were typed for; the Selects may
        # differ while the operator is asked what becomes of unsaved attempts (see `_follow_selection`)
        self._shown: tuple[tuple[str, str] | None, str | None] = (None, None)
        self._asking = False  # the UnsavedDialog of a selection change is open
        self._saving: list[Attempt] = []  # attempts a save worker is writing now (not to be saved twice)

    def compose_body(self) -> ComposeResult:
        with Horizontal(classes="row"):
            yield Label("Object ", classes="label")
            yield Select([], id="object", compact=True, prompt="choose (ctrl+n adds the part)")
            yield Label(" Gripper ", classes="label")
            yield gripper_select(self.app)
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
        refresh_gripper_select(self.query_one("#gripper", Select), self.app)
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

    # ------------------------------------------------------------------ quitting
    def unsaved_work(self) -> tuple[str, bool] | None:
        """What quitting would lose, and whether `save_unsaved_work` can save it (an object and a gripper are
        chosen); None when nothing is unsaved."""
        n = len(self._unsaved())
        if not n:
            return None
        obj, grip = self._selection()
        where = f" of {obj[0]}/{obj[1]} with {grip}" if obj and grip else " (no object chosen: cannot be saved)"
        return f"{n} unsaved attempt{'s' if n > 1 else ''}{where}.", bool(obj and grip)

    def save_unsaved_work(self) -> str | None:
        """Save the new attempts now (one transaction); None once saved, else the problem."""
        if self._saving:
            return "a save is still being written: try again in a moment"
        new = self._unsaved()
        obj, grip = self._selection()
        if not new:
            return None
        if not obj or not grip:
            return "choose an object and a gripper first"
        operator = self.query_one("#operator", Input).value.strip() or _user()
        try:
            self._write(obj, grip, [(a.dp_bar, a.force_n) for a in new], operator)
        except Exception as exc:  # noqa: BLE001 - the store names the bad row; nothing was written
            return error_text(exc)
        self._saved(new, obj, grip)
        return None

    def _unsaved(self) -> list[Attempt]:
        """The attempts typed here and not yet saved, nor being saved."""
        return [a for a in self.attempts if a.saved_id is None and not any(a is b for b in self._saving)]

    # ------------------------------------------------------------------ objects and history
    def _fill_objects(self, select_name: tuple[str, str] | None = None) -> None:
        from ..errors import WorkbenchError

        select = self.query_one("#object", Select)
        current = select_name or (select.value if isinstance(select.value, tuple) else None)
        try:
            with opened() as s:
                options = []
                for d in s.list_datasets():
                    dname = field(d, "name")
                    for o in s.list_objects(dname):
                        name = field(o, "name")
                        options.append((f"{dname}/{name}", (dname, name)))
        except (ImportError, WorkbenchError, OSError) as exc:
            self.notify(f"results store: {error_text(exc)}", severity="error")
            options = []
        select.set_options(options)
        if current in [v for _, v in options]:
            select.value = current
        self._follow_selection(reload=True)

    def _selection(self) -> tuple[tuple[str, str] | None, str | None]:
        """((dataset, object), gripper) the table shows and the unsaved attempts belong to, each None when
        nothing is; what the Selects show may differ while the operator is asked about unsaved attempts."""
        return self._shown

    def _chosen(self) -> tuple[tuple[str, str] | None, str | None]:
        """((dataset, object), gripper) the Selects show, each None when nothing is."""
        obj = self.query_one("#object", Select).value
        grip = self.query_one("#gripper", Select).value
        return (obj if isinstance(obj, tuple) else None, grip if isinstance(grip, str) else None)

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
        if self._saving:  # the attempts shown are being written for the object shown: switch after that
            self.notify("a save is still being written: choose again in a moment", severity="warning")
            self._restore_selection()
            return
        new = self._unsaved()
        old_obj, old_grip = self._shown
        if not new or (old_obj is None and old_grip == chosen[1]):
            # nothing unsaved; or attempts typed before any object was chosen: they are for the one chosen now
            self._load_history()
            return
        if self._asking:
            return  # the open question is answered for whatever the Selects show then
        self._asking = True
        self.app.push_screen(self._unsaved_dialog(len(new), chosen), self._switch_answered)

    def _unsaved_dialog(self, n: int, chosen: tuple[tuple[str, str] | None, str | None]):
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
            problem = self.save_unsaved_work()  # for the object and gripper they were typed for
            if problem:
                self.notify(f"not saved, not switched: {problem}", severity="error", timeout=10)
                self._restore_selection()
                return
            self._follow_selection()  # nothing unsaved now (a no-op if saving already showed the new choice)
        elif choice == "discard":
            dropped = self._unsaved()
            self.attempts = [a for a in self.attempts if not any(a is b for b in dropped)]
            self.notify(f"{len(dropped)} unsaved attempt{'s' if len(dropped) > 1 else ''} discarded", timeout=4)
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
        """Saved attempts of the object with the gripper the Selects show, kept ahead of the unsaved ones (which
        are then theirs: callers ask the operator first when those were typed for another)."""
        from ..errors import WorkbenchError

        new = [a for a in self.attempts if a.saved_id is None]
        saved: list[Attempt] = []
        self._shown = obj, grip = self._chosen()
        if obj and grip:
            try:
                with opened() as s:
                    for r in s.attempts(obj[1], grip, dataset=obj[0]):
                        saved.append(Attempt(float(field(r, "dp_bar")), float(field(r, "force_n")),
                                             int(field(r, "id")), str(field(r, "timestamp", "") or ""),
                                             str(field(r, "operator", "") or "")))
            except (ImportError, WorkbenchError, OSError) as exc:
                self.notify(f"results store: {error_text(exc)}", severity="error")
        self.attempts = saved + new
        self._refresh()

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
        dp_in, f_in = self.query_one("#dp", Input), self.query_one("#force", Input)
        try:
            attempt = self._parse(dp_in.value, f_in.value)
        except ValueError as exc:
            self.notify(str(exc), severity="error")
            return False
        self.attempts.append(attempt)
        f_in.value = ""
        self._refresh()
        return True

    def _parse(self, dp_text: str, f_text: str) -> Attempt:
        from ..gripper import get

        grip = self._selection()[1]
        high = None
        if grip:
            try:
                high = get(grip).dp_max_bar
            except Exception:  # noqa: BLE001 - an unreadable gripper is reported elsewhere
                high = None
        dp = parse_float(dp_text, "Δp", 0.0, high)
        force = parse_float(f_text, "force", 0.0, low_open=False)
        return Attempt(dp, force)

    def _cursor_attempt(self) -> int | None:
        table = self.query_one("#attempts", DataTable)
        if not table.row_count or not 0 <= table.cursor_row < len(self.attempts):
            return None
        return table.cursor_row

    def action_edit(self) -> None:
        from .dialogs import FormDialog

        i = self._cursor_attempt()
        if i is None:
            return
        a = self.attempts[i]
        if a.saved_id is not None:
            self.notify("saved attempts are not edited: delete it and add the corrected one", severity="warning")
            return

        def check(values: dict) -> str | None:
            try:
                self._parse(values["dp"], values["force"])
            except ValueError as exc:
                return str(exc)
            return None

        def done(values: dict | None) -> None:
            if values:
                self.attempts[i] = self._parse(values["dp"], values["force"])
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
        a = self.attempts[i]
        if a.saved_id is None:
            del self.attempts[i]
            self._refresh()
            return

        def answer(yes: bool | None) -> None:
            if yes:
                self._delete_saved(a)

        self.app.push_screen(ConfirmDialog(f"Delete the saved attempt Δp = {a.dp_bar:g} bar, F = {a.force_n:g} N "
                                           f"({a.timestamp or 'no time'}) from the database?", "Delete", "Keep"),
                             answer)

    def _delete_saved(self, a: Attempt) -> None:
        from ..errors import WorkbenchError

        try:
            with opened() as s:
                s.delete_attempt(a.saved_id)  # the store refits C_combined from the rest
        except (WorkbenchError, OSError) as exc:
            self.notify(error_text(exc), severity="error")
            return
        self.notify("attempt deleted")
        self._load_history()

    # ------------------------------------------------------------------ CSV and new objects
    def action_load_csv(self) -> None:
        from .dialogs import PathDialog

        def chosen(path: str | None) -> None:
            if not path:
                return
            try:
                rows = read_attempts_csv(path)
            except ValueError as exc:
                self.notify(str(exc), severity="error", timeout=8)
                return
            self.attempts.extend(Attempt(dp, f) for dp, f in rows)
            self.notify(f"{len(rows)} attempts loaded from {path} (not saved yet)")
            self._refresh()

        self.app.push_screen(PathDialog("Load attempts from a CSV (columns dp_bar, force_n)", "",
                                        "attempts.csv"), chosen)

    def action_add_part(self) -> None:
        from .dialogs import FormDialog

        path = getattr(self.app, "assessed_path", None)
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

    def _add_object(self, path: str, v: dict) -> None:
        from ..errors import WorkbenchError

        try:
            with opened() as s:
                s.add_dataset(v["dataset"])  # a no-op for an existing dataset
                s.add_object(v["dataset"], v["name"], str(Path(path).resolve()), v["category"], v["split"],
                             v["notes"])
        except (WorkbenchError, OSError) as exc:
            self.notify(error_text(exc), severity="error", timeout=8)
            return
        self.notify(f"object {v['name']} added to {v['dataset']}")
        self._fill_objects(select_name=(v["dataset"], v["name"]))

    # ------------------------------------------------------------------ save
    @on(Button.Pressed, "#save")
    def action_save(self) -> None:
        if self._saving:
            self.notify("a save is still being written", severity="warning")
            return
        new = self._unsaved()
        obj, grip = self._selection()
        if not obj or not grip:
            self.notify("choose an object and a gripper first", severity="error")
            return
        if not new:
            self.notify("no new attempts to save", severity="warning")
            return
        operator = self.query_one("#operator", Input).value.strip() or _user()
        self._saving = new
        self._save(obj, grip, new, operator)

    @staticmethod
    def _write(obj: tuple[str, str], grip: str, rows: list, operator: str) -> None:
        with opened() as s:
            # one transaction: all rows or none; the store refits C_combined over every attempt
            s.add_attempts(obj[1], grip, rows, operator, dataset=obj[0])

    @thread_worker("register", exclusive=True)
    def _save(self, obj: tuple[str, str], grip: str, attempts: list, operator: str) -> None:
        try:
            self._write(obj, grip, [(a.dp_bar, a.force_n) for a in attempts], operator)
        except Exception as exc:  # noqa: BLE001 - the store names the bad row; nothing was written
            self.app.call_from_thread(self._save_failed, error_text(exc))
            return
        self.app.call_from_thread(self._saved, attempts, obj, grip)

    def _save_failed(self, problem: str) -> None:
        self._saving = []
        self.notify(problem, severity="error", timeout=10)

    def _saved(self, attempts: list, obj: tuple[str, str], grip: str) -> None:
        """`attempts` are in the store now: drop exactly those (others typed meanwhile stay unsaved)."""
        self._saving = []
        self.attempts = [a for a in self.attempts if not any(a is b for b in attempts)]
        self.notify(f"{len(attempts)} attempts of {obj[1]} with {grip} saved")
        self._load_history()
        from .refit_dialog import offer_refit  # "N new results since the last fit — refit?"

        offer_refit(self.app, grip)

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
        for key, label in columns:
            table.add_column(label, key=key)
        for k, a in enumerate(self.attempts, 1):
            state = (Text(_short_time(a.timestamp) or "saved", style="green") if a.saved_id is not None
                     else Text("new", style="bold yellow"))
            table.add_row(*[str(k), f"{a.dp_bar:g}", f"{a.force_n:g}", state, a.operator][:len(columns)])
        if self.attempts:
            table.move_cursor(row=min(max(row, 0), len(self.attempts) - 1))
        self._update_fit()

    def _update_fit(self) -> None:
        from ..errors import WorkbenchError
        from ..gripper import get
        from ..results import fit_c_combined

        label = self.query_one("#fit", Static)
        grip = self._selection()[1]
        self._fit = None
        n_new = sum(a.saved_id is None for a in self.attempts)
        g = None
        if not self.attempts:
            label.update(Text("no attempts: type Δp and F (Enter adds), or load a CSV with ctrl+l", style="dim"))
        else:
            try:
                g = get(grip)
                self._fit = fit_c_combined([a.dp_bar for a in self.attempts], [a.force_n for a in self.attempts],
                                           g.a_tmax_mm2)
            except WorkbenchError as exc:
                label.update(Text(str(exc), style="red"))
            else:
                f = self._fit
                label.update(Text.assemble(("C_combined ", "dim"), (f"{f.c_combined:.4f}", "bold"),
                                           ("  R² ", "dim"), fmt(f.r2, ".3f"), ("  SE ", "dim"), fmt(f.se, ".4f"),
                                           ("  n ", "dim"), f"{f.n_attempts} ({n_new} new)"))
        self._plot(g)

    def _plot(self, g) -> None:
        from textual_plotext import PlotextPlot

        try:
            plot = self.query_one("#plot", PlotextPlot)
        except Exception:  # noqa: BLE001 - not mounted yet
            return
        plt = plot.plt
        plt.clear_data()
        plt.title("F over Δp")
        plt.xlabel("Δp / bar")
        plt.ylabel("F / N")
        saved = [a for a in self.attempts if a.saved_id is not None]
        new = [a for a in self.attempts if a.saved_id is None]
        if saved:
            plt.scatter([a.dp_bar for a in saved], [a.force_n for a in saved], label="saved", color="cyan")
        if new:
            plt.scatter([a.dp_bar for a in new], [a.force_n for a in new], label="new", color="yellow")
        if self._fit is not None and g is not None:
            top = max([a.dp_bar for a in self.attempts] + [g.dp_max_bar])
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
