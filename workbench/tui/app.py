"""The terminal workbench: one screen per task (a Textual mode each), switched with 1-5, help on `?`.

Screens are imported when first shown, and the core's heavy modules only inside workers, so the first screen
draws quickly even over a slow SSH link.
"""

from __future__ import annotations

from typing import Iterable

from textual.app import App, SystemCommand
from textual.binding import Binding
from textual.screen import Screen

from .common import MODES as NAV


def _screen(module: str, cls: str):
    def make() -> Screen:
        import importlib

        return getattr(importlib.import_module(f"workbench.tui.{module}"), cls)()

    return make


def _start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker while sys.stderr is still the real one. Inside the app Textual
    replaces sys.stderr with a capture whose fileno() is -1, and a method that starts worker processes (the
    executor) would then fail with "bad value(s) in fds_to_keep" when the tracker is first started."""
    try:
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
    except Exception:  # noqa: BLE001 - without a tracker only process-parallel methods are affected
        pass


def _no_wait_executor():
    """The loop's default executor (where Textual runs thread workers), whose shutdown does not wait for running
    jobs, so leaving the app never waits for a fit to finish (see `WorkbenchApp.run`)."""
    from concurrent.futures import ThreadPoolExecutor

    class NoWait(ThreadPoolExecutor):
        def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
            super().shutdown(wait=False, cancel_futures=True)

    # enough threads that a new part's methods never queue behind the abandoned ones of the last part (a thread
    # cannot be stopped: a method given up on runs to its end in the background)
    return NoWait(max_workers=32, thread_name_prefix="workbench-job")


class WorkbenchApp(App):
    TITLE = "Grip Workbench"
    CSS_PATH = "app.tcss"
    MODES = {
        "assess": _screen("assess", "AssessScreen"),
        "register": _screen("register", "RegisterScreen"),
        "compare": _screen("compare", "CompareScreen"),
        "calibrate": _screen("calibrate", "CalibrateScreen"),
        "data": _screen("datasets", "DataScreen"),
    }
    BINDINGS = [
        # ctrl+q only: a plain letter would quit whenever a path typed outside a text field reached the screen
        Binding("ctrl+q", "quit", "Quit", priority=True, id="app.quit"),
        Binding("f1,question_mark", "help", "Help", id="app.help"),  # f1 first: the footer shows it on every screen
        Binding("f6", "history", "History", tooltip="History: every assessment on record", show=False,
                id="app.history"),
        *[Binding(key, f"switch_mode('{mode}')", label, show=False, id=f"app.mode-{mode}")
          for mode, (key, label) in NAV.items()],
    ]

    def __init__(self, file: str | None = None, gripper_name: str | None = None, units: str = "mm"):
        super().__init__()
        _start_resource_tracker()
        self.file, self.units = file, units  # the part to assess first, and its file's units
        from ..workspace import settings

        # the gripper given on the command line, else the one last made active here, else `default`
        self.gripper_name = gripper_name or settings().get("tui.gripper") or "default"
        self.assessed_path: str | None = None  # the part last loaded on the assess screen

    def on_load(self) -> None:
        import asyncio

        asyncio.get_running_loop().set_default_executor(_no_wait_executor())

    def on_mount(self) -> None:
        from ..errors import WorkbenchError
        from ..gripper import get

        try:
            get(self.gripper_name)
        except WorkbenchError as exc:
            self.notify(f"{exc}; using 'default'", severity="error", timeout=8)
            self.gripper_name = "default"
        self.switch_mode("assess")

    def run(self, *args, **kwargs):
        """Run until quit. Work still running in background threads then is abandoned at once: those threads
        cannot be interrupted, the interpreter would wait for them (a first fit can take minutes), and every
        write of the core is atomic, so stopping the process leaves nothing half-written."""
        import os
        import sys

        from .common import busy_jobs

        result = super().run(*args, **kwargs)
        n = busy_jobs()
        if n:
            print(f"workbench: stopped {n} background job{'s' if n > 1 else ''}", file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(self.return_code or 0)
        return result

    # ------------------------------------------------------------------ quitting
    async def action_quit(self) -> None:
        """Quit at once when nothing would be lost; else ask first (save and quit, quit anyway, or stay)."""
        from .dialogs import QuitDialog

        if isinstance(self.screen, QuitDialog):
            return  # already asking
        unsaved = self._unsaved_work()
        jobs = self._long_jobs()
        if not unsaved and not jobs:
            self.exit()
            return
        lines = [text for _, text, _ in unsaved]
        if jobs:
            lines.append("Still running (stopped if you quit): " + ", ".join(jobs) + ".")
        savable = bool(unsaved) and all(can_save for _, _, can_save in unsaved)

        async def answer(choice: str | None) -> None:
            if choice == "save":
                for screen, _, _ in unsaved:
                    problem = await screen.save_unsaved_work()  # written in the screen's worker
                    if problem:
                        self.notify(f"not saved, not quitting: {problem}", severity="error", timeout=10)
                        return
                self.exit()
            elif choice == "discard":
                self.exit()

        self.push_screen(QuitDialog(lines, savable, bool(unsaved)), answer)

    def _mode_screens(self) -> list[Screen]:
        """Every screen made so far, of every mode (a mode's screen is made when first shown)."""
        seen: list[Screen] = []
        for mode in [*self.MODES, None]:  # None: the current mode's
            try:
                stack = self.get_screen_stack(mode)
            except KeyError:  # a mode whose screen was never shown
                continue
            for screen in stack:
                if screen not in seen:
                    seen.append(screen)
        return seen

    def _unsaved_work(self) -> list[tuple[Screen, str, bool]]:
        """(screen, what is unsaved, whether it can be saved from here) of each screen holding unsaved work; a
        screen tells by an `unsaved_work()` method returning None or (text, can_save), and saves with
        `async save_unsaved_work()` returning None or the problem."""
        out = []
        for screen in self._mode_screens():
            ask = getattr(screen, "unsaved_work", None)
            found = ask() if callable(ask) else None
            if found:
                out.append((screen, found[0], found[1]))
        return out

    def _long_jobs(self) -> list[str]:
        """The screens' background jobs still running that quitting would stop, as "<screen> <group>"; an
        assessment (redone in seconds from the part's path) and an object's grid preview are not counted."""
        from textual.worker import WorkerState

        from .common import QUICK_GROUPS, WorkbenchScreen

        jobs = []
        for worker in self.workers:
            if worker.state not in (WorkerState.PENDING, WorkerState.RUNNING) or worker.group in QUICK_GROUPS:
                continue
            node = worker.node
            if isinstance(node, WorkbenchScreen):
                label = NAV.get(node.MODE, ("", node.MODE))[1]
                job = f"{worker.group} ({label} screen)"
                if job not in jobs:
                    jobs.append(job)
        return jobs

    # ------------------------------------------------------------------ actions
    def action_help(self) -> None:
        from .help import HelpScreen

        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen())

    def action_history(self) -> None:
        from .history import HistoryScreen

        if not isinstance(self.screen, HistoryScreen):
            self.push_screen(HistoryScreen())

    def reopen_assessment(self, found: dict) -> None:
        """A past assessment from the History screen, assessed again on the Assess screen."""
        self.switch_mode("assess")
        self.call_after_refresh(lambda: self.screen.reopen(found))

    def set_active_gripper(self, name: str) -> None:
        from ..workspace import save_setting

        self.gripper_name = name
        save_setting("tui.gripper", name)  # the next session starts with it
        self.notify(f"active gripper: {name}", timeout=3)
        from .common import WorkbenchScreen

        if isinstance(self.screen, WorkbenchScreen):  # the other screens refresh when they come back
            self.screen.on_screen_resume()

    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        for mode, (key, label) in NAV.items():
            yield SystemCommand(f"Go to {label}", f"Switch to the {label} screen (key {key})",
                                lambda mode=mode: self.switch_mode(mode))
        yield SystemCommand("Help", "Every key binding of every screen (?)", self.action_help)
        yield SystemCommand("History", "Every assessment on record; reopen one or write its report (F6)",
                            self.action_history)
        yield SystemCommand("Open a part", "Browse for a part file and assess it (ctrl+o)", self._open_part)
        yield SystemCommand("Build the paper's training dataset", "Datasets screen: build paper-training",
                            self._build_paper)

    def _open_part(self) -> None:
        self.switch_mode("assess")
        self.call_after_refresh(lambda: self.screen.action_browse())

    def _build_paper(self) -> None:
        self.switch_mode("data")
        self.call_after_refresh(lambda: self.screen.action_build())
