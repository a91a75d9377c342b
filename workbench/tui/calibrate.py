"""Calibrate: fit a method that keeps its calibration in the gripper, watch it with a progress bar (cancel at any
time), look at the RMSE-over-diameter curve, then accept (written to the gripper's TOML) or discard."""

from __future__ import annotations

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, Checkbox, Label, ProgressBar, Select, Static

from .common import WorkProgress, WorkbenchScreen, error_text, fmt, thread_worker, worker_progress
from .widgets.dataset_select import DatasetSelect
from .widgets.gripper_select import GripperSelect
from .compare import ALL_DATASETS


class CalibrationDone(Message):
    def __init__(self, result=None, problem: str | None = None, cancelled: bool = False):
        super().__init__()
        self.result, self.problem, self.cancelled = result, problem, cancelled


def calibratable_methods() -> list[str]:
    """Methods whose fitted state is stored in the gripper (the others are fitted on demand)."""
    from ..plugins import get_manager

    return [name for name, cls in get_manager().methods().items() if getattr(cls, "stores_state", False)]


def state_summary(state: dict) -> str:
    """The scalar settings of a calibration, one `key = value` per line (nested tables left out)."""
    lines = []
    for key, value in state.items():
        if isinstance(value, (dict,)):
            continue
        if isinstance(value, list):
            if len(value) > 6 or not all(isinstance(v, (int, float)) for v in value):
                continue
            value = "[" + ", ".join(fmt(v, ".4g") for v in value) + "]"
        elif isinstance(value, float):
            value = fmt(value, ".4g")
        lines.append(f"{key} = {value}")
    return "\n".join(lines)


