"""Assess: pick a part, a gripper and Δp; every registered method runs in its own worker and fills its row. On top
the one recommendation (its decision, C, interval, force, the Δp the mass needs and why), the part's warnings naming
the control that fixes them, and where the gripper does better than at the centre (the placement map).

Each method answers in a worker process of the screen's warm pool (workbench.budget) under the workspace's time
and memory budget: one past either is killed and its row says so, the others go on; a new run stops the methods
of the old one. A worker keeps the grids of the part and what it fitted, so a new Δp or gripper answers from its
memory and a part seen before answers from the on-disk grid cache; the screen keeps the grids it shows.
"""

from __future__ import annotations

import os
import threading
import time
from functools import partial
from pathlib import Path

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, DataTable, Input, Label, Select, SelectionList, Static
from textual.widgets.selection_list import Selection

from .common import WorkbenchScreen, WorkProgress, error_text, fmt, parse_float, pct, thread_worker, worker_progress
from .widgets.gripper_select import GripperSelect
from .fields import PathInput, Tick, TickList
from .add_scan import scan_notes
from .picture import (
    BASE_LAYERS, COVERAGE_LAYER, GridPicture, Legend, coverage_for, display_grid, layer_choices, method_masks, picture,
)

COLUMNS = [("method", "method"), ("c", "C"), ("interval", "interval"), ("force", "F N"), ("grasp", "grasp"),
           ("decision", "decide"), ("dp_req", "Δp req"), ("s_p", "S_P"), ("secs", "time")]
# S_perm of the whole disc is in a method's details (Enter); the porous area's, which the gate judges, is a column
PENDING = Text("pending", style="italic dim")
# the units box's first choice: the unit the file declares (STEP, 3MF, glTF), else mm; an explicit choice
# overrides the file (and the loader warns when the two disagree)
FILE_UNITS = "file"
APPROACHES = ["+z", "-z", "+x", "-x", "+y", "-y"]  # the side the gripper comes from (the part's own axes)
DECISION_STYLE = {"grasp": "bold green", "test": "bold yellow", "reject": "bold red"}
PLACE_STEP_MM = 10.0  # the placement map's step in Assess (`workbench place --step` refines it)


def note(p) -> str:
    """One line about a prediction: the interval, then the gate if it closed, else the method's own `summary`,
    else its scalar details."""
    import numpy as np

    from ..methods import GATE, SUMMARY

    d = p.details or {}
    parts = [f"C∈[{p.interval[0]:.3f}, {p.interval[1]:.3f}]"] if p.interval else []
    gate = d.get(GATE)
    if isinstance(gate, dict) and gate.get("passed") is False:
        ungated = gate.get("ungated_c_combined")
        why = gate.get("reason") or (f"porous area {gate.get('s_a_permeability_porous', 0):.0%} open "
                                     f"(> {gate.get('max', 0):.0%})")
        parts.append(f"gated: {why}" + (f", ungated C {ungated:.3f}" if ungated is not None else ""))
    elif isinstance(d.get(SUMMARY), str):
        parts.append(d[SUMMARY])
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

    def ready(self) -> dict:
        """The grids built so far (what a worker is sent with the part, so it builds none of them again)."""
        with self._guard:
            return {k: v for k, v in self._grids.items()}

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
    def __init__(self, run: int, store: GridStore, methods: list, gripper, dp_bar: float, warnings: list[str],
                 pool=None):
        super().__init__()
        self.run, self.store, self.methods, self.gripper, self.dp_bar = run, store, methods, gripper, dp_bar
        self.warnings, self.pool = warnings, pool


class PartFailed(Message):
    def __init__(self, run: int, problem: str):
        super().__init__()
        self.run, self.problem = run, problem


class PlaceDone(Message):
    def __init__(self, run: int, pm=None, problem: str | None = None, method: str = "", step_mm: float = 0.0):
        super().__init__()
        self.run, self.pm, self.problem, self.method, self.step_mm = run, pm, problem, method, step_mm


class MethodDone(Message):
    def __init__(self, run: int, name: str, prediction, grid):
        super().__init__()
        self.run, self.name, self.prediction, self.grid = run, name, prediction, grid


