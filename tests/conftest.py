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


HANDLED_SPINS = 20
HANDLED_POLL_S = 0.002


def _handled(app, timeout_s: float = 1.0):
    """Until the app and every widget it has mounted have handled every message queued to them and every message
    those posted (each message pump's queue empty and its task back waiting on it, not inside a handler), at most
    `timeout_s`: a key has been handled. Textual's pilot waits for the process's CPU to go quiet instead, at least
    20 ms twice per key, and a whole second twice per key while a worker thread computes (typing a path cost 3 s;
    the suite's keys about a minute of its wall time)."""
    import asyncio

    async def wait():
        loop = asyncio.get_running_loop()
        end, quiet, looks = loop.time() + timeout_s, 0, 0
        while quiet < 2 and loop.time() < end:
            # a key's own messages are handled within a few turns of the loop; past those, a handler waits on a
            # thread or a timer: look again after HANDLED_POLL_S, not at once (a spinning loop takes a core)
            await asyncio.sleep(0 if looks < HANDLED_SPINS else HANDLED_POLL_S)
            looks += 1
            quiet = quiet + 1 if all(_waiting(p) for p in [app, *list(app._registry)]) else 0

    return wait()


def _waiting(pump) -> bool:
    """A Textual message pump with nothing queued and its task waiting for the next message (or not running)."""
    queue, task = pump._message_queue, pump._task
    if queue.values or pump._next_callbacks:
        return False
    return task is None or task.done() or bool(queue.ready_event._waiters)


@pytest.fixture(scope="session", autouse=True)
def _keys_wait_for_their_handling():
    """Pilot's key presses (textual.App._press_keys) wait until each key is handled (`_handled`), not for CPU idle.
    The keys still go through the app as a terminal's do (an events.Key to the app, bindings, the focused widget);
    what a key starts in a worker is waited for by the tests' own `wait_until`."""
    import unicodedata

    from textual import app as textual_app
    from textual import events
    from textual.keys import REPLACED_KEYS, _character_to_key, _get_unicode_name_from_key

    real = textual_app.App._press_keys
    try:  # the message pump's internals `_waiting` reads; another Textual may lack them: then its own press runs
        from textual.message_pump import MessagePump

        probe = MessagePump()
        _waiting(probe)
        probe._next_callbacks  # noqa: B018
    except (AttributeError, TypeError):
        yield
        return

    async def press_keys(self, keys):
        for key in keys:
            if key.startswith("wait:"):
                await real(self, [key])
                continue
            if len(key) == 1 and not key.isalnum():
                key = _character_to_key(key)
            try:
                char = unicodedata.lookup(_get_unicode_name_from_key(REPLACED_KEYS.get(key, key)))
            except KeyError:
                char = key if len(key) == 1 else None
            event = events.Key(key, char)
            event.set_sender(self)
            self.post_message(event)
            await _handled(self)
            await self._animator.wait_until_complete()
            await _handled(self)

    textual_app.App._press_keys = press_keys
    yield
    textual_app.App._press_keys = real


# Worker processes of the core's executor are forked only while this process runs one thread (`LocalExecutor`,
# start="auto"), else spawned, each importing the workbench again: a calibration or a refit took 2-3 x the CPU
# in a test that ran after a CAD read (whose kernel process pool keeps two threads) or after a TUI test (whose
# abandoned jobs run on in the app's thread pool). A CLI process starts with one thread; so does each test here.
JOB_THREADS = "workbench-job"  # workbench.tui.app's thread pool
JOB_JOIN_S = 60.0


@pytest.fixture(autouse=True)
def _jobs_of_the_test_end_with_it():
    """After each test: the TUI's jobs it left running in the background have ended (their CPU is the test's,
    not the next test's, and no thread of theirs turns the next test's worker processes from forked to spawned)."""
    import threading

    yield
    for t in threading.enumerate():
        if t.name.startswith(JOB_THREADS):
            t.join(JOB_JOIN_S)


@pytest.fixture(scope="module", autouse=True)
def _process_pools_end_with_the_module():
    """After each test module: the CAD kernel's process (kept for the process's life, loaded once) is stopped, its
    pool's threads with it, so a module reading CAD files keeps it warm from test to test; and Dask's offload
    thread (made on first use, kept for good) is replaced by an unstarted one."""
    import sys

    yield
    kernel = sys.modules.get("workbench.cadkernel")
    pool = getattr(kernel, "_pool", None)
    if pool is not None:
        kernel.drop(kill=False)
        pool.shutdown(wait=True)
    dask_utils = sys.modules.get("distributed.utils")
    offload = getattr(dask_utils, "_offload_executor", None)
    if offload is not None and getattr(offload, "_threads", None):
        from concurrent.futures import ThreadPoolExecutor

        offload.shutdown(wait=True)
        dask_utils._offload_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="Dask-Offload")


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