class CalibrateScreen(WorkbenchScreen):
    MODE = "calibrate"
    CSS_PATH = "calibrate.tcss"
    BINDINGS = [
        Binding("f5", "start", "Start", id="calibrate.start"),
        Binding("escape", "cancel", "Cancel", id="calibrate.cancel"),
        Binding("ctrl+s", "accept", "Accept", id="calibrate.accept"),
        Binding("ctrl+d", "discard", "Discard", id="calibrate.discard"),
    ]

    def __init__(self):
        super().__init__()
        self.result = None

    def compose_body(self) -> ComposeResult:
        methods = calibratable_methods()
        with Horizontal(classes="row"):
            yield Label("Method ", classes="label")
            yield Select([(m, m) for m in methods], id="method", compact=True, allow_blank=not methods,
                         prompt="no calibratable method")
            yield Label(" Gripper ", classes="label")
            yield GripperSelect(self.app.gripper_name)
            yield Label(" Dataset ", classes="label")
            yield DatasetSelect(ALL_DATASETS, "all")
        with Horizontal(classes="row"):
            yield Checkbox("fast (coarse search)", id="fast", compact=True)
            yield Button("Start", id="start", variant="primary", compact=True)
            yield Button("Cancel", id="cancel", compact=True, disabled=True)
            yield Button("Accept", id="accept", variant="success", compact=True, disabled=True)
            yield Button("Discard", id="discard", compact=True, disabled=True)
        with Horizontal(classes="row"):
            yield ProgressBar(total=1, id="progress", show_eta=True)
            yield Static("", id="status", classes="status")
        with Horizontal(id="result"):
            yield Vertical(Static("Start a calibration to see its RMSE-over-diameter curve.", id="curve-empty"),
                           id="curve-box")
            yield Static("", id="summary")

    def active_gripper_changed(self) -> None:
        self.reload_grippers()
        self._fill_datasets()

    def _fill_datasets(self) -> None:
        self.query_one("#dataset", DatasetSelect).reload()  # read in its worker

    def _calibrating(self) -> bool:
        return any(w.group == "calibrate" and not w.is_finished for w in self.workers)

    def _buttons(self, running: bool, have_result: bool) -> None:
        self.query_one("#start", Button).disabled = running
        self.query_one("#cancel", Button).disabled = not running
        self.query_one("#accept", Button).disabled = running or not have_result
        self.query_one("#discard", Button).disabled = running or not have_result

    # ------------------------------------------------------------------ run
    @on(Button.Pressed, "#start")
    def action_start(self) -> None:
        from ..errors import WorkbenchError
        from ..gripper import get

        if self._calibrating():
            self.notify("a calibration is running (Escape cancels it)", severity="warning")
            return
        method = self.query_one("#method", Select).value
        if not isinstance(method, str):
            self.notify("no method keeps a calibration in the gripper", severity="error")
            return
        try:
            g = get(self.query_one("#gripper", Select).value)
        except WorkbenchError as exc:
            self.notify(str(exc), severity="error")
            return
        dataset = self.query_one("#dataset", Select).value
        self.result = None
        self._buttons(True, False)
        self.query_one("#progress", ProgressBar).update(total=None, progress=0)
        self.query_one("#status", Static).update(f"calibrating {method} for {g.name} …")
        self._calibrate(method, g, None if dataset == ALL_DATASETS else dataset,
                        self.query_one("#fast", Checkbox).value)

    @on(Button.Pressed, "#cancel")
    def action_cancel(self) -> None:
        for w in self.workers:
            if w.group == "calibrate" and not w.is_finished:
                w.cancel()
                self.query_one("#status", Static).update("cancelling …")

    @thread_worker("calibrate")
    def _calibrate(self, method: str, g, dataset, fast: bool) -> None:
        from ..calibrate import calibrate
        from ..progress import Cancelled

        try:
            result = calibrate(method, g, dataset, progress=worker_progress(self, "calibrate"), fast=fast)
        except Cancelled:
            self.post_message(CalibrationDone(cancelled=True))
        except Exception as exc:  # noqa: BLE001 - shown on the screen
            self.post_message(CalibrationDone(problem=error_text(exc)))
        else:
            self.post_message(CalibrationDone(result))

    def on_work_progress(self, message: WorkProgress) -> None:
        if message.key == "calibrate":
            self.query_one("#progress", ProgressBar).update(total=message.total or None, progress=message.done)
            self.query_one("#status", Static).update(message.text[:50])

    async def on_calibration_done(self, message: CalibrationDone) -> None:
        status = self.query_one("#status", Static)
        self.query_one("#progress", ProgressBar).update(total=1, progress=1 if message.result else 0)
        self._buttons(False, message.result is not None)
        if message.cancelled:
            status.update(Text("cancelled: nothing was written", style="yellow"))
            return
        if message.problem:
            status.update(Text(message.problem, style="red"))
            self.notify(message.problem, severity="error", timeout=8)
            return
        r = self.result = message.result
        status.update(f"done in {r.seconds:.1f} s on {r.n_objects} objects · accept (ctrl+s) or discard")
        await self._show(r)

    async def _show(self, r) -> None:
        from ..gripper import get

        box = self.query_one("#curve-box", Vertical)
        # the old curve must be gone before its replacement (same id) is mounted: a removal not awaited is
        # still pending then, and the mount fails with DuplicateIds
        await box.remove_children()
        report = r.report or {}
        curves = report.get("best_rmse_by_diameter_n")
        if isinstance(curves, list):
            curves = {"rmse": curves}
        if report.get("diameter_mm") and isinstance(curves, dict) and curves:
            from textual_plotext import PlotextPlot

            from ..plots import draw_rmse_curve, rmse_curve_legend

            plot = PlotextPlot(id="curve")
            await box.mount(plot)
            porous_mm = get(r.gripper).porous_diameter_mm
            await box.mount(Static(Text.from_markup(rmse_curve_legend(curves, porous_mm)), id="curve-legend"))
            best = report.get("best") if isinstance(report.get("best"), dict) else None
            draw_rmse_curve(plot.plt, report["diameter_mm"], curves, best, porous_mm, title="best RMSE over diameter")
        else:
            await box.mount(Static("this method reports no RMSE-over-diameter curve", id="curve-empty"))
        self.query_one("#summary", Static).update(
            Text(f"{r.method} for {r.gripper}\n{r.n_objects} objects\n\n", style="bold") + Text(state_summary(r.state)))

    # ------------------------------------------------------------------ accept / discard
    @on(Button.Pressed, "#accept")
    def action_accept(self) -> None:
        from ..calibrate import accept
        from ..errors import WorkbenchError

        if self.result is None:
            self.notify("nothing to accept: run a calibration first", severity="warning")
            return
        try:
            path = accept(self.result)
        except (WorkbenchError, OSError) as exc:
            self.notify(error_text(exc), severity="error")
            return
        self.notify(f"calibration of {self.result.method} written to {path}")
        self.query_one("#status", Static).update(Text(f"accepted: {path}", style="green"))
        self.result = None
        self._buttons(False, False)

    @on(Button.Pressed, "#discard")
    def action_discard(self) -> None:
        if self.result is None:
            return
        self.result = None
        self._buttons(False, False)
        self.query_one("#status", Static).update("discarded: the gripper is unchanged")
