"""Datasets and grippers: browse datasets and their objects (grid picture and measured C_combined for the active
gripper), build the shipped paper dataset, add a gripper by copying one and editing its fields (validated, written
as TOML to the workspace), and choose the active gripper."""

from __future__ import annotations

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, DataTable, Label, ProgressBar, Select, Static, TabbedContent, TabPane

from .common import WorkProgress, WorkbenchScreen, error_text, fmt, thread_worker, worker_progress
from .data_access import opened
from .picture import GridPicture, display_grid, picture

PAPER_DATASET = "paper-training"
NO_DATASET = ""  # the dataset choice's only entry while the workspace has none
NO_DATASET_LABEL = f"(none: ctrl+b builds {PAPER_DATASET})"
SPLIT_SHORT = {"training": "train", "validation": "valid"}  # the split column fits at 80 columns
OBJECT_WIDTH, CATEGORY_WIDTH = 18, 11  # the object list's clipped columns (the full name is under the picture)
GRIPPER_FIELDS = [  # (key, label) of the fields an operator edits; `methods` (calibrations) is copied as it is
    ("name", "name"), ("description", "description"), ("diameter_mm", "diameter / mm"),
    ("porous_diameter_mm", "porous diameter / mm"), ("a_tmax_mm2", "A_tmax / mm² (blank: auto)"),
    ("dp_max_bar", "Δp max / bar"), ("threshold_c", "threshold C"),
    ("gate_max_porous_permeability", "gate: max open porous"), ("membrane", "membrane"),
    ("granulate", "granulate"), ("filling", "filling"),
]
NUMBER_FIELDS = {"diameter_mm", "porous_diameter_mm", "a_tmax_mm2", "dp_max_bar", "threshold_c",
                 "gate_max_porous_permeability"}
COPIED_TABLES = ("methods", "intervals")  # calibrations: kept by an edit or a copy unless the gripper changes physically


class BuildDone(Message):
    def __init__(self, summary: str | None = None, problem: str | None = None, cancelled: bool = False):
        super().__init__()
        self.summary, self.problem, self.cancelled = summary, problem, cancelled


class DatasetsRead(Message):
    def __init__(self, rows: list[tuple[str, int]], problem: str | None, select: str | None):
        super().__init__()
        self.rows, self.problem, self.select = rows, problem, select


class DatasetObjects(Message):
    """The objects of a dataset, (name, category, split), and their results for a gripper, (C, n, R²) by name."""

    def __init__(self, dataset: str, gripper: str, objects: list | None = None, results: dict | None = None,
                 problem: str | None = None):
        super().__init__()
        self.dataset, self.gripper, self.problem = dataset, gripper, problem
        self.objects, self.results = objects or [], results or {}


class ObjectGrid(Message):
    def __init__(self, name: str, grid=None, problem: str | None = None, dataset: str | None = None):
        super().__init__()
        self.name, self.grid, self.problem, self.dataset = name, grid, problem, dataset


def clip(text: str, width: int) -> str:
    """Shortened in the middle: names of one series differ at their end ("Structured beads 10 mm/ 0%", "… 25%"),
    so the end is kept and the list tells them apart."""
    text = str(text)
    if len(text) <= width:
        return text
    tail = (width - 1) // 2
    return text[: width - 1 - tail] + "…" + text[len(text) - tail:]


def form_fields() -> list[tuple[str, str]]:
    """The (key, label) of each field the gripper form edits."""
    return list(GRIPPER_FIELDS)


def form_values(g) -> dict:
    """The form's text for each field of `g`; numbers to 12 digits, so a form saved unchanged gives `g` back
    (`physical_changes` finds nothing to drop calibrations for)."""
    out = {}
    for key, _ in form_fields():
        value = getattr(g, key)
        out[key] = "" if value is None else (f"{value:.12g}" if isinstance(value, float) else str(value))
    return out


def gripper_from_form(values: dict, tables: dict):
    """A validated Gripper from the form's text fields and the copied calibration tables (raises ValueError or
    ConfigError with the reason)."""
    from ..gripper import Gripper

    data: dict = {}
    for key, _ in form_fields():
        text = values.get(key, "").strip()
        if key in NUMBER_FIELDS:
            if not text:
                if key == "a_tmax_mm2":
                    continue
                raise ValueError(f"{key} is required")
            try:
                data[key] = float(text)
            except ValueError:
                raise ValueError(f"{key}: {text!r} is not a number") from None
        else:
            data[key] = text
    return Gripper(**data, **tables)


