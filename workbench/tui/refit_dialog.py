"""The refit prompt: "N new results since the last fit — refit?", with each followed method's leave-one-out
record before, and after the refit (every calibrated method and its interval refitted from the store, as
`workbench calibrate --all` does, then leave-one-out measured again, as `validate --save-intervals`).

The refit runs in a thread worker of the app, not of the dialog: hiding the dialog leaves it running (the app
tells when it is done), Escape while it runs cancels it, and nothing is written until it has finished.
`offer_refit` is the one call a screen makes after results were saved.
"""

from __future__ import annotations

import weakref
from pathlib import Path

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Button, ProgressBar, Static

from .common import WorkProgress, background_job, error_text, worker_progress

# the search and folds of the refit (`calibrate --all`'s defaults); tests make them small
REFIT_OPTIONS = {"fast": False, "folds": 5}
MAX_NAMES = 6


class RefitOffers:
    """What the operator already declined, per gripper: asked again only when more results came in."""

    def __init__(self):
        self.declined: dict[str, int] = {}

    def should_offer(self, gripper: str, n_new: int) -> bool:
        return n_new > self.declined.get(gripper, 0)

    def decline(self, gripper: str, n_new: int) -> None:
        self.declined[gripper] = n_new


_offers: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # app -> RefitOffers


def offers_of(app) -> RefitOffers:
    if app not in _offers:
        _offers[app] = RefitOffers()
    return _offers[app]


def prompt_text(new, loo_methods: list[str], records: dict) -> str:
    """The question and the leave-one-out record it would change."""
    names = ", ".join(new.objects[:MAX_NAMES]) + (" …" if len(new.objects) > MAX_NAMES else "")
    since = (new.last_fit or "")[:16].replace("T", " ")
    lines = [f"{new.n_new} new result{'s' if new.n_new != 1 else ''} since the last fit ({since} UTC) for "
             f"{new.gripper} — refit?", f"  {names}", "",
             f"Refits {', '.join(new.stale)} and {'their intervals' if len(new.stale) > 1 else 'its interval'} on all "
             f"{new.n_now} objects, then measures "
             "leave-one-out again for " + ", ".join(loo_methods) + "."]
    for name in loo_methods:
        r = records.get(name)
        lines.append(f"  {name}{' ★' if r and r.recommended else ''} before: "
                     + (r.summary() if r else "no leave-one-out record stored"))
    return "\n".join(lines)


def after_text(outcome) -> str:
    """Before → after per method: leave-one-out where it was measured again, else the K-fold RMSE."""
    lines = []
    for name, a in outcome.after.items():
        b = outcome.before.get(name)
        lines.append(f"{name}{' ★' if a.recommended else ''} leave-one-out: (objects) RMSE, g/t/r grasp/test/reject")
        lines.append(f"  before: {b.summary() if b else 'no stored record'}")
        lines.append(f"  after:  {a.summary()}")
    for r in outcome.refits:
        if r.calibration.method in outcome.after:
            continue
        before = "–" if r.cv_rmse_before_n is None else f"{r.cv_rmse_before_n:.1f} N"
        after = "–" if r.cv_rmse_n is None else f"{r.cv_rmse_n:.1f} N"
        lines.append(f"{r.calibration.method}: {r.n_before or '?'} → {r.calibration.n_objects} objects, "
                     f"K-fold RMSE {before} → {after}")
    return "\n".join(lines)


