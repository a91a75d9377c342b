"""Assess: pick a part, a gripper and Δp; every registered method runs in its own worker and fills its row.

The grids a run builds are shared between the methods of the run (one lock per grid parameters, so two methods
wanting the same grid build it once) and kept while the part stays the same, so a new Δp or gripper answers from
memory and a part seen before answers from the on-disk grid cache.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, Checkbox, DataTable, Input, Label, Select, SelectionList, Static
from textual.widgets.selection_list import Selection

from .common import (
    WorkbenchScreen, WorkProgress, error_text, fmt, gripper_select, parse_float, pct, refresh_gripper_select,
    thread_worker, worker_progress,
)
from .picture import BASE_LAYERS, GridPicture, Legend, display_grid, method_masks, picture

COLUMNS = [("method", "method"), ("c", "C"), ("force", "F N"), ("grasp", "grasp"), ("s_d", "S_perm D"),
           ("s_p", "S_perm P"), ("secs", "time")]
PENDING = Text("pending", style="italic dim")


def note(p) -> str:
    """One line about a prediction: the interval, then the gate if it closed, else the method's own `summary`,
    else its scalar details."""
    import numpy as np

    d = p.details or {}
    parts = [f"C∈[{p.interval[0]:.3f}, {p.interval[1]:.3f}]"] if p.interval else []
    gate = d.get("gate")
    if isinstance(gate, dict) and gate.get("passed") is False:
        ungated = gate.get("ungated_c_combined")
        why = gate.get("reason") or (f"porous area {gate.get('s_a_permeability_porous', 0):.0%} open "
                                     f"(> {gate.get('max', 0):.0%})")
        parts.append(f"gated: {why}" + (f", ungated C {ungated:.3f}" if ungated is not None else ""))
    elif isinstance(d.get("summary"), str):
        parts.append(d["summary"])
    else:
        parts += [f"{k}={fmt(v, '.3g')}" for k, v in d.items()
                  if isinstance(v, (int, float, np.number)) and not isinstance(v, bool)]
    return " ".join(parts) or f"Δp {p.dp_bar:g} bar"


class GridStore:
    """The grids of one geometry, built at most once per parameters even when several workers ask at once."""

    def __init__(self, geom):
        self.geom = geom
        self._grids: dict = {}
        self._locks: dict = {}
        self._guard = threading.Lock()

    def get(self, params):
        from .. import cache

        with self._guard:
            lock = self._locks.setdefault(params, threading.Lock())
        with lock:
            if params not in self._grids:
                self._grids[params] = cache.grid_for(self.geom, params)
            return self._grids[params]


class GridView:
    """The `get_grid` callable `predict_one` asks, for one method: every grid comes from the run's shared
    GridStore (built once under its lock), and the view remembers which it handed out, the method's own first."""

    def __init__(self, store: GridStore):
        self.store = store
        self.used: list = []

    def __call__(self, params):
        grid = self.store.get(params)
        if params not in self.used:
            self.used.append(params)
        return grid

    def first(self):
        return self.store.get(self.used[0]) if self.used else None


class PartLoaded(Message):
    def __init__(self, run: int, store: GridStore, methods: list, gripper, dp_bar: float):
        super().__init__()
        self.run, self.store, self.methods, self.gripper, self.dp_bar = run, store, methods, gripper, dp_bar


class PartFailed(Message):
    def __init__(self, run: int, problem: str):
        super().__init__()
        self.run, self.problem = run, problem


class MethodDone(Message):
    def __init__(self, run: int, name: str, prediction, grid):
        super().__init__()
        self.run, self.name, self.prediction, self.grid = run, name, prediction, grid


