"""The results store as the screens use it: one short-lived connection per call, so workers on other threads
never share one, and a store that cannot be opened is a message rather than a crash."""

from __future__ import annotations

import contextlib
from typing import Iterator


@contextlib.contextmanager
def opened() -> Iterator:
    from .. import store as store_mod

    s = store_mod.open_store()
    try:
        yield s
    finally:
        s.close()


def object_choices() -> list[tuple[str, tuple[str, str]]]:
    """("dataset/object", (dataset, object)) of every object in the store, for a Select."""
    with opened() as s:
        return [(f"{d.name}/{o.name}", (d.name, o.name)) for d in s.list_datasets() for o in s.list_objects(d.name)]


def saved_attempts(dataset: str, object_name: str, gripper: str) -> list:
    """The stored attempts of an object with a gripper, oldest first, as the Register screen's rows."""
    from .models.draft import Attempt

    with opened() as s:
        return [Attempt(r.dp_bar, r.force_n, r.id, r.timestamp or "", r.operator or "", r.dp_reached_bar)
                for r in s.attempts(object_name, gripper, dataset=dataset)]


def dataset_names() -> tuple[list[str], str | None]:
    """Names of the datasets in the store, and a problem message if it could not be read."""
    from ..errors import WorkbenchError

    try:
        with opened() as s:
            return [d.name for d in s.list_datasets()], None
    except (WorkbenchError, OSError) as exc:
        return [], str(exc)