class RefitDialog(ModalScreen[None]):
    """y refits, n / Escape declines (or cancels a refit under way), h hides the dialog while it runs."""

    DEFAULT_CSS = """
    RefitDialog #refit-scroll { height: auto; max-height: 14; }
    """
    BINDINGS = [
        Binding("y", "refit", "Refit", id="refit.yes"),
        Binding("n,escape", "later", "Later", id="refit.no"),
        Binding("h", "hide", "Hide", id="refit.hide"),
    ]

    def __init__(self, gripper, new, loo_methods: list[str], records: dict):
        super().__init__(classes="dialog-screen")
        self.gripper, self.new, self.loo_methods, self.records = gripper, new, loo_methods, records
        self.worker = None
        self.outcome = None

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog", id="refit-box"):
            with VerticalScroll(id="refit-scroll"):  # nine methods' before → after outgrow 24 rows
                yield Static(prompt_text(self.new, self.loo_methods, self.records), classes="dialog-text",
                             id="refit-text")
            yield ProgressBar(total=1, id="refit-progress", show_eta=False)
            yield Static("", id="refit-status")
            with Horizontal(classes="dialog-buttons"):
                yield Button("Refit (y)", id="refit-yes", variant="primary", compact=True)
                yield Button("Later (n)", id="refit-no", compact=True)
                yield Button("Hide (h)", id="refit-hide", compact=True, disabled=True)

    def on_mount(self) -> None:
        self.query_one("#refit-progress", ProgressBar).display = False
        self.query_one("#refit-yes", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        {"refit-yes": self.action_refit, "refit-no": self.action_later, "refit-hide": self.action_hide}[
            event.button.id]()

    def running(self) -> bool:
        return self.worker is not None and not self.worker.is_finished

    def action_refit(self) -> None:
        if self.running() or self.outcome is not None:
            return
        self.query_one("#refit-yes", Button).disabled = True
        self.query_one("#refit-hide", Button).disabled = False
        self.query_one("#refit-no", Button).label = "Cancel (esc)"
        bar = self.query_one("#refit-progress", ProgressBar)
        bar.display = True
        bar.update(total=None, progress=0)
        self.query_one("#refit-status", Static).update("refitting …")
        self.worker = self.app.run_worker(self._refit, thread=True, group="refit", exit_on_error=False)

    def action_later(self) -> None:
        if self.running():
            self.worker.cancel()
            self.query_one("#refit-status", Static).update("cancelling …")
            return
        if self.outcome is None:
            offers_of(self.app).decline(self.gripper.name, self.new.n_new)
        self.dismiss(None)

    def action_hide(self) -> None:
        if self.running():
            self.app.notify("the refit goes on in the background: you are told when it is done", timeout=4)
            self.dismiss(None)

    def _refit(self) -> None:
        """Worker: compute everything, then write it in one go; cancelled before that, nothing is written."""
        from .. import refit
        from ..progress import Cancelled

        with background_job():
            try:
                outcome = refit.refit(self.gripper, progress=worker_progress(self, "refit"),
                                      loo_methods=self.loo_methods, **REFIT_OPTIONS)
                path = refit.accept(outcome)
            except Cancelled:
                self.app.call_from_thread(self._done, None, None, None)
            except Exception as exc:  # noqa: BLE001 - shown in the dialog and as a notification
                self.app.call_from_thread(self._done, None, None, error_text(exc))
            else:
                self.app.call_from_thread(self._done, outcome, str(path), None)

    def on_work_progress(self, message: WorkProgress) -> None:
        if message.key == "refit":
            self.query_one("#refit-progress", ProgressBar).update(total=message.total or None,
                                                                  progress=message.done)
            self.query_one("#refit-status", Static).update(message.text[:70])

    def _done(self, outcome, path, problem) -> None:
        # the refit has ended here, though its worker finishes a moment later: a key pressed meanwhile (n to close)
        # would otherwise find it running and cancel it again instead
        self.worker = None
        shown = self.is_attached
        if outcome is None:
            text = Text(problem, style="red") if problem else Text("cancelled: nothing was written", style="yellow")
            if not shown:
                self.app.notify(f"refit: {text.plain}", severity="error" if problem else "warning", timeout=8)
                return
            self.query_one("#refit-status", Static).update(text)
            self.query_one("#refit-yes", Button).disabled = bool(problem)
            self.query_one("#refit-no", Button).label = "Later (n)"
            self.query_one("#refit-hide", Button).disabled = True
            self.query_one("#refit-progress", ProgressBar).display = False
            return
        self.outcome = outcome
        offers_of(self.app).declined.pop(self.gripper.name, None)
        summary = after_text(outcome)
        self.app.notify(f"refit of {self.gripper.name} written ({outcome.seconds:.0f} s): "
                        + (summary.splitlines()[0] if summary else ""), timeout=8)
        if not shown:
            return
        n = self.new.n_new
        self.query_one("#refit-text", Static).update(f"{n} new result{'s' if n != 1 else ''} learned, written to "
                                                     f"{Path(path).name}\n\n{summary}")
        self.query_one("#refit-progress", ProgressBar).update(total=1, progress=1)
        self.query_one("#refit-status", Static).update(Text(f"done in {outcome.seconds:.1f} s", style="green"))
        self.query_one("#refit-hide", Button).disabled = True
        self.query_one("#refit-yes", Button).disabled = True
        self.query_one("#refit-no", Button).label = "Close (n)"


def _ask(app, dialog: RefitDialog) -> None:
    """On the app's thread: one prompt at a time, and none the operator declined for as many results."""
    if any(isinstance(s, RefitDialog) for s in app.screen_stack):
        return
    if offers_of(app).should_offer(dialog.gripper.name, dialog.new.n_new):
        app.push_screen(dialog)


def offer_refit(app, gripper_name: str) -> None:
    """After results were saved: count the gripper's new results in a worker and, when there are some the
    operator has not declined (and no refit is under way), ask."""
    if any(w.group in ("refit", "refit-check") and not w.is_finished for w in app.workers):
        return

    def look() -> None:
        from .. import gripper as gripper_mod, refit

        with background_job():
            try:
                g = gripper_mod.get(gripper_name)
                new = refit.new_results(g)
                loo = refit.loo_methods_for(g)
                records = refit.stored_records(g, loo)
            except Exception as exc:  # noqa: BLE001 - a prompt that cannot be made is not the operator's error
                app.call_from_thread(app.notify, f"refit check: {error_text(exc)}", severity="warning")
                return
        if new.n_new:
            app.call_from_thread(_ask, app, RefitDialog(g, new, loo, records))

    app.run_worker(look, thread=True, group="refit-check", exit_on_error=False)
