"""Compare: every method's honest predictions per object of a dataset (leave-one-out; validation objects from the
training fit), RMSE per category, false positives and negatives highlighted, a predicted-vs-measured scatter.

The numbers come from `workbench.validate.validate`, run in a worker with progress and cancel.
"""

from __future__ import annotations

import csv
import math
import time

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, Checkbox, DataTable, Label, ProgressBar, Select, Static, TabbedContent, TabPane

from .common import WorkProgress, WorkbenchScreen, error_text, fmt, thread_worker, worker_progress
from .widgets.dataset_select import DatasetSelect
from .widgets.gripper_select import GripperSelect
OUTCOME_STYLE = {"FP": "bold white on red", "FN": "bold black on yellow"}
ALL_DATASETS = "__all__"
# the scatter's colours, one per method (red is the threshold's); the legend beside the plot uses the same
SCATTER_COLORS = [(0, 130, 200), (60, 180, 75), (255, 225, 25), (245, 130, 48), (145, 30, 180), (70, 240, 240),
                  (240, 50, 230), (180, 225, 40), (250, 190, 212), (0, 128, 128), (220, 190, 255), (170, 110, 40)]


class RunProgress:
    """The running comparison: the core's latest message ("acs (2/9) · leave-one-out 12/31 · fits 3/15", from
    `validate`, the same the CLI's bar shows) and how long it has run."""

    def __init__(self, start: float | None = None):
        self.start = time.monotonic() if start is None else start
        self.text = ""
        self.cancelling = False  # cancel asked for: the run stops after its current step

    def elapsed(self, now: float | None = None) -> str:
        s = int((time.monotonic() if now is None else now) - self.start)
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"

    def describe(self, now: float | None = None) -> str:
        if self.cancelling:  # the progress of a run that is stopping is no news: say it is stopping
            return f"cancelling after the current step … · {self.elapsed(now)} elapsed"
        return f"{self.text or 'starting …'} · {self.elapsed(now)} elapsed"


class CompareDone(Message):
    def __init__(self, result: dict | None, problem: str | None = None, cancelled: bool = False):
        super().__init__()
        self.result, self.problem, self.cancelled = result, problem, cancelled


def object_rows(result: dict) -> tuple[list[str], list[dict]]:
    """(method names, one row per object): measured C, category, split and every method's predicted C and outcome."""
    methods = list(result["methods"])
    rows: dict[str, dict] = {}
    for name, res in result["methods"].items():
        for r in res.get("per_object", []):
            row = rows.setdefault(r["name"], {"object": r["name"], "category": r["category"], "split": r["split"],
                                               "measured_c": r["measured_c"],
                                               "measured_force_n": r["measured_force_n"]})
            row[name] = {"c": r["predicted_c"], "graspable": r["predicted_graspable"], "outcome": r["outcome"],
                         "error": r["error"], "force_n": r["predicted_force_n"], "decision": r.get("decision"),
                         "interval": r.get("interval")}
    return methods, list(rows.values())


def rmse_rows(result: dict) -> tuple[list[str], list[list]]:
    """(columns, rows) of the RMSE table: one row per method, in N, leave-one-out and per category."""
    cats = sorted({c for res in result["methods"].values() for c in res.get("loo", {}).get("rmse_by_category_n", {})})
    columns = ["method", "LOO", *cats, "valid.", "in-sample", "FP", "FN"]
    rows = []
    for name, res in result["methods"].items():
        by_cat = res.get("loo", {}).get("rmse_by_category_n", {})
        rows.append([name, res.get("loo_rmse_n"), *[by_cat.get(c) for c in cats], res.get("validation_rmse_n"),
                     res.get("rmse_n"), res.get("false_positives"), res.get("false_negatives")])
    return columns, rows


DECISION_STYLE = {"grasp": "bold green", "test": "bold yellow", "reject": "bold red"}
FALSE_DECISION_STYLE = "bold white on red"


