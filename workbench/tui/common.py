"""What every screen shares: the frame (top bar, body, footer), parsing and progress messages.

Nothing here imports the heavy core modules at import time: the first screen must draw within 2 s of launch.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from typing import Callable, Iterator

from textual.app import ComposeResult
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Footer, Static

# mode name -> (key, label): the order of the top bar and of the `1`..`5` bindings
MODES = {
    "assess": ("1", "Assess"),
    "register": ("2", "Register"),
    "compare": ("3", "Compare"),
    "calibrate": ("4", "Calibrate"),
    "data": ("5", "Data"),
}


def nav_markup(current: str, gripper_name: str) -> str:
    parts = []
    for mode, (key, label) in MODES.items():
        text = f" {key} {label} "
        if mode == current:
            parts.append(f"[reverse]{text}[/]")
        else:
            parts.append(f"[@click=app.switch_mode('{mode}')]{text}[/]")
    return "".join(parts) + f" [dim]│ gripper[/] [b]{gripper_name}[/]"


class TopBar(Static):
    """One line: the title, the screens (current one reversed) and the active gripper."""

    def __init__(self, mode: str):
        super().__init__("", id="topbar", markup=True)
        self.mode = mode

    def refresh_bar(self) -> None:
        self.update(nav_markup(self.mode, getattr(self.app, "gripper_name", "default")))

    def on_mount(self) -> None:
        self.refresh_bar()


class WorkbenchScreen(Screen):
    """A mode's screen: top bar, `compose_body`, footer with the bindings."""

    MODE = ""

    def compose(self) -> ComposeResult:
        yield TopBar(self.MODE)
        yield from self.compose_body()
        yield Footer()

    def compose_body(self) -> ComposeResult:
        yield from ()

    def on_screen_resume(self) -> None:
        self.query_one(TopBar).refresh_bar()
        self.active_gripper_changed()

    def active_gripper_changed(self) -> None:
        """Called when the screen comes back or the active gripper changes; screens refresh their choices."""

    def reload_grippers(self) -> None:
        """Offer every gripper again in this screen's gripper choice, following the active gripper."""
        from .widgets.gripper_select import GripperSelect

        for select in self.query(GripperSelect):
            problem = select.reload(self.app.gripper_name)
            if problem:
                self.notify(problem, severity="error", title="grippers")


# ----------------------------------------------------------------------------- parsing and formatting


def parse_float(text: str, what: str, low: float | None = None, high: float | None = None,
                low_open: bool = True) -> float:
    """A finite number from a text field, or ValueError with a message an operator can act on."""
    try:
        value = float(text.strip().replace(",", "."))
    except ValueError:
        raise ValueError(f"{what}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{what} must be {'>' if low_open else '≥'} {low:g}")
    if high is not None and value > high:
        raise ValueError(f"{what} must be ≤ {high:g}")
    return value


def fmt(value, spec: str = ".3f", none: str = "–") -> str:
    if value is None:
        return none
    if isinstance(value, bool):
        return "yes" if value else "no"
    try:
        if isinstance(value, float) and not math.isfinite(value):
            return none
        return format(value, spec)
    except (TypeError, ValueError):
        return str(value)


def pct(value) -> str:
    return fmt(None if value is None else 100.0 * value, ".1f") + ("%" if value is not None else "")


# ----------------------------------------------------------------------------- background jobs

_jobs: set = set()
_jobs_lock = threading.Lock()


@contextlib.contextmanager
def background_job() -> Iterator[None]:
    """Wrap the body of a thread worker: the app knows at exit whether work is still running (a thread cannot be
    stopped from outside, and a fit or a dataset build may run for minutes)."""
    token = object()
    with _jobs_lock:
        _jobs.add(token)
    try:
        yield
    finally:
        with _jobs_lock:
            _jobs.discard(token)


def busy_jobs() -> int:
    with _jobs_lock:
        return len(_jobs)


QUICK_GROUPS: set[str] = set()  # worker groups quitting may stop without asking (see `thread_worker`)


def thread_worker(group: str, exclusive: bool = False, ask_before_quit: bool = True):
    """`@work(thread=True)` for the screens' long jobs: counted as a background job while it runs, and its
    errors are the job's to report (each body catches and posts them), never the app's crash.
    `ask_before_quit=False`: a job whose loss costs nothing (redone in seconds on demand), so quitting while it
    runs does not ask."""
    import functools

    from textual import work

    if not ask_before_quit:
        QUICK_GROUPS.add(group)

    def decorate(fn):
        @functools.wraps(fn)
        def body(*args, **kwargs):
            with background_job():
                return fn(*args, **kwargs)

        return work(thread=True, group=group, exclusive=exclusive, exit_on_error=False)(body)

    return decorate


# ----------------------------------------------------------------------------- progress from workers


class WorkProgress(Message):
    """A worker's progress, posted to the screen that started it (`key` says which job)."""

    def __init__(self, key: str, done: int, total: int, text: str):
        super().__init__()
        self.key, self.done, self.total, self.text = key, done, total, text


def worker_progress(target, key: str, min_interval_s: float = 0.05) -> Callable[[int, int, str], None]:
    """A core `progress(done, total, message)` callback for the current thread worker: it posts WorkProgress to
    `target` (at most every `min_interval_s`, but always a step of 1 % or more and the last one) and raises
    Cancelled once the worker is cancelled, which is how the core's long jobs stop cleanly."""
    from textual.worker import get_current_worker

    from ..progress import Cancelled

    worker = get_current_worker()
    last = [0.0, None]  # when the last step was posted, and its `done`

    def progress(done: int, total: int, message: str = "") -> None:
        if worker.is_cancelled:
            raise Cancelled("cancelled")
        now = time.monotonic()
        # a step of at least 1 % is always shown: dropped, it could stand for the whole of a long next step
        stepped = last[1] is None or done - last[1] >= max(1, (total or 0) // 100)
        if now - last[0] >= min_interval_s or stepped or (total and done >= total):
            last[0], last[1] = now, done
            target.post_message(WorkProgress(key, done, total, message))

    return progress


def error_text(exc: BaseException) -> str:
    from ..errors import WorkbenchError

    return str(exc) if isinstance(exc, WorkbenchError) else f"{type(exc).__name__}: {exc}"