class AssessScreen(WorkbenchScreen):
    MODE = "assess"
    CSS_PATH = "assess.tcss"
    # short footer descriptions (80 columns hold them all); help shows the tooltip
    BINDINGS = [
        Binding("ctrl+o", "browse", "Open", tooltip="Open file", id="assess.open"),
        Binding("f5", "run", "Assess", id="assess.run"),
        Binding("ctrl+r", "run", "Assess", show=False, id="assess.run2"),
        Binding("z", "zoom", "Zoom", tooltip="Zoom picture", id="assess.zoom"),
        Binding("ctrl+n", "register", "Register", tooltip="Register results", id="assess.register"),
        Binding("f7", "report", "Report", tooltip="Write the HTML report of this assessment", show=False,
                id="assess.report"),
        Binding("escape", "leave_field", "Leave field", show=False, id="assess.leave-field"),
    ]

    def __init__(self):
        super().__init__()
        self._run_id = 0
        self._store: GridStore | None = None
        self._store_key = None
        self._gripper = None
        self._predictions: dict = {}
        self._grids: dict = {}
        self._order: list[str] = []
        self._layer_on = {key: True for key, _ in BASE_LAYERS}
        self._shown_method: str | None = None
        self._shown = None  # (displayed grid, its masks) of the method whose picture is shown
        self._options = None
        self._training_ready = threading.Event()  # cleared while a first-use dataset build runs
        self._training_ready.set()
        # (widget, table cursor row) where a run put the focus; the Part path gets it back when the run ends
        # unless the operator has moved on since
        self._focus_parked = None

    # ------------------------------------------------------------------ layout
    def compose_body(self) -> ComposeResult:
        with Horizontal(classes="row"):
            yield Label("Part ", classes="label")
            yield Input(placeholder="path to a mesh or point cloud, Enter to assess (ctrl+o: browse)", id="path",
                        compact=True)
            yield Label(" units ", classes="label")
            from ..geometry import UNITS_TO_MM

            yield Select([(u, u) for u in UNITS_TO_MM], value=getattr(self.app, "units", None) or "mm", id="units",
                         allow_blank=False, compact=True)
            yield Button("Browse", id="browse", compact=True)
        with Horizontal(classes="row"):
            yield Label("Gripper ", classes="label")
            yield gripper_select(self.app)
            yield Label(" Δp ", classes="label")
            yield Input(id="dp", compact=True, classes="number")
            yield Label(" bar ", classes="label")
            # the verdict rules of `workbench predict --gate/--no-gate --conservative`
            yield Checkbox("gate", True, id="gate", compact=True,
                           tooltip="the permeability check at the porous diameter gates every method (paper 4.6)")
            yield Checkbox("conservative", True, id="conservative", compact=True,  # the TUI default (issue 7)
                           tooltip="graspable only if the interval's lower end reaches the threshold")
            yield Button("Assess", id="run", variant="primary", compact=True)
        table = DataTable(id="methods", cursor_type="row", zebra_stripes=True)
        for key, label in COLUMNS:
            table.add_column(label, key=key)
        yield table
        yield Static("Open a part to assess it with every method.", id="detail")
        with Horizontal(id="view"):
            yield GridPicture(id="picture")
            with Vertical(id="side"):
                yield SelectionList[str](*[Selection(label, key, True) for key, label in BASE_LAYERS], id="layers")
                yield Legend(id="legend")

    def on_mount(self) -> None:
        self._started = 0.0
        self.set_interval(1.0, self._tick_pending)
        self.active_gripper_changed()
        self.query_one("#path", Input).focus()
        file = getattr(self.app, "file", None)
        if file:
            self.query_one("#path", Input).value = str(file)
            self.action_run()
            self._park_focus()

    def active_gripper_changed(self) -> None:
        select = self.query_one("#gripper", Select)
        refresh_gripper_select(select, self.app)
        self._fill_dp(force=False)

    def _fill_dp(self, force: bool) -> None:
        from ..errors import WorkbenchError
        from ..gripper import get

        dp = self.query_one("#dp", Input)
        name = self.query_one("#gripper", Select).value
        if not isinstance(name, str):
            return
        try:
            g = get(name)
        except WorkbenchError:
            return
        if force or not dp.value.strip():
            dp.value = f"{g.dp_max_bar:g}"

    @on(Select.Changed, "#gripper")
    def _gripper_changed(self, event: Select.Changed) -> None:
        self._fill_dp(force=True)

    # ------------------------------------------------------------------ actions
    def action_browse(self) -> None:
        from ..plugins import get_manager
        from .dialogs import FileBrowser

        def chosen(path: str | None) -> None:
            if path:
                self.query_one("#path", Input).value = path
                self.action_run()

        self.app.push_screen(FileBrowser(os.getcwd(), get_manager().formats()), chosen)

    @on(Button.Pressed, "#browse")
    def _browse_pressed(self) -> None:
        self.action_browse()

    @on(Button.Pressed, "#run")
    def _run_pressed(self) -> None:
        self.action_run()

    @on(Input.Submitted)
    def _submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.action_run()

    def action_zoom(self) -> None:
        self.toggle_class("-zoom")
        # a hidden widget must not keep the focus: keys would go on into a part path nobody can see
        self.query_one("#layers" if self.has_class("-zoom") else "#methods").focus()

    def action_register(self) -> None:
        self.app.switch_mode("register")

    def action_run(self) -> None:
        from ..errors import WorkbenchError
        from ..gripper import get

        path = self.query_one("#path", Input).value.strip()
        if not path:
            self._problem("Type a part's path or press ctrl+o to browse.")
            return
        name = self.query_one("#gripper", Select).value
        try:
            g = get(name)
            dp_bar = parse_float(self.query_one("#dp", Input).value, "Δp", 0.0, g.dp_max_bar)
        except (WorkbenchError, ValueError) as exc:
            self._problem(str(exc))
            return
        units = self.query_one("#units", Select).value
        self._run_id += 1
        self.workers.cancel_group(self, "assess")
        self._gripper = g
        self.query_one("#detail", Static).update(Text(f"loading {path} …", style="dim"))
        self._options = self._verdict_options()
        self._load(self._run_id, path, units, g, dp_bar)
        if isinstance(self.focused, Input):
            self._park_focus()
        else:
            self._focus_parked = None

    def _park_focus(self) -> None:
        """While a run goes on the focus waits on the results table (arrows browse the rows as they come)."""
        table = self.query_one("#methods", DataTable)
        table.focus()
        self._focus_parked = (table, table.cursor_row)

    def _run_ended(self) -> None:
        """The run answered or failed: the focus goes back to the Part path, where a new path is typed (outside a
        text field its letters would be hotkeys), unless the operator moved the focus or the cursor meanwhile."""
        parked, self._focus_parked = self._focus_parked, None
        if parked is None or self.has_class("-zoom"):
            return
        widget, row = parked
        if self.focused is widget and widget.cursor_row == row:
            self.query_one("#path", Input).focus()

    def action_leave_field(self) -> None:
        """Escape in a text field: to the results table, where 1-5 switch screens again."""
        if isinstance(self.focused, Input):
            self.query_one("#methods", DataTable).focus()
            self._focus_parked = None

    def _verdict_options(self):
        """The core's verdict options (gate, conservative) as checked, when this core has them."""
        from .. import assess

        options = getattr(assess, "Options", None)
        if options is None:
            return None
        return options(gate=self.query_one("#gate", Checkbox).value,
                       conservative=self.query_one("#conservative", Checkbox).value)

    @on(Checkbox.Changed)
    def _verdict_changed(self) -> None:
        if self._order:  # a part is loaded: answer again under the new rule (grids are in memory)
            self.action_run()

    def _problem(self, message: str) -> None:
        self.query_one("#detail", Static).update(Text(message, style="bold red"))
        self.notify(message, severity="error", timeout=6)

    # ------------------------------------------------------------------ workers
    @thread_worker("assess", ask_before_quit=False)
    def _load(self, run: int, path: str, units: str, g, dp_bar: float) -> None:
        from .. import assess, geometry

        try:
            p = Path(path).expanduser()
            st = p.stat() if p.exists() else None
            key = (str(p.resolve()), units, st.st_mtime_ns if st else None, st.st_size if st else None)
            if self._store is not None and key == self._store_key:
                store = self._store
            else:
                geom, noted = geometry.load_noting(p, units)
                from ..guards import check_part

                check_part(geom, str(p))  # the CLI's size guard, before any method
                for w in noted:  # "probably in metres", a sparse cloud, NaN points: the CLI's stderr lines
                    self.app.call_from_thread(self.notify, w, severity="warning", timeout=10)
                store = GridStore(geom)
            methods = assess.instantiate()
        except Exception as exc:  # noqa: BLE001 - a bad file is a message, never a crash
            self.post_message(PartFailed(run, error_text(exc)))
            return
        self._store, self._store_key = store, key
        first_use = any(m.needs_training and m.stored_state(g) is None for m in methods)
        if first_use:
            self._training_ready.clear()
        # the methods with a stored calibration answer now (the first verdict needs no dataset); the ones to be
        # fitted wait in `_predict` for the first-use build, whose progress shows meanwhile
        self.post_message(PartLoaded(run, store, methods, g, dp_bar))
        if first_use:
            try:
                self._first_use_dataset()
            finally:
                self._training_ready.set()

    def _first_use_dataset(self) -> None:
        """The first-use build (`datasets.ensure_training_data`, as the CLI's), before a method is fitted, so its
        progress shows on the screen."""
        from ..errors import WorkbenchError

        try:
            from .. import datasets

            datasets.ensure_training_data(progress=worker_progress(self, "first-use"))
        except (ImportError, WorkbenchError, OSError) as exc:
            self.post_message(WorkProgress("first-use", 0, 0, f"cannot build the training dataset: {exc}"))

    def on_work_progress(self, message: WorkProgress) -> None:
        if message.key == "first-use":
            done = f" {message.done}/{message.total}" if message.total else ""
            self.query_one("#detail", Static).update(
                Text(f"first use: building the paper-training dataset{done} {message.text}", style="yellow"))

    @thread_worker("assess", ask_before_quit=False)
    def _predict(self, run: int, method, store: GridStore, g, dp_bar: float) -> None:
        from textual.worker import get_current_worker

        from .. import assess

        worker = get_current_worker()
        if method.needs_training and method.stored_state(g) is None:
            self._training_ready.wait()
        view = GridView(store)
        # predict_one turns any failure into this method's error and times everything, a first fit included
        kwargs = {"options": self._options} if self._options is not None else {}
        pred = assess.predict_one(method, store.geom, g, dp_bar, get_grid=view, **kwargs)
        if not worker.is_cancelled:
            self.post_message(MethodDone(run, method.name, pred, view.first()))

    # ------------------------------------------------------------------ results
    def on_part_failed(self, message: PartFailed) -> None:
        if message.run == self._run_id:
            self._problem(message.problem)
            self._run_ended()

    def on_part_loaded(self, message: PartLoaded) -> None:
        if message.run != self._run_id:
            return
        self.app.assessed_path = message.store.geom.source
        table = self.query_one("#methods", DataTable)
        before = table.cursor_row
        table.clear()
        self._predictions, self._grids = {}, {}
        self._order = [m.name for m in message.methods]
        for m in message.methods:
            table.add_row(m.name, PENDING, "", "", "", "", "", key=m.name)
        if self._focus_parked is not None and self._focus_parked[1] == before:
            self._focus_parked = (table, table.cursor_row)  # new rows moved the cursor, not the operator
        geom = message.store.geom
        self.query_one("#detail", Static).update(
            Text(f"{Path(geom.source).name}: {len(geom.vertices)} {'vertices' if geom.is_mesh else 'points'}, "
                 f"{geom.extent_mm[0]:.0f}×{geom.extent_mm[1]:.0f}×{geom.extent_mm[2]:.0f} mm · "
                 f"{len(message.methods)} methods running", style="dim"))
        if not message.methods:
            self.query_one("#detail", Static).update("No methods are registered.")
            self._run_ended()
        self._started = time.monotonic()
        for m in message.methods:
            self._predict(message.run, m, message.store, message.gripper, message.dp_bar)

    def _tick_pending(self) -> None:
        """The time column of a method still running counts up, so a slow one is seen to be working."""
        pending = [n for n in self._order if n not in self._predictions]
        if not pending:
            return
        table = self.query_one("#methods", DataTable)
        elapsed = f"{time.monotonic() - self._started:.0f}s…"
        for name in pending:
            table.update_cell(name, "secs", elapsed, update_width=True)

    def on_method_done(self, message: MethodDone) -> None:
        if message.run != self._run_id:
            return
        p, g = message.prediction, self._gripper
        self._predictions[message.name] = p
        self._grids[message.name] = message.grid
        table = self.query_one("#methods", DataTable)
        s_d, s_p = self._permeability(p, message.grid, g)
        if p.error:
            grasp = Text("error", style="bold red")
        elif p.graspable is None:
            grasp = Text("–")
        else:
            grasp = Text("yes", style="bold green") if p.graspable else Text("no", style="bold red")
        c = fmt(p.c_combined)
        values = {"c": c, "force": fmt(p.force_n, ".1f"), "grasp": grasp, "s_d": pct(s_d), "s_p": pct(s_p),
                  "secs": f"{p.seconds:.2f}s" if p.seconds < 10 else f"{p.seconds:.0f}s"}
        for key, value in values.items():
            table.update_cell(message.name, key, value, update_width=True)
        highlighted = self._highlighted()
        if highlighted is None or highlighted == message.name or self._shown_method is None:
            self._show(highlighted or message.name)
        if len(self._predictions) == len(self._order):
            n_ok = sum(1 for q in self._predictions.values() if not q.error)
            self.notify(f"{n_ok}/{len(self._order)} methods answered", timeout=3)
            self._run_ended()
            self._record(message.run, self._result(), g)

    # ------------------------------------------------------------------ history and report (workbench.history)
    def _result(self) -> dict:
        """The finished run as `assess.assess` returns it, for the history and the report."""
        from ..history import geometry_fields

        geom = self._store.geom
        options = self._options
        return {"file": geom.source, "gripper": self._gripper.name,
                "predictions": {n: self._predictions[n] for n in self._order if n in self._predictions},
                "options": {"gate": options.gate, "conservative": options.conservative} if options else {},
                **geometry_fields(geom)}

    @thread_worker("history", ask_before_quit=False)
    def _record(self, run: int, result: dict, g) -> None:
        from .. import history

        self._recorded = None
        try:
            units = self.app.call_from_thread(lambda: self.query_one("#units", Select).value)
            aid = history.record(result, g, "tui", extra={"units": units})
        except Exception as exc:  # noqa: BLE001 - the assessment stands; only its record is missing
            self.app.call_from_thread(self.notify, f"not recorded in the history: {error_text(exc)}",
                                      severity="warning", timeout=6)
            return
        if run == self._run_id:
            self._recorded = (run, aid)

    def action_report(self) -> None:
        if not self._order or len(self._predictions) < len(self._order):
            self._problem("Assess a part first: the report is written once every method has answered.")
            return
        recorded = getattr(self, "_recorded", None)
        aid = recorded[1] if recorded and recorded[0] == self._run_id else None
        self._write_report(self._result(), self._gripper, self._store, aid)

    @thread_worker("report", ask_before_quit=False)
    def _write_report(self, result: dict, g, store: GridStore, aid) -> None:
        from .. import report
        from ..grid import GridParams

        try:
            path = report.write_report(result, g, report.default_path(result["file"], aid), grid=store.get(GridParams()),
                                       placement=report.placement_for(store.geom, g, options=self._options),
                                       assessment_id=aid)
            self.app.call_from_thread(self.notify, f"report written to {path}", title="report", timeout=15)
        except Exception as exc:  # noqa: BLE001
            self.app.call_from_thread(self.notify, f"report not written: {error_text(exc)}", severity="error",
                                      timeout=10)

    def reopen(self, found: dict) -> None:
        """Assess a past assessment's part again, with its gripper and units (History screen, Enter)."""
        from ..gripper import available

        self.query_one("#path", Input).value = found["path"]
        units = self.query_one("#units", Select)
        if found.get("units_option"):
            units.value = found["units_option"]
        grippers = self.query_one("#gripper", Select)
        if found["gripper"] in available():
            grippers.value = found["gripper"]
            self._fill_dp(force=True)
        else:
            self.notify(f"gripper {found['gripper']!r} no longer exists; assessing with {grippers.value}",
                        severity="warning", timeout=8)
        self.action_run()

    @staticmethod
    def _permeability(p, grid, g):
        """S_a_permeability at the gripper and porous diameters: the method's own figures when it gives them, else
        those of the grid it predicted on."""
        d = p.details or {}
        s_d, s_p = d.get("s_a_permeability"), d.get("s_a_permeability_porous")
        if grid is not None:
            if not isinstance(s_d, (int, float)):
                s_d = grid.s_a_permeability(g.diameter_mm)  # Eq. 2 at the gripper diameter
            if not isinstance(s_p, (int, float)):
                s_p = grid.s_a_permeability(g.porous_diameter_mm)  # Eq. 2 at the porous-area diameter
        return (s_d if isinstance(s_d, (int, float)) else None, s_p if isinstance(s_p, (int, float)) else None)

    def _highlighted(self) -> str | None:
        table = self.query_one("#methods", DataTable)
        if not table.row_count:
            return None
        try:
            return self._order[table.cursor_row]
        except IndexError:
            return None

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.row_key is not None and event.row_key.value in self._predictions:
            self._show(event.row_key.value)

    @on(SelectionList.SelectedChanged, "#layers")
    def _layers_changed(self, event: SelectionList.SelectedChanged) -> None:
        chosen = set(event.selection_list.selected)
        for i in range(event.selection_list.option_count):
            key = event.selection_list.get_option_at_index(i).value
            self._layer_on[key] = key in chosen
        if self._shown_method:
            self._draw(self._shown_method)

    # ------------------------------------------------------------------ the picture of one method's grid
    def _show(self, name: str) -> None:
        p = self._predictions.get(name)
        if p is None:
            return
        detail = self.query_one("#detail", Static)
        if p.error:
            detail.update(Text(f"{name}: {p.error}", style="red"))
        else:
            detail.update(Text(f"{name}: " + note(p)))
        self._shown_method = name
        grid = self._grids.get(name)
        if grid is None:
            return
        shown = display_grid(grid, self._gripper)
        masks = method_masks(p.details, grid, self._gripper, shown)
        self._shown = (shown, masks)
        layers = self.query_one("#layers", SelectionList)
        wanted = BASE_LAYERS + [(k, f"{k.replace('_', ' ').capitalize()} cells") for k in masks]
        current = [layers.get_option_at_index(i).value for i in range(layers.option_count)]
        if current != [k for k, _ in wanted]:
            layers.clear_options()
            layers.add_options([Selection(label, key, self._layer_on.setdefault(key, True)) for key, label in wanted])
        self._draw(name)

    def _draw(self, name: str) -> None:
        if self._shown is None:
            return
        shown, masks = self._shown
        rgb, items = picture(shown, self._gripper, dict(self._layer_on), masks)
        self.query_one("#picture", GridPicture).show(rgb)
        self.query_one("#legend", Legend).show(items)