class AssessScreen(WorkbenchScreen):
    MODE = "assess"
    CSS_PATH = "assess.tcss"
    # worker processes the methods share: a slow method holds one, the others go on in the rest
    POOL_WORKERS = max(2, min(4, os.cpu_count() or 2))
    PARK_AFTER_S = 0.5  # a run still going after this long moves the focus from the field to the results
    # short footer descriptions (80 columns hold them all); help shows the tooltip
    BINDINGS = [
        Binding("ctrl+o", "browse", "Open", tooltip="Open file", id="assess.open"),
        Binding("ctrl+l", "part_field", "Part", show=False, tooltip="To the Part field, its path selected",
                id="assess.part"),
        Binding("f5", "run", "Assess", id="assess.run"),
        Binding("ctrl+r", "run", "Assess", show=False, id="assess.run2"),
        Binding("z", "zoom", "Zoom", tooltip="Zoom picture", id="assess.zoom"),
        Binding("m", "map", "Map", tooltip="Placement map: where on the part the gripper holds best",
                id="assess.map"),
        Binding("p", "place", "Place", show=False, tooltip="Map the placement again with the recommended method",
                id="assess.place"),
        Binding("ctrl+n", "register", "Register", tooltip="Register results", id="assess.register"),
        Binding("f7", "report", "Report", tooltip="Write the HTML report of this assessment", show=False,
                id="assess.report"),
        Binding("escape", "leave_field", "Leave field", show=False, id="assess.leave-field"),
        Binding("a", "add_scan", "Add scan", show=False, id="assess.add-scan",
                tooltip="Add another scan of the point cloud on screen: stitched onto it, the merged part assessed"),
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
        self._methods: dict = {}
        self._layer_on = {key: True for key, _ in BASE_LAYERS} | {COVERAGE_LAYER[0]: False}
        self.scan_set = None  # the scans the part on screen was stitched from (add_scan.ScanSet)
        self._shown_method: str | None = None
        self._shown = None  # (displayed grid, its masks, its coverage or None) of the method whose picture is shown
        self._options = None
        self._training_ready = threading.Event()  # cleared while a first-use dataset build runs
        self._training_ready.set()
        self._warnings: list[str] = []
        self._rec: dict | None = None
        self._placement = None  # (PlacementMap, method name, step) of the current part
        self._map_on = False
        self._last_part: str | None = None  # the path last assessed: a new one resets the units unless pinned
        self._units_at_run = None  # the units the part on screen was read in
        self._store_noted: list[str] = []
        self._place_command = ""
        self._run_args = None
        self._gripper_read = None  # (what it was read from, the Gripper): _gripper_named
        self._pool = None  # workbench.budget.MethodPool, started with the first run
        # (widget, table cursor row) where a run put the focus; the Part path gets it back when the run ends
        # unless the operator has moved on since
        self._focus_parked = None
        self._running = False  # a run is under way (from F5 until every method answered or the part failed)

    # ------------------------------------------------------------------ layout
    def compose_body(self) -> ComposeResult:
        from ..geometry import UNITS_TO_MM

        with Horizontal(classes="row"):
            yield Label("Part ", classes="label")
            yield PathInput(placeholder="path to a mesh or point cloud, Enter (ctrl+o: browse)", id="path",
                            compact=True)
            yield Label(" units ", classes="label")
            yield Select([(FILE_UNITS, FILE_UNITS)] + [(u, u) for u in UNITS_TO_MM],
                         value=getattr(self.app, "units", None) or FILE_UNITS, id="units", allow_blank=False,
                         compact=True, tooltip="the unit the file declares (else mm), or the one chosen; "
                                               "reset for a new part")
            yield Tick("pin", False, id="pin-units", compact=True, tooltip="keep these units for the next parts")
            yield Label(" from ", classes="label")
            yield Select([(a, a) for a in APPROACHES], value="+z", id="approach", allow_blank=False, compact=True,
                         tooltip="the side of the part the gripper approaches from")
        with Horizontal(classes="row"):
            yield Label("Gripper ", classes="label")
            yield GripperSelect(self.app.gripper_name)
            yield Label(" Δp ", classes="label")
            yield Input(id="dp", compact=True, classes="number")
            yield Label(" bar  mass ", classes="label")
            yield Input(id="mass", compact=True, classes="number", placeholder="kg",
                        tooltip="the part's mass: the Δp each method needs to hold it")
            yield Label(" kg ×", classes="label")
            yield Input("2", id="safety", compact=True, classes="number short",
                        tooltip="safety factor on the part's weight")
            yield Button("Assess", id="run", variant="primary", compact=True)
        with Horizontal(classes="row"):
            # the verdict rules of `workbench predict --gate/--no-gate --conservative`
            yield Tick("gate", True, id="gate", compact=True,
                       tooltip="the permeability check at the porous diameter gates every method (paper 4.6)")
            yield Tick("conservative", True, id="conservative", compact=True,  # the TUI default (issue 7)
                       tooltip="graspable only if the interval's lower end reaches the threshold")
            yield Static("", id="placement")
        yield Static("", id="rec")
        yield Static("", id="warnings")
        table = DataTable(id="methods", cursor_type="row", zebra_stripes=True)
        for key, label in COLUMNS:
            table.add_column(label, key=key)
        yield table
        yield Static("Open a part to assess it with every method.", id="detail")
        with Horizontal(id="view"):
            yield GridPicture(id="picture")
            with Vertical(id="side"):
                yield TickList(*[Selection(label, key, True) for key, label in BASE_LAYERS], id="layers")
                yield Legend(id="legend")

    def on_mount(self) -> None:
        from ..budget import prepare_clean_start

        # the methods' workers start clean (this process has threads), forked by a server whose imports take about a
        # second: it starts now, while the operator picks a part
        prepare_clean_start()
        # and the methods' workers start from it as soon as it is up, so the first assessment does not wait for
        # them (a part's first answers came 0.1-0.2 s later in a new app than on a new Δp)
        self._start_workers(self._method_pool(), self.app.gripper_name)
        self._started = 0.0
        self.set_interval(1.0, self._tick_pending)
        self.active_gripper_changed()
        self._show_warnings()
        self.query_one("#path", Input).focus()
        file = getattr(self.app, "file", None)
        if file:
            self.query_one("#path", Input).value = str(file)
            self.action_run()
            self._park_focus()

    def active_gripper_changed(self) -> None:
        self.reload_grippers()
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

    @on(Select.Changed, "#units")
    def _units_changed(self, event: Select.Changed) -> None:
        if self._order and event.value != self._units_at_run:  # the part on screen was read in other units
            self.action_run()

    @on(Select.Changed, "#approach")
    def _approach_changed(self, event: Select.Changed) -> None:
        if self._order:
            self.action_run()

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
        if event.input.id in ("mass", "safety") and self._order:
            self._refresh_mass()  # a new mass needs no new assessment
            self.query_one("#methods", DataTable).focus()
            return
        self.action_run()

    @on(Input.Changed, "#mass, #safety")
    def _mass_changed(self) -> None:
        if self._order:
            self._refresh_mass()

    def action_zoom(self) -> None:
        self.toggle_class("-zoom")
        # a hidden widget must not keep the focus: keys would go on into a part path nobody can see
        self.query_one("#layers" if self.has_class("-zoom") else "#methods").focus()

    def action_register(self) -> None:
        self.app.switch_mode("register")

    def action_add_scan(self) -> None:
        from .add_scan import open_for

        geom = self._store.geom if self._store is not None and self._order else None
        problem = open_for(self, geom, self.scan_set, self._last_part, self._units_at_run, FILE_UNITS)
        if problem:
            self._problem(problem)

    def action_map(self) -> None:
        """The picture shows the placement map (force at each gripper centre) or the part under the gripper."""
        if self._placement is None:
            mapping = any(w.group == "place" and not (w.is_finished or w.is_cancelled) for w in self.workers)
            self._detail(Text("The placement map is still being made (its progress is on the line above)."
                              if mapping else "No placement map yet for this part (p maps it).", style="yellow"))
            return
        self._map_on = not self._map_on
        # the map's legend (its axes and scale) takes the layer list's place: at 24 rows both do not fit
        layers = self.query_one("#layers")
        layers.display = not self._map_on
        if self._map_on and self.focused is layers:
            self.query_one("#methods").focus()
        if self._map_on:
            self._draw_map()
        elif self._shown_method:
            self._show(self._shown_method)

    def action_place(self) -> None:
        if self._order and len(self._predictions) == len(self._order):
            self._start_placement(force=True)

    def _mass(self) -> tuple[float, float] | None:
        """(mass kg, safety) when a mass is entered; raises ValueError with an operator's message when invalid."""
        text = self.query_one("#mass", Input).value.strip()
        if not text:
            return None
        mass = parse_float(text, "mass", 0.0)
        safety = parse_float(self.query_one("#safety", Input).value or "1", "safety factor", 0.0)
        return mass, safety

    def on_unmount(self) -> None:
        if self._pool is not None:
            self._pool.close()

    def _method_pool(self):
        """The warm pool under the workspace's budget as it is now (a changed budget starts a new pool)."""
        from ..budget import Budget, MethodPool

        budget = Budget.from_settings()
        if self._pool is None or self._pool.budget != budget:
            old, self._pool = self._pool, MethodPool(self.POOL_WORKERS, budget)
            if old is not None:
                old.close()
        return self._pool

    @thread_worker("pool", ask_before_quit=False)
    def _start_workers(self, pool, gripper_name: str) -> None:
        """The method workers, each with the active gripper's method states worked out (a new worker's first
        answers took 0.1 s longer); not before the first-use build, which a run starts and shows."""
        from .. import assess, datasets
        from .. import gripper as gripper_mod
        from ..errors import WorkbenchError

        try:
            prepare = None
            if not datasets.first_use_needed():  # states are kept by the gripper's content, not by this object
                prepare = (assess.instantiate(), gripper_mod.get(gripper_name))
            pool.warm(prepare, training=partial(datasets.training_set, build=False))
        except (WorkbenchError, OSError):  # closed meanwhile (the screen left, the budget changed), no process
            pass  # could start, an unknown gripper: the first run starts its workers itself and says what is wrong

    def action_run(self) -> None:
        from ..errors import WorkbenchError

        path_field = self.query_one("#path", PathInput)
        path = path_field.value.strip()
        if not path:
            self._problem("Type a part's path or press ctrl+o to browse.")
            return
        name = self.query_one("#gripper", Select).value
        try:
            g = self._gripper_named(name)
            dp_bar = parse_float(self.query_one("#dp", Input).value, "Δp", 0.0, g.dp_max_bar)
            self._mass()
            pool = self._method_pool()
        except (WorkbenchError, ValueError) as exc:
            self._problem(str(exc))
            return
        part = str(Path(path).expanduser())
        units = self.query_one("#units", Select).value
        if part != self._last_part and self._last_part is not None and units == self._units_at_run \
                and not self.query_one("#pin-units", Tick).value:
            units = FILE_UNITS  # a new part is read in its own units, not the last part's (unless chosen for it)
            self._units_at_run = units
            self.query_one("#units", Select).value = units
        self._last_part, self._units_at_run = part, units
        path_field.mark_submitted()
        approach = self.query_one("#approach", Select).value
        self._run_id += 1
        self.workers.cancel_group(self, "assess")
        self.workers.cancel_group(self, "place")
        self._gripper = g
        self._detail(Text(f"loading {path} …", style="dim"))
        self._options = self._verdict_options()
        units_read = None if units == FILE_UNITS else units
        if not self._loaded_again(self._run_id, path, units_read, approach, g, dp_bar, pool):
            self._load(self._run_id, path, units_read, approach, g, dp_bar, pool)
        self._focus_parked = None
        self._running = True
        if isinstance(self.focused, Input):
            # a run that answers at once leaves the focus in the field (moving it to the table and back rebuilt the
            # footer twice, the largest part of a re-assessment's own work on the screen); a longer one parks it
            # on the results, to browse them as they come
            self.set_timer(self.PARK_AFTER_S, partial(self._park_if_running, self._run_id, self.focused))

    def _park_if_running(self, run: int, field) -> None:
        if run == self._run_id and self._running and self.focused is field:
            self._park_focus()

    def _gripper_named(self, name: str):
        """`gripper.get(name)`, the same object run after run while no gripper file changed: a worker keeps what
        one assessment shares (its training set, raw answers) by that object."""
        from .. import gripper as gripper_mod

        key = (name, gripper_mod.get, gripper_mod.files_state())
        if self._gripper_read is None or self._gripper_read[0] != key:
            self._gripper_read = (key, gripper_mod.get(name))
        return self._gripper_read[1]

    def _park_focus(self) -> None:
        """While a run goes on the focus waits on the results table (arrows browse the rows as they come)."""
        table = self.query_one("#methods", DataTable)
        table.focus()
        self._focus_parked = (table, table.cursor_row)

    def _run_ended(self) -> None:
        """The run answered or failed: the focus goes back to the Part path, where a new path is typed (outside a
        text field its letters would be hotkeys), unless the operator moved the focus or the cursor meanwhile."""
        self._running = False
        parked, self._focus_parked = self._focus_parked, None
        if parked is None or self.has_class("-zoom"):
            return
        widget, row = parked
        if self.focused is widget and widget.cursor_row == row:
            self.query_one("#path", Input).focus()

    def action_part_field(self) -> None:
        """One key to the Part field from anywhere on the screen (Tab needed up to 13), its path selected so
        typing replaces it."""
        field = self.query_one("#path", PathInput)
        field.focus()
        field.select_all()

    def action_leave_field(self) -> None:
        """Escape in a text field: to the results table, where 1-5 switch screens again."""
        if isinstance(self.focused, Input):
            self.query_one("#methods", DataTable).focus()
            self._focus_parked = None

    def _verdict_options(self):
        """The core's verdict options (gate, conservative) as checked."""
        from .. import assess

        return assess.Options(gate=self.query_one("#gate", Tick).value,
                       conservative=self.query_one("#conservative", Tick).value)

    @on(Tick.Changed, "#gate, #conservative")
    def _verdict_changed(self) -> None:
        if self._order:  # a part is loaded: answer again under the new rule (grids are in memory)
            self.action_run()

    def _detail(self, text) -> None:
        self.query_one("#detail", Static).update(text)

    def _problem(self, message: str) -> None:
        """A problem is said where the results would be (it stays until the next run, no toast to miss)."""
        self._detail(Text(message, style="bold red"))

    def _clear(self) -> None:
        """Nothing of a previous part stays on screen under a new path."""
        self.query_one("#methods", DataTable).clear()
        self._predictions, self._grids, self._order, self._methods = {}, {}, [], {}
        self._shown_method, self._shown, self._rec = None, None, None
        self._placement, self._map_on = None, False
        self.query_one("#layers").display = True
        self.query_one("#picture", GridPicture).show(None, "no part")
        self.query_one("#legend", Legend).show([])
        self.query_one("#rec", Static).update("")
        self.query_one("#placement", Static).update("")

    def _show_warnings(self) -> None:
        """The part's warnings stay on screen while it is shown, each naming the control that fixes it."""
        from ..recommendation import for_tui

        box = self.query_one("#warnings", Static)
        box.display = bool(self._warnings)
        text = Text()
        for w in self._warnings:
            head, sep, rest = w.partition(": ")
            text.append("⚠ ", style="bold yellow")
            text.append(for_tui(f"{Path(head).name}: {rest}" if sep and "/" in head else w) + "\n")
        text.rstrip()
        box.update(text)

    # ------------------------------------------------------------------ workers
    @thread_worker("assess", ask_before_quit=False)
    def _load(self, run: int, path: str, units: str, approach: str, g, dp_bar: float, pool) -> None:
        from .. import assess, geometry
        from ..guards import check_part
        from ..grid import GridParams

        try:
            key = _part_key(path, units, approach)
            p = Path(path).expanduser()
            geom, noted = geometry.load_noting(p, units, approach=approach)
            store = GridStore(geom)
            check_part(geom, str(p))  # the CLI's size guard, before any method
            store.get(GridParams())  # the gate's grid, before any method: a grid too large is refused here
            methods = assess.instantiate()
        except Exception as exc:  # noqa: BLE001 - a bad file is a message, never a crash
            self.post_message(PartFailed(run, error_text(exc)))
            return
        self._store, self._store_key, self._store_noted = store, key, noted
        checks = self._training_waits(methods, g)
        # the methods with a stored calibration answer now (the first verdict needs no dataset); the ones to be
        # fitted wait in `_predict` for the first-use build, whose progress shows meanwhile
        self.post_message(PartLoaded(run, store, methods, g, dp_bar, list(noted), pool))
        if checks:
            self._check_training_data(pool)

    def _loaded_again(self, run: int, path: str, units: str, approach: str, g, dp_bar: float, pool) -> bool:
        """The part on screen, unchanged on disk (another Δp, gripper or rule): its methods start here and now,
        without a load thread and a message in between (the screen's own work for a new run, its focus and
        footer, then overlaps the methods' answers). False when the part must be loaded (`_load`)."""
        from .. import assess

        try:
            if self._store is None or _part_key(path, units, approach) != self._store_key:
                return False
            methods = assess.instantiate()
        except Exception:  # noqa: BLE001 - `_load` says what is wrong
            return False
        checks = self._training_waits(methods, g)
        self.on_part_loaded(PartLoaded(run, self._store, methods, g, dp_bar, list(self._store_noted), pool))
        if checks:
            self._dataset_check(pool)
        return True

    @thread_worker("assess", ask_before_quit=False)
    def _dataset_check(self, pool) -> None:
        """`_check_training_data` for a part loaded again (`_load` runs it in its own thread)."""
        self._check_training_data(pool)

    def _training_waits(self, methods, g) -> bool:
        """Whether a method is to be fitted (no stored state for `g`): then its run waits for the first-use check,
        cleared here, before any method starts."""
        waits = any(_to_be_fitted(m, g) for m in methods)
        if waits:
            self._training_ready.clear()
        return waits

    def _check_training_data(self, pool) -> None:
        """In a worker thread: every method worker started at once (the first answers need not wait for one to
        start), then the first-use build if the workspace has no training data; the methods waiting go on."""
        try:
            pool.warm()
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

    def _for_screen(self, run: int) -> bool:
        """A worker's message is for the run on screen, and the app still runs: one arriving as it shuts down (its
        widgets being removed) has nothing to update."""
        return run == self._run_id and self.app.is_running

    def on_work_progress(self, message: WorkProgress) -> None:
        if not self.app.is_running:
            return
        if message.key == "first-use":
            done = f" {message.done}/{message.total}" if message.total else ""
            self._detail(Text(f"first use: building the paper-training dataset{done} {message.text}", style="yellow"))
        elif message.key == "place":
            box = self.query_one("#placement", Static)
            box.update(Text(f"mapping placement {message.done}/{message.total} …", style="dim"))

    @thread_worker("assess", ask_before_quit=False)
    def _predict(self, run: int, method, store: GridStore, g, dp_bar: float, pool) -> None:
        from textual.worker import get_current_worker

        worker = get_current_worker()
        # a method to be fitted waits here for the first-use build, before it holds a method worker
        if _to_be_fitted(method, g) and not self._training_built(worker):
            return
        # in a worker process under the budget (predict_one there turns any failure into this method's error and
        # times everything, a first fit included); a new run cancels this one and so kills its worker
        answer = pool.predict(method, store.geom, g, dp_bar, self._options, store.ready(),
                              cancelled=lambda: worker.is_cancelled, scope=f"tui-{id(self)}-{run}",
                              training=self._training_after_build)
        if answer is None or worker.is_cancelled:
            return
        pred, used = answer
        view = GridView(store)
        for params in used:  # the grids it answered on, from the disk cache its worker filled, for the picture
            view(params)
        self.post_message(MethodDone(run, method.name, pred, view.first()))

    def _training_after_build(self, g):
        """The training set a worker's method asks for (a stacked method's bases too), once a first-use build
        that is under way has written it. Asked while that method holds a worker: a new run (F5) still cancels
        the wait; a call whose answer is thrown away (drained after a cancel) does not wait at all."""
        from textual.worker import NoActiveWorker, get_current_worker

        from .. import assess
        from ..errors import WorkbenchError

        try:
            worker = get_current_worker()
        except NoActiveWorker:
            worker = None
        if not self._training_built(worker):
            raise WorkbenchError("cancelled while the training dataset was being built")
        return assess.default_training(g)

    def _training_built(self, worker) -> bool:
        """Wait for the first-use build to end: True once it has, False if `worker` (None: no wait) is cancelled
        first."""
        while not self._training_ready.wait(0.0 if worker is None else 0.05):
            if worker is None or worker.is_cancelled:
                return False
        return True

    @thread_worker("place", ask_before_quit=False)
    def _place(self, run: int, method, store: GridStore, g, dp_bar: float, step_mm: float) -> None:
        from .. import assess, placement
        from ..grid import GridParams
        from ..progress import Cancelled

        try:
            state = assess.state_for(method, g)
            params = method.grid_params(g, state)
            grid = store.get(params)
            options = self._options or assess.Options()
            pm = placement.place(grid, method, g, state, step_mm, dp_bar, _InThread(), worker_progress(self, "place"),
                                 options, store.get(GridParams()) if options.gate else None)
        except Cancelled:
            return
        except Exception as exc:  # noqa: BLE001 - the map's failure is a line, never a crash
            self.post_message(PlaceDone(run, None, error_text(exc), method.name, step_mm))
            return
        self.post_message(PlaceDone(run, pm, None, method.name, step_mm))

    # ------------------------------------------------------------------ results
    def on_part_failed(self, message: PartFailed) -> None:
        if self._for_screen(message.run):
            self._clear()
            self._warnings = []
            self._show_warnings()
            self._problem(message.problem)
            self._run_ended()

    def on_part_loaded(self, message: PartLoaded) -> None:
        if not self._for_screen(message.run):
            return
        self.app.assessed_path = message.store.geom.source
        table = self.query_one("#methods", DataTable)
        before = table.cursor_row
        self._clear()
        self._warnings = scan_notes(self.scan_set, self._last_part) + message.warnings
        self._show_warnings()
        self._order = [m.name for m in message.methods]
        self._methods = {m.name: m for m in message.methods}
        for m in message.methods:
            table.add_row(m.name, PENDING, *[""] * (len(COLUMNS) - 2), key=m.name)
        if self._focus_parked is not None and self._focus_parked[1] == before:
            self._focus_parked = (table, table.cursor_row)  # new rows moved the cursor, not the operator
        geom = message.store.geom
        self._run_args = (message.store, message.gripper, message.dp_bar)
        self._detail(Text(f"{Path(geom.source).name}: {len(geom.vertices)} {'vertices' if geom.is_mesh else 'points'}"
                          f", {geom.extent_mm[0]:.0f}×{geom.extent_mm[1]:.0f}×{geom.extent_mm[2]:.0f} mm · "
                          f"{len(message.methods)} methods running", style="dim"))
        self.query_one("#rec", Static).update(Text("recommendation: waiting for the methods …", style="dim"))
        if not message.methods:
            self._detail("No methods are registered.")
            self._run_ended()
        self._started = time.monotonic()
        for m in message.methods:
            self._predict(message.run, m, message.store, message.gripper, message.dp_bar, message.pool)

    def _tick_pending(self) -> None:
        """The time column of a method still running counts up, so a slow one is seen to be working (past the
        budget its worker cancels it)."""
        pending = [n for n in self._order if n not in self._predictions]
        if not pending:
            return
        table = self.query_one("#methods", DataTable)
        elapsed_s = time.monotonic() - self._started
        for name in pending:
            table.update_cell(name, "secs", f"{elapsed_s:.0f}s…", update_width=True)

    def on_method_done(self, message: MethodDone) -> None:
        if not self._for_screen(message.run) or message.name in self._predictions:
            return  # a run since replaced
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
        from .. import recommendation as rec

        values = {"c": rec.c_text(p.c_combined, g.threshold_c),
                  "interval": rec.interval_text(p.interval, g.threshold_c), "force": fmt(p.force_n, ".1f"),
                  "grasp": grasp, "decision": _decision_cell(p),
                  "s_p": pct(s_p),
                  "secs": f"{p.seconds:.2f}s" if p.seconds < 10 else f"{p.seconds:.0f}s"}
        for key, value in values.items():
            table.update_cell(message.name, key, value, update_width=True)
        self._refresh_mass(only=message.name)
        highlighted = self._highlighted()
        if highlighted is None or highlighted == message.name or self._shown_method is None:
            self._show(highlighted or message.name)
        if len(self._predictions) == len(self._order):
            n_ok = sum(1 for q in self._predictions.values() if not q.error)
            self._recommend()
            self._detail_for(self._highlighted() or message.name,
                             suffix=f" · {n_ok}/{len(self._order)} methods answered")
            self._start_placement()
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
            units = None if units == FILE_UNITS else units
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
        mapped = self._placement[0] if self._placement is not None else None  # the map on screen, as it is
        self._write_report(self._result(), self._gripper, self._store, aid, mapped)

    @thread_worker("report", ask_before_quit=False)
    def _write_report(self, result: dict, g, store: GridStore, aid, mapped=None) -> None:
        from .. import report
        from ..grid import GridParams

        try:
            pm = report.placement_for(store.geom, g, options=self._options, existing=mapped)
            path = report.write_report(result, g, report.default_path(result["file"], aid), grid=store.get(GridParams()),
                                       placement=pm, assessment_id=aid)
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

    # ------------------------------------------------------------------ the recommendation, mass and placement
    def _recommend(self) -> None:
        from .. import recommendation as rec

        self._rec = rec.recommend(self._result(), self._gripper)
        table = self.query_one("#methods", DataTable)
        for name in self._order:
            table.update_cell(name, "method", f"★{name}" if self._rec and name == self._rec["method"] else name,
                              update_width=True)
        self._show_rec()

    def _show_rec(self) -> None:
        from .. import recommendation as rec

        box = self.query_one("#rec", Static)
        g, r = self._gripper, self._rec
        if r is None:
            box.update(Text("recommendation: none (no method with a validated interval answered)", style="yellow"))
            return
        t = Text()
        t.append(f"★ {r['method']} ", style="bold")
        t.append(f"{(r.get('decision') or '–').upper()}", style=DECISION_STYLE.get(r.get("decision"), "bold"))
        t.append(f" C {rec.c_text(r.get('c_combined'), g.threshold_c)} "
                 f"[{rec.interval_text(r.get('interval'), g.threshold_c)}] {fmt(r.get('force_n'), '.0f')} N")
        try:
            mass = self._mass()
        except ValueError as exc:
            mass = None
            t.append(f" · {exc}", style="red")
        if mass:
            dp = rec.required_dp_bar(r.get("c_combined"), mass[0], mass[1], g)
            if rec.mass_refused(dp, g):
                t.append(f" · {mass[0]:g} kg: needs {rec.dp_text(dp, g)} > {g.dp_max_bar:g} bar: REFUSED",
                         style="bold red")
            else:
                t.append(f" · {mass[0]:g} kg×{mass[1]:g}: Δp {rec.dp_text(dp, g)} bar")
        t.append("\n")
        t.append(r["reason"], style="dim")
        box.update(t)

    def _refresh_mass(self, only: str | None = None) -> None:
        """The Δp each method needs for the mass entered (and the recommendation's), without re-assessing."""
        from .. import recommendation as rec

        try:
            mass = self._mass()
        except ValueError:
            mass = None
        table = self.query_one("#methods", DataTable)
        g = self._gripper
        for name in [only] if only else list(self._predictions):
            p = self._predictions.get(name)
            if p is None:
                continue
            if mass is None or p.error:
                value = Text("–")
            else:
                dp = rec.required_dp_bar(p.c_combined, mass[0], mass[1], g)
                value = Text(rec.dp_text(dp, g, short=True), style="red" if rec.mass_refused(dp, g) else "")
            table.update_cell(name, "dp_req", value, update_width=True)
        if only is None and self._rec is not None:
            self._show_rec()

    def _placement_method(self):
        """The method to map placement with: the recommended one when it predicts on one grid, else the best
        validated single-grid method that answered."""
        from ..grid import GridParams

        g = self._gripper
        names = ([self._rec["method"]] if self._rec else []) + sorted(
            (n for n in self._order if n in (g.intervals or {})), key=lambda n: g.intervals[n].get("q_c", 1.0))
        for name in names:
            m, p = self._methods.get(name), self._predictions.get(name)
            if m is None or p is None or p.error or p.c_combined is None:
                continue
            try:
                from .. import assess

                if isinstance(m.grid_params(g, assess.state_for(m, g)), GridParams):
                    return m
            except Exception:  # noqa: BLE001 - a method that cannot say its grid is not mapped
                continue
        return None

    def _start_placement(self, force: bool = False) -> None:
        """Map where the gripper holds best when the part is larger than the gripper (paper 2.2) and the centre is
        not a sure grasp (or on `p`)."""
        store, g, dp = self._run_args
        ext = store.geom.extent_mm
        if not force and (self._rec is None or self._rec.get("decision") == "grasp"
                          or max(ext[0], ext[1]) <= g.diameter_mm):
            return
        method = self._placement_method()
        if method is None:
            return
        box = self.query_one("#placement", Static)
        box.update(Text(f"mapping placement ({method.name}) …", style="dim"))
        self._place(self._run_id, method, store, g, dp, PLACE_STEP_MM)

    def on_place_done(self, message: PlaceDone) -> None:
        if not self._for_screen(message.run):
            return
        box = self.query_one("#placement", Static)
        if message.pm is None:
            box.update(Text(f"placement: {message.problem}", style="red"))
            return
        self._placement = (message.pm, message.method, message.step_mm)
        best = message.pm.best()
        centre = self._predictions.get(message.method)
        c0 = centre.c_combined if centre is not None else None
        path = self._last_part or ""
        cmd = f"workbench place {Path(path).name} -m {message.method} --step 5"
        if best is None:
            box.update(Text(f"placement: no position of the part gives a prediction ({message.method})", style="red"))
        elif c0 is not None and best["c_combined"] <= c0 + 0.005:
            box.update(Text(f"centre is the best position (m: map)", style="green"))
        else:
            t = Text()
            t.append("better at ", style="bold yellow")
            t.append(f"x {best['x_mm']:.0f}, y {best['y_mm']:.0f} mm: C {best['c_combined']:.3f} (m: map)")
            box.update(t)
        self._place_command = cmd
        if self._map_on:
            self._draw_map()

    def _draw_map(self) -> None:
        from .. import placement

        pm, method, step = self._placement
        rgb = placement.map_rgb(pm)
        self.query_one("#picture", GridPicture).show(rgb)
        self.query_one("#legend", Legend).show(_map_legend(pm, method, step))
        best = pm.best()
        where = f"best x {best['x_mm']:.0f}, y {best['y_mm']:.0f} mm · " if best else ""
        self._detail(Text(f"placement map ({method}, step {step:g} mm): {where}CLI: {self._place_command}"))

    # ------------------------------------------------------------------ the picture of one method's grid
    @staticmethod
    def _permeability(p, grid, g):
        """S_a_permeability at the gripper and porous diameters: the method's own figures when it gives them, else
        those of the grid it predicted on (kept with the grid: most methods share one)."""
        from ..cache import grid_memo

        def on_grid(diameter_mm):
            memo = grid_memo(grid, "tui-permeability")
            if diameter_mm not in memo:
                memo[diameter_mm] = grid.s_a_permeability(diameter_mm)
            return memo[diameter_mm]

        d = p.details or {}
        s_d, s_p = d.get("s_a_permeability"), d.get("s_a_permeability_porous")
        if grid is not None:
            if not isinstance(s_d, (int, float)):
                s_d = on_grid(g.diameter_mm)  # Eq. 2 at the gripper diameter
            if not isinstance(s_p, (int, float)):
                s_p = on_grid(g.porous_diameter_mm)  # Eq. 2 at the porous-area diameter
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

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        """Enter on a row: that method's answer in full."""
        from .method_details import MethodDetails, details_text

        name = event.row_key.value if event.row_key is not None else None
        p = self._predictions.get(name)
        if p is None:
            return
        grid = self._grids.get(name)
        layers = [label for _, label in BASE_LAYERS]
        if grid is not None:
            masks = method_masks(p.details, grid, self._gripper, display_grid(grid, self._gripper))
            layers += [f"{k.replace('_', ' ')} cells" for k in masks]
        recommended = bool(self._rec and self._rec["method"] == name)
        self.app.push_screen(MethodDetails(details_text(p, self._gripper, layers, recommended)))

    @on(SelectionList.SelectedChanged, "#layers")
    def _layers_changed(self, event: SelectionList.SelectedChanged) -> None:
        chosen = set(event.selection_list.selected)
        for i in range(event.selection_list.option_count):
            key = event.selection_list.get_option_at_index(i).value
            self._layer_on[key] = key in chosen
        if self._shown_method and not self._map_on:
            self._draw(self._shown_method)

    def _detail_for(self, name: str, suffix: str = "") -> None:
        p = self._predictions.get(name)
        if p is None:
            return
        if p.error:
            self._detail(Text(f"{name}: {p.error}{suffix}", style="red"))
        else:
            self._detail(Text(f"{name}: " + note(p) + suffix))

    def _show(self, name: str) -> None:
        p = self._predictions.get(name)
        if p is None:
            return
        self._detail_for(name, " · Enter: details")
        self._shown_method = name
        grid = self._grids.get(name)
        if grid is None:
            return
        shown = display_grid(grid, self._gripper)
        masks = method_masks(p.details, grid, self._gripper, shown)
        cover = coverage_for(grid, shown, self._store.geom if self._store is not None else None)
        self._shown = (shown, masks, cover)
        layers = self.query_one("#layers", SelectionList)
        wanted = layer_choices(masks, cover)
        current = [layers.get_option_at_index(i).value for i in range(layers.option_count)]
        if current != [k for k, _ in wanted]:
            layers.clear_options()
            layers.add_options([Selection(label, key, self._layer_on.setdefault(key, True)) for key, label in wanted])
        if self._map_on:
            return
        self._draw(name)

    def _draw(self, name: str) -> None:
        if self._shown is None:
            return
        shown, masks, cover = self._shown
        rgb, items = picture(shown, self._gripper, dict(self._layer_on), masks, cover)
        self.query_one("#picture", GridPicture).show(rgb)
        self.query_one("#legend", Legend).show(items)


def _to_be_fitted(method, g) -> bool:
    """The method is fitted on the training set for `g` (it has no stored state): it waits for a first-use build."""
    return method.needs_training and method.stored_state(g) is None


def _part_key(path: str, units, approach: str) -> tuple:
    """What makes a part the same part: its file (path, modification time, size), the units and the approach."""
    p = Path(path).expanduser()
    st = p.stat() if p.exists() else None
    return (str(p.resolve()), units, approach, st.st_mtime_ns if st else None, st.st_size if st else None)


def _decision_cell(p) -> Text:
    """grasp / test / reject; a classifier (no C) decides by its verdict alone."""
    d = p.decision
    if d is None and p.error is None and p.graspable is not None:
        d = "grasp" if p.graspable else "reject"
    return Text(d or "–", style=DECISION_STYLE.get(d, ""))


def _map_legend(pm, method: str, step_mm: float) -> list[tuple[str, tuple]]:
    """The placement map's legend: its force scale, the best position, and its axes in the part's coordinates."""
    import numpy as np

    from ..render import _VIRIDIS

    hi = float(np.nanmax(pm.force_n)) if np.isfinite(pm.force_n).any() else 0.0
    # five lines: what the picture has of the screen's 24 rows (the method is named on the detail line)
    return [("0 N (F at each centre)", tuple(_VIRIDIS[0].astype(int))),
            (f"{hi:.0f} N", tuple(_VIRIDIS[-1].astype(int))), ("best; dark grey: none", (255, 255, 255)),
            (f"x {pm.x_mm[0]:.0f}…{pm.x_mm[-1]:.0f} mm →", None),
            (f"y {pm.y_mm[0]:.0f}…{pm.y_mm[-1]:.0f} mm ↑ · cell {step_mm:g} mm", None)]


class _InThread:
    """An executor for `placement.place` that runs its chunks one after another in this worker thread, many small
    ones, so a new part cancels a running map within a chunk (progress raises Cancelled between chunks)."""

    workers = 16  # place() cuts the positions into 4 chunks per worker

    def map_unordered(self, fn, jobs):
        from textual.worker import get_current_worker

        from ..progress import Cancelled

        worker = get_current_worker()
        for i, job in enumerate(jobs):
            if worker.is_cancelled:
                raise Cancelled("cancelled")
            yield i, fn(job)
