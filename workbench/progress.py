"""Progress callbacks: core functions take `progress(done, total, message)`; the CLI shows them with rich, the TUI
posts them as messages. Raising `Cancelled` from a callback stops the work cleanly."""

from __future__ import annotations

import contextlib
import sys
from typing import Callable, Iterator

ProgressFn = Callable[[int, int, str], None]


class Cancelled(Exception):
    """Raised by a progress callback to stop long work; the work leaves nothing half-written."""


def null_progress(done: int, total: int, message: str = "") -> None:
    return None


@contextlib.contextmanager
def rich_progress(description: str, enabled: bool | None = None, transient: bool = True) -> Iterator[ProgressFn]:
    """A rich progress bar on stderr when it is a terminal (or when asked); a no-op callback otherwise."""
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        yield null_progress
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[msg]}"), TimeElapsedColumn(),
                  console=Console(stderr=True), transient=transient) as bar:
        task = bar.add_task(description, total=None, msg="")

        def update(done: int, total: int, message: str = "") -> None:
            bar.update(task, completed=done, total=total, msg=message[:60])

        yield update