def decision_rows(result: dict) -> tuple[list[str], list[list]]:
    """(columns, rows) of the decisions table: per method the leave-one-out grasp / test / reject counts, false
    grasps, graspable parts decided grasp, ungraspable decided reject, interval coverage and mean width; the
    recommended method first."""
    rec = (result.get("recommended") or {}).get("method")
    columns = ["method", "grasp", "test", "reject", "false grasp", "ok→grasp", "no→reject", "coverage", "width"]
    rows = []
    for name, res in result["methods"].items():
        d, iv = res.get("decisions") or {}, res.get("intervals") or {}
        if not d.get("n"):
            continue
        rows.append([name, d["grasp"], d["test"], d["reject"], d["false_grasps"],
                     f"{d['graspable_grasp']}/{d['n_graspable']}", f"{d['ungraspable_reject']}/{d['n_ungraspable']}",
                     iv.get("coverage"), iv.get("mean_width_c")])
    rows.sort(key=lambda r: r[0] != rec)
    return columns, rows


def decision_text(p: dict | None) -> Text:
    """One object's decision by one method: the word coloured, the interval; a false grasp or reject in red."""
    if p is None or not p.get("decision"):
        return Text("–")
    iv = p.get("interval")
    label = p["decision"] + (f" {iv[0]:.2f}–{iv[1]:.2f}" if iv else "")
    false = p.get("false")
    return Text(label + (" ✗" if false else ""), style=FALSE_DECISION_STYLE if false else DECISION_STYLE[p["decision"]])


