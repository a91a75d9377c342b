"""Heavy modules imported on first use, not when the plugin that uses them is loaded.

Every `workbench` command loads every plugin (to know its methods and commands); `scipy.ndimage` alone is about
half a second of that start-up on this machine, paid by `workbench results add` as much as by a prediction. A
module-level `ndimage = lazy.module("scipy.ndimage")` reads like the import it replaces and imports on the first
attribute looked up (`ndimage.label(...)`), once, under Python's import lock.
"""

from __future__ import annotations

import importlib


class _LazyModule:
    __slots__ = ("_name", "_module")

    def __init__(self, name: str):
        self._name = name
        self._module = None

    def __getattr__(self, attr: str):
        if self._module is None:
            self._module = importlib.import_module(self._name)
        return getattr(self._module, attr)

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r}{'' if self._module is None else ' (imported)'}>"


def module(name: str):
    """A stand-in for `import name` that imports on first use."""
    return _LazyModule(name)


def function(module_name: str, name: str):
    """A stand-in for `from module_name import name` (a function) that imports on the first call."""
    mod = _LazyModule(module_name)

    def call(*args, **kwargs):
        return getattr(mod, name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    call.__doc__ = f"{module_name}.{name}, imported on the first call."
    return call
