"""The layering of the code, read from every import statement (function-local ones included):

    plugins (workbench_*)  ->  core services (workbench/*)  <-  CLI (workbench/cli), TUI (workbench/tui)

The core never imports a plugin, the CLI or the TUI, and its modules import each other without cycles.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
UI = ("workbench.cli", "workbench.tui", "workbench.__main__")
# known cycles, each to be broken by its owner: none now (history <-> report went with workbench/recorder.py)
KNOWN_CYCLES: list[set] = []


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, name: str) -> set[str]:
    """Every module `path` (module `name`) imports, by absolute name, at any depth of its code."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)  # `from . import cache` imports workbench.cache
    return found


def graph() -> dict[str, set[str]]:
    modules = {_module(p): p for p in (ROOT / "workbench").rglob("*.py")}
    return {m: {d for d in imports_of(p, m) if d != m} for m, p in modules.items()}


def core(g) -> set[str]:
    return {m for m in g if not m.startswith(UI)}


def test_the_core_never_imports_a_plugin_the_cli_or_the_tui():
    g = graph()
    offenders = {m: sorted(d for d in g[m] if d.split(".")[0].startswith("workbench_") or d.startswith(UI)
                           or d.split(".")[0] == "plugins")
                 for m in core(g)}
    assert {m: d for m, d in offenders.items() if d} == {}


def cycles(g, nodes: set[str]) -> list[set[str]]:
    """Strongly connected components of more than one module (Tarjan), among `nodes`."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v] & nodes:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def test_core_modules_import_each_other_without_cycles():
    g = graph()
    assert [c for c in cycles(g, core(g)) if c not in KNOWN_CYCLES] == []


def test_the_cycle_finder_finds_a_cycle_through_a_function_local_import(tmp_path):
    """The check above would pass on a blind graph: builders -> geometry -> builders must be seen."""
    a = tmp_path / "a.py"
    a.write_text("from .grid import X\n\ndef f():\n    from . import b\n")
    g = {"w.a": imports_of(a, "w.a"), "w.b": {"w.a"}, "w.grid": set()}
    assert "w.b" in g["w.a"] and "w.grid" in g["w.a"]
    assert cycles(g, set(g)) == [{"w.a", "w.b"}]
