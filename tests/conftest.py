"""Shared fixtures: every test session works in its own throw-away workspace."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="session", autouse=True)
def _workspace(tmp_path_factory):
    home = tmp_path_factory.mktemp("workbench-home")
    os.environ["WORKBENCH_HOME"] = str(home)
    yield home


@pytest.fixture
def fresh_home(tmp_path, monkeypatch):
    """A workspace of its own for one test."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("WORKBENCH_HOME", str(home))
    return home


def run_cli(*args, env=None, input=None, timeout=300):
    """Run the real `workbench` command in a subprocess; returns CompletedProcess with text output."""
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "workbench", *map(str, args)], capture_output=True, text=True,
                          env=e, input=input, timeout=timeout)


def cli_in_process(*args, env=None, input=None, timeout=300):
    """The `workbench` command run in this process (click's CliRunner isolation: its own stdin, stdout, stderr and
    environment), answering like `run_cli`: a CompletedProcess with the exit status and the text of both streams.
    Start-up (imports, plugin discovery, fitted states) is paid once per test session instead of once per call.
    A call whose env extends PYTHONPATH (a plugin 'installed' for that call, see `install_plugin`) gets those
    folders on sys.path and a plugin manager of its own that discovers their entry points, as a new process would;
    afterwards the folders, their modules, the manager and any command they added are gone again."""
    import importlib

    from workbench import cli as wb_cli, plugins

    argv = [str(a) for a in args]
    extra = [p for p in (env or {}).get("PYTHONPATH", "").split(os.pathsep) if p and p not in sys.path]
    saved = (list(sys.path), plugins._manager, dict(wb_cli.cli.commands), set(sys.modules))
    if extra:
        sys.path[:0] = extra
        importlib.invalidate_caches()
        plugins.reset_manager(None)
    try:
        return _invoke(wb_cli, argv, env, input)
    finally:
        if extra:
            sys.path[:] = saved[0]
            plugins.reset_manager(saved[1])
            wb_cli.cli.commands.clear()
            wb_cli.cli.commands.update(saved[2])
            for name in set(sys.modules) - saved[3]:
                if any(str(getattr(sys.modules[name], "__file__", "") or "").startswith(p) for p in extra):
                    del sys.modules[name]
            importlib.invalidate_caches()


# output goes to a pipe: no terminal size unless the call gives one (the test session's own COLUMNS/LINES, e.g.
# from xdist's worker or a Textual test app, would otherwise narrow every table)
_TERMINAL_ENV = {"COLUMNS": None, "LINES": None}


def _invoke(wb_cli, argv, env, input):
    import traceback
    import warnings

    from click.testing import CliRunner

    code = 0
    shown = warnings.showwarning  # main() points it at its one-line printer; the test session keeps its own
    with CliRunner().isolation(input=input, env={**_TERMINAL_ENV, **(env or {})}) as (out, err, _):
        with warnings.catch_warnings():
            # a fresh interpreter's filters: each warning once per place, deprecations hidden
            warnings.simplefilter("default")
            for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
                warnings.simplefilter("ignore", category)
            try:
                wb_cli.main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                if exc.code is not None and not isinstance(exc.code, int):
                    print(exc.code, file=sys.stderr)
            except BaseException:  # noqa: BLE001 - what the interpreter does with an uncaught exception
                traceback.print_exc(file=sys.stderr)
                code = 1
            finally:
                warnings.showwarning = shown
        sys.stdout.flush()
        sys.stderr.flush()
        stdout, stderr = out.getvalue().decode(), err.getvalue().decode()
    return subprocess.CompletedProcess(["workbench", *argv], code, stdout, stderr)


@pytest.fixture
def cli():
    """The `workbench` command, run in-process (see `cli_in_process`); tests of what only a real process shows
    (exit status and stderr of the installed command, interrupts) use `run_cli`."""
    return cli_in_process


@pytest.fixture(scope="session")
def shapes_dir(tmp_path_factory) -> Path:
    """A few simple test parts written as files."""
    import trimesh

    d = tmp_path_factory.mktemp("shapes")
    trimesh.creation.box((200, 200, 10)).export(d / "plate.stl")
    trimesh.creation.box((60, 60, 10)).export(d / "square60.stl")
    return d


def install_plugin(where: Path, module: str, source: str) -> dict:
    """'Install' a plugin as a separate package would be: a module plus a dist-info with a `workbench` entry
    point, on a PYTHONPATH the returned env extends."""
    (where / f"{module}.py").write_text(source)
    dist = where / f"{module}-1.0.dist-info"
    dist.mkdir(exist_ok=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module.replace('_', '-')}\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(f"[workbench]\n{module} = {module}\n")
    return {"PYTHONPATH": str(where) + os.pathsep + os.environ.get("PYTHONPATH", "")}
