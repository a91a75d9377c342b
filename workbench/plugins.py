"""The plugin manager: built-in and third-party plugins load alike, from the `workbench` entry-point group."""

from __future__ import annotations

import os
import threading

import pluggy

from . import hookspecs
from .errors import WorkbenchError

# Core modules that implement hooks themselves (readers and grid builders are part of the core).
CORE_PLUGINS = ("workbench.readers", "workbench.builders")

_lock = threading.Lock()
_manager: "Manager | None" = None


def _new_lock() -> None:
    global _lock
    _lock = threading.Lock()  # a worker forked while another thread held it (workbench.budget) starts with its own


os.register_at_fork(after_in_child=_new_lock)


class Manager:
    def __init__(self, load_entrypoints: bool = True):
        import importlib

        self.pm = pluggy.PluginManager("workbench")
        self.pm.add_hookspecs(hookspecs)
        for name in CORE_PLUGINS:
            self.pm.register(importlib.import_module(name), name=name)
        if load_entrypoints:
            self.pm.load_setuptools_entrypoints("workbench")
        self.pm.check_pending()  # a misspelt hook name fails loudly
        self._cache: dict[str, dict] = {}

    def register(self, plugin, name: str | None = None) -> None:
        self.pm.register(plugin, name=name)
        self.pm.check_pending()
        self._cache.clear()

    def unregister(self, plugin) -> None:
        self.pm.unregister(plugin)
        self._cache.clear()

    def _collect(self, hook: str, arity: int, unique: bool = False) -> dict:
        """What every plugin registered through `hook`, name -> object. Each implementation is called on its own
        (in pluggy's order) so a name registered twice can be traced to both plugins; with `unique` that fails
        loudly instead of the later one silently replacing the other."""
        if hook in self._cache:
            return self._cache[hook]
        found: dict = {}
        owner: dict = {}
        # pluggy's own call order, the last registered first (a name an earlier plugin repeats is the earlier's)
        for impl in reversed(getattr(self.pm.hook, hook).get_hookimpls()):
            plugin = _plugin_label(impl)

            def register(*args, plugin=plugin):
                if arity == 1:
                    (obj,) = args
                    key = getattr(obj, "name", None)
                    if not key:
                        raise WorkbenchError(f"{hook}: {obj!r} from plugin {plugin} has no name")
                else:
                    key, obj = args
                if unique and key in found and found[key] is not obj:
                    raise WorkbenchError(f"method name {key!r} is registered by two plugins: {plugin} and "
                                         f"{owner[key]} (uninstall one, or rename its method)")
                found[key], owner[key] = obj, plugin

            impl.function(register=register)
        self._cache[hook] = found
        return found

    def methods(self) -> dict:
        """name -> Method class, in listing order (`Method.order`, then name)."""
        found = self._collect("workbench_register_methods", 1, unique=True)
        return dict(sorted(found.items(), key=lambda kv: (getattr(kv[1], "order", 50), kv[0])))

    def formats(self) -> dict:
        return self._collect("workbench_register_formats", 2)

    def shapes(self) -> dict:
        return self._collect("workbench_register_shapes", 2)

    def grid_builders(self) -> dict:
        return self._collect("workbench_register_grid_builders", 2)

    def plugin_names(self) -> list[str]:
        return sorted(n for n, _ in self.pm.list_name_plugin())


def _plugin_label(impl) -> str:
    module = getattr(impl.plugin, "__name__", "")
    return impl.plugin_name if module in ("", impl.plugin_name) else f"{impl.plugin_name} ({module})"


def get_manager() -> Manager:
    global _manager
    with _lock:
        if _manager is None:
            _manager = Manager()
        return _manager


def reset_manager(manager: Manager | None = None) -> None:
    """For tests: drop the shared manager (or install a given one)."""
    global _manager
    with _lock:
        _manager = manager