class CompareScreen(WorkbenchScreen):
    MODE = "compare"
    CSS_PATH = "compare.tcss"
    BINDINGS = [
        Binding("f5", "run", "Run", id="compare.run"),
        Binding("escape", "cancel", "Cancel", id="compare.cancel"),
        Binding("s", "sort", "Sort", tooltip="Sort by the column under the cursor", id="compare.sort"),
        Binding("ctrl+e", "export", "CSV", tooltip="Export CSV (the per-object table)", id="compare.export"),
        Binding("o", "tab('tab-objects')", "Objects tab", show=False, id="compare.tab-objects"),
        Binding("r", "tab('tab-rmse')", "RMSE tab", show=False, id="compare.tab-rmse"),
        Binding("p", "tab('tab-scatter')", "Scatter tab", show=False, id="compare.tab-scatter"),
        Binding("d", "tab('tab-decisions')", "Decisions tab", show=False, id="compare.tab-decisions"),
    ]

    def __init__(self):
        super().__init__()
        self.result: dict | None = None
        self._run: RunProgress | None = None  # the running comparison's position, None when idle
        self._sort_reverse = False
        self._methods: list[str] = []
        self._rows: list[dict] = []

    def compose_body(self) -> ComposeResult:
        with Horizontal(classes="row"):
            yield Label("Dataset ", classes="label")
            yield DatasetSelect(ALL_DATASETS, "all training objects")
            yield Label(" Gripper ", classes="label")
            yield GripperSelect(self.app.gripper_name)
            yield Checkbox("fast", id="fast", compact=True)
            yield Checkbox("gate", True, id="gate", compact=True,
                           tooltip="the permeability check at the porous diameter gates every method (paper 4.6)")
        with Horizontal(classes="row"):
            yield Button("Run", id="run", variant="primary", compact=True)
            yield Button("Cancel", id="cancel", compact=True, disabled=True)
            yield ProgressBar(total=1, id="progress", show_eta=True)
        with Horizontal(classes="row"):
            yield Static("", id="status", classes="status")
        with TabbedContent(id="tabs"):
            with TabPane("Objects", id="tab-objects"):
                yield DataTable(id="objects", cursor_type="column", zebra_stripes=True)
            with TabPane("RMSE", id="tab-rmse"):
                yield DataTable(id="rmse", cursor_type="row", zebra_stripes=True)
                yield Static("", id="rmse-note")
            with TabPane("Decisions", id="tab-decisions"):
                yield Static("", id="recommended")
                yield DataTable(id="decisions", cursor_type="row", zebra_stripes=True)
                yield DataTable(id="object-decisions", cursor_type="row", zebra_stripes=True)
            with TabPane("Scatter", id="tab-scatter"):
                yield Static("run a comparison first", id="scatter-empty")

    def active_gripper_changed(self) -> None:
        self.reload_grippers()
        self._fill_datasets()

    def _fill_datasets(self) -> None:
        self.query_one("#dataset", DatasetSelect).reload()  # read in its worker: `on_dataset_select_read`

    def on_dataset_select_read(self, message: DatasetSelect.Read) -> None:
        if message.problem:
            self.query_one("#status", Static).update(Text(message.problem, style="red"))

    # ------------------------------------------------------------------ run and cancel
    @on(Button.Pressed, "#run")
    def action_run(self) -> None:
        from ..errors import WorkbenchError
        from ..gripper import get

        if any(w.group == "compare" and not w.is_finished for w in self.workers):
            self.notify("a comparison is already running (Escape cancels it)", severity="warning")
            return
        try:
            g = get(self.query_one("#gripper", Select).value)
        except WorkbenchError as exc:
            self.notify(str(exc), severity="error")
            return
        dataset = self.query_one("#dataset", Select).value
        dataset = None if dataset == ALL_DATASETS else dataset
        self.query_one("#run", Button).disabled = True
        self.query_one("#cancel", Button).disabled = False
        self.query_one("#progress", ProgressBar).update(total=None, progress=0)
        self.query_one("#status", Static).update("fitting and leaving out one object at a time …")
        self._run = RunProgress()
        self._ticker = self.set_interval(1.0, self._show_position)
        self._compare(g, dataset, self.query_one("#fast", Checkbox).value, self.query_one("#gate", Checkbox).value)

    @on(Button.Pressed, "#cancel")
    def action_cancel(self) -> None:
        for w in self.workers:
            if w.group == "compare" and not w.is_finished:
                w.cancel()
                if self._run is not None:
                    # the ticker and the progress messages keep showing this until the run ends
                    self._run.cancelling = True
                    self._show_position()
                else:
                    self.query_one("#status", Static).update("cancelling after the current step …")

    @thread_worker("compare")
    def _compare(self, g, dataset, fast: bool, gate: bool) -> None:
        from ..progress import Cancelled
        from ..validate import validate

        try:
            result = validate(g, dataset, fast=fast, progress=worker_progress(self, "compare"), gate=gate)
        except Cancelled:
            self.post_message(CompareDone(None, cancelled=True))
        except Exception as exc:  # noqa: BLE001 - shown on the screen
            self.post_message(CompareDone(None, error_text(exc)))
        else:
            self.post_message(CompareDone(result))

    def on_work_progress(self, message: WorkProgress) -> None:
        if message.key != "compare" or self._run is None:
            return
        self._run.text = message.text
        self.query_one("#progress", ProgressBar).update(total=message.total or None, progress=message.done)
        self._show_position()

    def _show_position(self) -> None:
        if self._run is not None:
            self.query_one("#status", Static).update(self._run.describe())

    def _stop_ticker(self) -> None:
        self._run = None
        ticker = getattr(self, "_ticker", None)
        if ticker is not None:
            ticker.stop()
            self._ticker = None

    async def on_compare_done(self, message: CompareDone) -> None:
        elapsed = self._run.elapsed() if self._run is not None else None
        self._stop_ticker()
        self.query_one("#progress", ProgressBar).update(total=1, progress=1 if message.result else 0)
        self.query_one("#run", Button).disabled = False
        self.query_one("#cancel", Button).disabled = True
        status = self.query_one("#status", Static)
        if message.cancelled:
            status.update(Text("cancelled" + (f" after {elapsed}" if elapsed else ""), style="yellow"))
            return
        if message.problem:
            status.update(Text(message.problem, style="red"))
            self.notify(message.problem, severity="error", timeout=8)
            return
        self.result = message.result
        r = message.result
        left_out = [lo["object"] for lo in r.get("validation_left_out") or []]
        rec = (r.get("recommended") or {}).get("method")
        status.update(f"{r['n_training']} training, {r['n_validation']} validation objects · {r['seconds']:.1f} s"
                      + (f" · recommended: {rec} (d: decisions)" if rec else "")
                      + (f" · left out (same geometry as a training object): {', '.join(left_out)}" if left_out
                         else ""))
        await self._show(r)

    # ------------------------------------------------------------------ tables and plot
    async def _show(self, result: dict) -> None:
        self._methods, self._rows = object_rows(result)
        self._fill_objects()
        table = self.query_one("#rmse", DataTable)
        table.clear(columns=True)
        columns, rows = rmse_rows(result)
        for c in columns:
            table.add_column(c if c in ("method", "FP", "FN") else f"{c} N", key=c)
        best = min((r[1] for r in rows if r[1] is not None), default=None)
        for row in rows:
            cells = [row[0]]
            for col, value in zip(columns[1:], row[1:]):
                if col in ("FP", "FN"):
                    cells.append(Text(fmt(value, "d"), style=OUTCOME_STYLE[col] if value else ""))
                else:
                    style = "bold green" if col == "LOO" and value is not None and value == best else ""
                    cells.append(Text(fmt(value, ".1f"), style=style))
            table.add_row(*cells, key=row[0])
        errors = [f"{n}: {res['error']}" for n, res in result["methods"].items() if res.get("error")]
        note = "RMSE of the force at Δp_max in N; LOO = each object predicted by a fit without it."
        self.query_one("#rmse-note", Static).update(Text(note + ("\n" + "\n".join(errors) if errors else ""),
                                                         style="dim"))
        self._fill_decisions(result)
        await self._plot(result)

    def _fill_decisions(self, result: dict) -> None:
        """The recommended method and why, the decision record per method, and each object's decisions."""
        rec = result.get("recommended")
        banner = self.query_one("#recommended", Static)
        if rec:
            banner.update(Text.assemble(("recommended: ", "bold"), (rec["method"], "bold green"),
                                        f" — {rec['reason']}"))
        elif any((m.get("decisions") or {}).get("n") for m in result["methods"].values()):
            banner.update(Text("no method recommended: each decided grasp on a part measured below the threshold",
                               style="bold red"))
        else:
            banner.update(Text("no decisions: the comparison ran without intervals", style="dim"))
        table = self.query_one("#decisions", DataTable)
        table.clear(columns=True)
        columns, rows = decision_rows(result)
        for c in columns:
            table.add_column(c, key=c)
        for row in rows:
            name = Text(row[0] + (" ★" if rec and row[0] == rec["method"] else ""),
                        style="bold green" if rec and row[0] == rec["method"] else "")
            cells = [name, *[Text(fmt(v, "d")) for v in row[1:4]],
                     Text(fmt(row[4], "d"), style=FALSE_DECISION_STYLE if row[4] else ""), row[5], row[6],
                     Text(fmt(row[7], ".0%")), Text(fmt(row[8], ".3f"))]
            table.add_row(*cells, key=row[0])
        objects = self.query_one("#object-decisions", DataTable)
        objects.clear(columns=True)
        methods = [r[0] for r in rows]
        objects.add_column("object", key="object")
        objects.add_column("meas. C", key="measured_c")
        for m in methods:
            objects.add_column(m, key=m)
        thr = result.get("threshold_c", 0.0)
        for row in self._rows:
            cells = [row["object"], fmt(row["measured_c"])]
            for m in methods:
                p = dict(row.get(m) or {})
                if p.get("decision"):
                    p["false"] = (p["decision"] == "grasp" and row["measured_c"] < thr) or \
                                 (p["decision"] == "reject" and row["measured_c"] >= thr)
                cells.append(decision_text(p))
            objects.add_row(*cells, key=row["object"])

    def _fill_objects(self) -> None:
        table = self.query_one("#objects", DataTable)
        table.clear(columns=True)
        for key, label in [("object", "object"), ("category", "category"), ("split", "split"),
                           ("measured_c", "meas. C")] + [(m, m) for m in self._methods]:
            table.add_column(label, key=key)
        for row in self._rows:
            cells = [row["object"], row["category"], row["split"], fmt(row["measured_c"])]
            for m in self._methods:
                p = row.get(m)
                if p is None:
                    cells.append(Text("–"))
                elif p["error"]:
                    cells.append(Text("error", style="red"))
                else:
                    label = fmt(p["c"]) if p["c"] is not None else ("ok" if p["graspable"] else "no")
                    if p["outcome"] in OUTCOME_STYLE:
                        label += f" {p['outcome']}"
                    cells.append(Text(label, style=OUTCOME_STYLE.get(p["outcome"], "")))
            table.add_row(*cells, key=row["object"])

    async def _plot(self, result: dict) -> None:
        from textual_plotext import PlotextPlot

        pane = self.query_one("#tab-scatter", TabPane)
        # the old plot must be gone before the new one (same id) is mounted, or the mount fails (DuplicateIds)
        await pane.remove_children()
        plot = PlotextPlot(id="scatter")
        legend = Static("", id="scatter-legend")
        await pane.mount(Vertical(plot, legend, id="scatter-box"))
        plt = plot.plt
        plt.title("predicted vs measured C_combined (LOO)")
        top = 0.0
        # no plotext labels: its legend is drawn over the data (a third of the plot at 80 × 24); the legend is a
        # line of its own under the plot, in the same colours
        keys = []
        for i, name in enumerate(self._methods):
            pts = [(r["measured_c"], r[name]["c"]) for r in self._rows
                   if name in r and r[name]["c"] is not None]
            if pts:
                xs, ys = zip(*pts)
                top = max(top, *xs, *ys)
                color = SCATTER_COLORS[i % len(SCATTER_COLORS)]
                plt.scatter(list(xs), list(ys), color=color)
                keys.append(Text.assemble(("• ", "bold rgb({},{},{})".format(*color)), name))
        top = max(top * 1.05, 0.05)
        plt.plot([0, top], [0, top], color="gray")  # the bisecting line: a perfect prediction
        keys.append(Text.assemble(("─ ", "grey50"), "y = x"))
        thr = result.get("threshold_c")
        if thr is not None:
            plt.vline(thr, "red")
            plt.hline(thr, "red")
            keys.append(Text.assemble(("│ ", "red"), f"threshold C {thr:g}"))
        legend.update(Text("  ").join(keys) if keys else "")
        plt.xlabel("measured")
        plt.ylabel("predicted")
        plt.xlim(0, top)
        plt.ylim(0, top)

    def action_tab(self, pane: str) -> None:
        self.query_one("#tabs", TabbedContent).active = pane

    def action_sort(self) -> None:
        """Sort the objects by the column under the cursor (again: the other way round)."""
        if not self._rows:
            return
        table = self.query_one("#objects", DataTable)
        key = ([("object"), "category", "split", "measured_c"] + self._methods)[table.cursor_column]

        def value(row):
            v = row.get(key)
            if isinstance(v, dict):
                v = v["c"]
            if v is None or (isinstance(v, float) and math.isnan(v)):
                return (1, 0.0, "")
            return (0, v, "") if isinstance(v, (int, float)) else (0, 0.0, str(v))

        self._rows.sort(key=value, reverse=self._sort_reverse)
        self._sort_reverse = not self._sort_reverse
        column = table.cursor_column
        self._fill_objects()
        table.move_cursor(column=column)

    def on_data_table_header_selected(self, event: DataTable.HeaderSelected) -> None:
        if event.data_table.id == "objects":
            event.data_table.move_cursor(column=event.column_index)
            self.action_sort()

    def action_export(self) -> None:
        from .dialogs import PathDialog

        if not self._rows:
            self.notify("nothing to export yet: run a comparison first", severity="warning")
            return

        def chosen(path: str | None) -> None:
            if not path:
                return
            try:
                n = self.export_csv(path)
            except OSError as exc:
                self.notify(f"cannot write {path}: {exc}", severity="error")
                return
            self.notify(f"wrote {n} rows to {path}")

        self.app.push_screen(PathDialog("Export the comparison as CSV", "compare.csv"), chosen)

    def export_csv(self, path: str) -> int:
        """One row per object and method: measured and predicted C and force, outcome, error."""
        n = 0
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["object", "category", "split", "method", "measured_c", "predicted_c", "measured_force_n",
                        "predicted_force_n", "predicted_graspable", "outcome", "error"])
            for row in self._rows:
                for m in self._methods:
                    p = row.get(m)
                    if p is None:
                        continue
                    w.writerow([row["object"], row["category"], row["split"], m, row["measured_c"], p["c"],
                                row["measured_force_n"], p["force_n"], p["graspable"], p["outcome"],
                                p["error"] or ""])
                    n += 1
        return n