def _objects(n: int) -> str:
    return f"{n} object" + ("" if n == 1 else "s")


class DataScreen(WorkbenchScreen):
    MODE = "data"
    CSS_PATH = "datasets.tcss"
    BINDINGS = [
        Binding("ctrl+b", "build", "Build paper dataset", id="data.build"),
        Binding("escape", "cancel", "Cancel build", show=False, id="data.cancel"),
        Binding("c", "copy_gripper", "Copy gripper", id="data.copy"),
        Binding("e", "edit_gripper", "Edit gripper", id="data.edit"),
        Binding("a", "activate", "Make active", id="data.activate"),
        Binding("d", "tab('tab-datasets')", "Datasets tab", show=False, id="data.tab-datasets"),
        Binding("g", "tab('tab-grippers')", "Grippers tab", show=False, id="data.tab-grippers"),
    ]

    def __init__(self):
        super().__init__()
        self._grippers: list = []
        self._build_note: str | None = None  # a finished build's summary, shown until another dataset is listed

    def compose_body(self) -> ComposeResult:
        with TabbedContent(id="tabs"):
            with TabPane("Datasets", id="tab-datasets"):
                with Horizontal(classes="row"):
                    yield Label("Dataset ", classes="label")
                    # never blank: the "none" entry is offered only while there is no dataset (_fill_datasets)
                    yield Select([(NO_DATASET_LABEL, NO_DATASET)], id="dataset", compact=True, allow_blank=False,
                                 value=NO_DATASET)
                    yield Button("Build paper dataset", id="build", compact=True)
                    yield Button("Cancel", id="cancel", compact=True, disabled=True)
                with Horizontal(classes="row"):
                    yield ProgressBar(total=1, id="progress", show_eta=True)
                    yield Static("", id="status", classes="status")
                with Horizontal(id="objects-box"):
                    table = DataTable(id="objects", cursor_type="row", zebra_stripes=True)
                    for key, label in [("name", "object"), ("c", "C"), ("n", "n"), ("r2", "R²"),
                                       ("category", "category"), ("split", "split")]:
                        table.add_column(label, key=key)
                    yield table
                    with Vertical(id="object-view"):
                        yield GridPicture(id="object-picture")
                        yield Static("", id="object-info")
            with TabPane("Grippers", id="tab-grippers"):
                table = DataTable(id="grippers", cursor_type="row", zebra_stripes=True)
                for key, label in [("active", ""), ("name", "gripper"), ("d", "D mm"), ("p", "porous"),
                                   ("dp", "Δp max"), ("thr", "thr. C"), ("cal", "calibrated")]:
                    table.add_column(label, key=key)
                yield table
                yield Static("", id="gripper-info")
                with Horizontal(classes="row"):
                    yield Button("Make active (a)", id="activate", compact=True, variant="primary")
                    yield Button("Copy and edit (c)", id="copy", compact=True)
                    yield Button("Edit (e)", id="edit", compact=True)

    def on_mount(self) -> None:
        self._fill_datasets()
        self._fill_grippers()

    def active_gripper_changed(self) -> None:
        self._fill_grippers()
        self._fill_objects()

    # ------------------------------------------------------------------ datasets
    def _fill_datasets(self, select: str | None = None) -> None:
        self._read_datasets(select)

    @thread_worker("data-read", ask_before_quit=False)
    def _read_datasets(self, select: str | None) -> None:
        try:
            with opened() as s:
                rows = [(d.name, d.n_objects or 0) for d in s.list_datasets()]
            problem = None
        except Exception as exc:  # noqa: BLE001 - an unreadable store is a message
            rows, problem = [], f"results store: {error_text(exc)}"
        self.post_message(DatasetsRead(rows, problem, select))

    def on_datasets_read(self, message: DatasetsRead) -> None:
        sel = self.query_one("#dataset", Select)
        current = message.select or (sel.value if isinstance(sel.value, str) else None)
        if message.problem:
            self.query_one("#status", Static).update(Text(message.problem, style="red"))
        options = [(f"{name} ({_objects(n)})", name) for name, n in message.rows]
        names = [v for _, v in options]
        with sel.prevent(Select.Changed):  # filled once below, not once per change
            sel.set_options(options or [(NO_DATASET_LABEL, NO_DATASET)])
            sel.value = current if current in names else (names[0] if names else NO_DATASET)
        if not message.problem:
            self._fill_objects()

    @on(Select.Changed, "#dataset")
    def _dataset_changed(self) -> None:
        self._fill_objects()

    def _fill_objects(self) -> None:
        table = self.query_one("#objects", DataTable)
        table.clear()
        # the picture and its caption belong to the highlighted object of the dataset shown: cleared here, drawn
        # again when a row of this dataset is highlighted
        self.query_one("#object-picture", GridPicture).show(None)
        self.query_one("#object-info", Static).update("")
        status = self.query_one("#status", Static)
        ds = self.query_one("#dataset", Select).value
        if not isinstance(ds, str) or ds == NO_DATASET:
            status.update(f"no dataset yet: ctrl+b builds {PAPER_DATASET}")
            return
        self._read_objects(ds, self.app.gripper_name)

    @thread_worker("data-read", ask_before_quit=False)
    def _read_objects(self, dataset: str, gripper: str) -> None:
        try:
            with opened() as s:
                objects = [(o.name, o.category or "", o.split or "") for o in s.list_objects(dataset)]
                results = {r.object: (r.c_combined, r.n_attempts or 0, r.r2)
                           for r in s.results(gripper=gripper, dataset=dataset)}
        except Exception as exc:  # noqa: BLE001 - an unreadable store is a message
            self.post_message(DatasetObjects(dataset, gripper, problem=error_text(exc)))
            return
        self.post_message(DatasetObjects(dataset, gripper, objects, results))

    def on_dataset_objects(self, message: DatasetObjects) -> None:
        if message.dataset != self.query_one("#dataset", Select).value or message.gripper != self.app.gripper_name:
            return  # another dataset or gripper was chosen meanwhile: its own read follows
        status = self.query_one("#status", Static)
        if message.problem:
            status.update(Text(message.problem, style="red"))
            return
        table = self.query_one("#objects", DataTable)
        table.clear()
        for name, category, split in message.objects:
            r = message.results.get(name)
            table.add_row(clip(name, OBJECT_WIDTH), fmt(r[0] if r else None), str(r[1]) if r else "",
                          fmt(r[2] if r else None, ".3f"), clip(category, CATEGORY_WIDTH),
                          SPLIT_SHORT.get(split, clip(split, 5)), key=name)
        status.update(self._build_note or f"{_objects(len(message.objects))} · C for gripper {message.gripper}")
        self._build_note = None

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.data_table.id == "objects" and event.row_key is not None:
            ds = self.query_one("#dataset", Select).value
            self.query_one("#object-info", Static).update(Text(f"{event.row_key.value} …", style="dim"))
            self._load_grid(ds, event.row_key.value)
        elif event.data_table.id == "grippers" and event.row_key is not None:
            self._show_gripper(event.row_key.value)

    @thread_worker("object-grid", exclusive=True, ask_before_quit=False)
    def _load_grid(self, dataset: str, name: str) -> None:
        from textual.worker import get_current_worker

        from .. import cache, geometry
        from ..grid import GridParams

        try:
            with opened() as s:
                path = s.geometry_path(name, dataset)
            grid = cache.grid_for(geometry.load(path), GridParams())
        except Exception as exc:  # noqa: BLE001 - a broken object is a message
            self.post_message(ObjectGrid(name, problem=error_text(exc), dataset=dataset))
            return
        if not get_current_worker().is_cancelled:
            self.post_message(ObjectGrid(name, grid, dataset=dataset))

    def on_object_grid(self, message: ObjectGrid) -> None:
        from ..errors import WorkbenchError
        from ..gripper import get

        if not self._is_highlighted(message.dataset, message.name):
            return  # another dataset or object was chosen meanwhile: this picture is no longer the one to show
        info = self.query_one("#object-info", Static)
        if message.problem:
            info.update(Text(message.problem, style="red"))
            self.query_one("#object-picture", GridPicture).show(None, "no grid")
            return
        try:
            g = get(self.app.gripper_name)
        except WorkbenchError as exc:
            info.update(Text(str(exc), style="red"))
            return
        grid = message.grid
        rgb, _ = picture(display_grid(grid, g), g, {}, {})
        self.query_one("#object-picture", GridPicture).show(rgb)
        info.update(f"{message.name}\nS_perm {grid.s_a_permeability(g.diameter_mm):.1%} at {g.diameter_mm:g} mm, "
                    f"{grid.s_a_permeability(g.porous_diameter_mm):.1%} at {g.porous_diameter_mm:g} mm")

    def _is_highlighted(self, dataset: str | None, name: str) -> bool:
        table = self.query_one("#objects", DataTable)
        if dataset != self.query_one("#dataset", Select).value or not table.row_count:
            return False
        try:
            key = table.coordinate_to_cell_key(table.cursor_coordinate).row_key
        except Exception:  # noqa: BLE001 - no cursor row
            return False
        return key.value == name

    # ------------------------------------------------------------------ build the paper dataset
    @on(Button.Pressed, "#build")
    def action_build(self) -> None:
        if any(w.group == "build" and not w.is_finished for w in self.workers):
            self.notify("the dataset is being built (Escape cancels)", severity="warning")
            return
        self.query_one("#tabs", TabbedContent).active = "tab-datasets"
        self.query_one("#build", Button).disabled = True
        self.query_one("#cancel", Button).disabled = False
        self.query_one("#progress", ProgressBar).update(total=None, progress=0)
        self.query_one("#status", Static).update(f"building {PAPER_DATASET} …")
        self._build(PAPER_DATASET)

    @on(Button.Pressed, "#cancel")
    def action_cancel(self) -> None:
        for w in self.workers:
            if w.group == "build" and not w.is_finished:
                w.cancel()
                self.query_one("#status", Static).update("cancelling …")

    @thread_worker("build")
    def _build(self, name: str) -> None:
        from ..progress import Cancelled

        try:
            from ..datasets import build_dataset

            result = build_dataset(name, progress=worker_progress(self, "build"))
        except Cancelled:
            self.post_message(BuildDone(cancelled=True))
        except Exception as exc:  # noqa: BLE001 - shown on the screen
            self.post_message(BuildDone(problem=error_text(exc)))
        else:
            n, built = result.get("objects"), result.get("built")
            self.post_message(BuildDone(f"{name}: {_objects(n) if isinstance(n, int) else f'{n} objects'}"
                                        + (f", {built} built" if built is not None else "")))

    def on_work_progress(self, message: WorkProgress) -> None:
        if message.key == "build":
            self.query_one("#progress", ProgressBar).update(total=message.total or None, progress=message.done)
            self.query_one("#status", Static).update(message.text[:50])

    def on_build_done(self, message: BuildDone) -> None:
        self.query_one("#progress", ProgressBar).update(total=1, progress=1 if message.summary else 0)
        self.query_one("#build", Button).disabled = False
        self.query_one("#cancel", Button).disabled = True
        status = self.query_one("#status", Static)
        if message.cancelled:
            status.update(Text("build cancelled", style="yellow"))
        elif message.problem:
            status.update(Text(message.problem, style="red"))
            self.notify(message.problem, severity="error", timeout=8)
        else:
            self.notify(message.summary)
            status.update(message.summary)
            self._build_note = message.summary  # stays on the status line once the new dataset is listed
            self._fill_datasets(select=PAPER_DATASET)

    # ------------------------------------------------------------------ grippers
    def _fill_grippers(self) -> None:
        from ..errors import WorkbenchError
        from ..gripper import available

        table = self.query_one("#grippers", DataTable)
        row = table.cursor_row
        table.clear()
        try:
            grippers = available()
        except WorkbenchError as exc:
            self.query_one("#gripper-info", Static).update(Text(str(exc), style="red"))
            return
        self._grippers = [grippers[n] for n in sorted(grippers)]
        for g in self._grippers:
            active = Text("●", style="bold green") if g.name == self.app.gripper_name else ""
            table.add_row(active, g.name, f"{g.diameter_mm:g}", f"{g.porous_diameter_mm:g}", f"{g.dp_max_bar:g}",
                          f"{g.threshold_c:g}", ", ".join(sorted(g.methods)) or "–", key=g.name)
        if self._grippers:
            table.move_cursor(row=min(max(row, 0), len(self._grippers) - 1))
            self._show_gripper(self._grippers[table.cursor_row].name)

    def _current_gripper(self):
        table = self.query_one("#grippers", DataTable)
        if not self._grippers or not 0 <= table.cursor_row < len(self._grippers):
            return None
        return self._grippers[table.cursor_row]

    def _show_gripper(self, name: str) -> None:
        g = next((x for x in self._grippers if x.name == name), None)
        if g is None:
            return
        self.query_one("#gripper-info", Static).update(Text.assemble(
            (g.name, "bold"), f" {g.description}\nmembrane {g.membrane or '–'} · granulate {g.granulate or '–'} · "
            f"filling {g.filling or '–'}\nA_tmax {g.a_tmax_mm2:.0f} mm² · {g.path}"))

    def _on_grippers_tab(self) -> bool:
        return self.query_one("#tabs", TabbedContent).active == "tab-grippers"

    def check_action(self, action: str, parameters: tuple) -> bool | None:
        """The gripper keys belong to the grippers tab: hidden (and off) on the datasets tab."""
        if action in ("copy_gripper", "edit_gripper", "activate"):
            return self._on_grippers_tab()
        return True

    def action_tab(self, pane: str) -> None:
        self.query_one("#tabs", TabbedContent).active = pane
        self.query_one("#grippers" if pane == "tab-grippers" else "#objects", DataTable).focus()

    def on_tabbed_content_tab_activated(self, event: TabbedContent.TabActivated) -> None:
        self.refresh_bindings()

    @on(Button.Pressed, "#activate")
    def action_activate(self) -> None:
        g = self._current_gripper()
        if g is None:
            return
        self.app.set_active_gripper(g.name)

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        if event.data_table.id == "grippers":
            self.action_activate()

    @on(Button.Pressed, "#copy")
    def action_copy_gripper(self) -> None:
        g = self._current_gripper()
        if g is not None:
            self._edit(g, copy=True)

    @on(Button.Pressed, "#edit")
    def action_edit_gripper(self) -> None:
        g = self._current_gripper()
        if g is not None:
            self._edit(g, copy=False)

    def _edit(self, g, copy: bool) -> None:
        from ..errors import WorkbenchError
        from ..gripper import available, physical_changes
        from .dialogs import FormDialog

        initial = form_values(g)
        if copy:
            initial["name"] = f"{g.name}-copy"
            initial["a_tmax_mm2"] = ""  # recomputed from the diameter unless typed
        tables = {t: dict(getattr(g, t)) for t in COPIED_TABLES}

        def check(values: dict) -> str | None:
            name = values["name"].strip()
            if copy or name != g.name:
                if name in available():
                    return f"a gripper named {name!r} exists: choose another name"
            try:
                gripper_from_form(values, tables)
            except (ValueError, WorkbenchError) as exc:
                return str(exc)
            return None

        def done(values: dict | None) -> None:
            if not values:
                return
            new = gripper_from_form(values, tables)
            changed = physical_changes(g, new)
            if changed and any(tables.values()):
                # another cushion, membrane or filling: the old calibrations say nothing about it
                new = gripper_from_form(values, {})
                stale = "" if copy or new.name != g.name else (
                    f"; the results stored for {g.name} were measured before this change")
                self.notify(f"calibrations of {g.name} not carried over ({', '.join(changed)} changed): register "
                            f"results for {new.name} and calibrate it{stale}", severity="warning", timeout=10)
            self._save_gripper(new)

        title = f"New gripper from {g.name}" if copy else f"Edit gripper {g.name} (saved in the workspace)"
        self.app.push_screen(FormDialog(title, [(k, label, initial[k]) for k, label in form_fields()], check),
                             done)

    def _save_gripper(self, g) -> None:
        from ..errors import WorkbenchError
        from ..gripper import save

        try:
            path = save(g)
        except (WorkbenchError, OSError) as exc:
            self.notify(error_text(exc), severity="error")
            return
        self.notify(f"gripper {g.name} written to {path}")
        self._fill_grippers()
        table = self.query_one("#grippers", DataTable)
        names = [x.name for x in self._grippers]
        if g.name in names:
            table.move_cursor(row=names.index(g.name))
