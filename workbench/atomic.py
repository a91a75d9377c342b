"""Atomic file writes for the workspace: a reader, a killed process or a second writer never sees half a file."""

from __future__ import annotations

import os
import threading
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path beside `path` to write; on success it is renamed onto `path` in one step.

    The name is unique per process and thread: two threads building the same cache entry at once (the TUI runs
    every method in its own thread, and `ensemble` fits `cpd` too) would otherwise rename each other's file away.
    It ends in `.tmp`, which `workbench doctor` removes if a killed process left one. Write through an open file
    (`open(tmp, "wb")`), since numpy's savez appends `.npz` to a bare name."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        yield tmp
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
