"""The results store as the screens use it: one short-lived connection per call, so workers on other threads
never share one, and a store that cannot be opened is a message rather than a crash."""

from __future__ import annotations

import contextlib
from typing import Iterator


@contextlib.contextmanager
def opened() -> Iterator:
    from .. import store as store_mod

    s = store_mod.open_store() if hasattr(store_mod, "open_store") else store_mod.Store()
    try:
        yield s
    finally:
        close = getattr(s, "close", None)
        if close:
            close()


def dataset_names() -> tuple[list[str], str | None]:
    """Names of the datasets in the store, and a problem message if it could not be read."""
    from ..errors import WorkbenchError

    try:
        with opened() as s:
            return [_name(d) for d in s.list_datasets()], None
    except ImportError:
        return [], "the results store is not available"
    except (WorkbenchError, OSError) as exc:
        return [], str(exc)


def _name(item) -> str:
    if isinstance(item, str):
        return item
    if isinstance(item, dict):
        return item["name"]
    return getattr(item, "name")


def field(item, key: str, default=None):
    """A field of a store row, whether it is a dict, a sqlite Row or an object."""
    if isinstance(item, dict):
        return item.get(key, default)
    try:
        return item[key]
    except (KeyError, IndexError, TypeError):
        return getattr(item, key, default)
