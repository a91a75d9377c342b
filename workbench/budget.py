"""A time and a memory budget for each method's answer, with real cancellation: every method runs in a worker
process of a small warm pool, and one that runs past its deadline or asks for more memory than its budget is
killed (its work stops, its memory goes back to the machine) and reported as "cancelled: ran past 180 s" or
"cancelled: over 4 GiB"; the pool starts a new worker and the other methods go on.

    with MethodPool(budget=Budget.from_settings()) as pool:
        pred, used = pool.predict(method, geom, gripper, dp_bar, options, grids)

How a worker starts: forked from a process with one thread (the CLI: it starts in milliseconds with the parent's
plugins and imports); from a process with other threads (the TUI) it starts clean, forked by a server process that
was itself started by exec and has the workbench and its plugins imported (multiprocessing's forkserver), because a
fork copies the locks other threads hold at that instant (SQLite's mutexes, an import's lock) without the threads
that would release them, and the worker waited on them for good. A clean worker gets the parent's environment,
sys.path and working directory. Elsewhere (no fork) workers are spawned.

A worker never opens the results database: a method that needs the training set (a stacked method's bases too)
asks the parent for it during its call. A worker keeps what it fitted and the grids of the last parts it saw, so a
new Δp or gripper answers from its memory; the parent sends a part's geometry once per worker and each grid it holds
once per worker. The memory budget is an address-space limit (RLIMIT_AS) set for each call above what
the worker holds when the call starts: an allocation past it fails at once (no machine swapping first), the worker
says so and is replaced.

The budget comes from the workspace settings (`budget.time_s`, `budget.memory_gib` in settings.json; 0 means
none), or from `workbench predict --time-budget/--memory-budget`.
"""

from __future__ import annotations

import functools
import os
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

from .errors import WorkbenchError

DEFAULT_TIME_S = 180.0
DEFAULT_MEMORY_GIB = 4.0
TIME_KEY = "budget.time_s"
MEMORY_KEY = "budget.memory_gib"
POLL_S = 0.05  # how often a waiting caller looks at its deadline and whether it was cancelled
# new work waits this long for a worker still finishing a cancelled run's call before that worker is killed: a
# warm answer (well under a second) keeps its worker and what it fitted, a long one stops
ABANDONED_GRACE_S = 1.0
PARTS_KEPT = 2  # parts (geometry and grids) a worker keeps: the one on screen and the one before
GIB = 1 << 30


@dataclass(frozen=True)
class Budget:
    """Per method call: wall seconds and GiB of memory above what the worker held; None is no limit."""

    time_s: float | None = DEFAULT_TIME_S
    memory_gib: float | None = DEFAULT_MEMORY_GIB

    @classmethod
    def from_settings(cls, time_s: float | None = None, memory_gib: float | None = None) -> "Budget":
        """The workspace's budget, each value overridden when given (a command-line flag); 0 means no limit."""
        from .workspace import settings

        s = settings()
        t = _value(TIME_KEY, s.get(TIME_KEY, DEFAULT_TIME_S) if time_s is None else time_s)
        m = _value(MEMORY_KEY, s.get(MEMORY_KEY, DEFAULT_MEMORY_GIB) if memory_gib is None else memory_gib)
        return cls(t, m)

    @property
    def memory_bytes(self) -> int | None:
        return int(self.memory_gib * GIB) if self.memory_gib else None

    def time_text(self) -> str:
        return f"cancelled: ran past {self.time_s:g} s (the time budget, {TIME_KEY})"

    def memory_text(self) -> str:
        return f"cancelled: over {self.memory_gib:g} GiB (the memory budget, {MEMORY_KEY})"


def _value(key: str, raw) -> float | None:
    try:
        v = float(raw)
    except (TypeError, ValueError):
        raise WorkbenchError(f"{key}: {raw!r} is not a number (0 for no limit)") from None
    if v < 0 or v != v:
        raise WorkbenchError(f"{key}: {raw!r} must be 0 (no limit) or a positive number")
    return v or None


class OverMemory(BaseException):
    """Raised in a worker when a method's allocation fails under the budget: a BaseException, so that the
    method's own `except Exception` (and `predict_one`'s) does not turn it into an ordinary error."""


def _guarded(fn):
    @functools.wraps(fn)
    def call(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except MemoryError:
            raise OverMemory() from None
    return call


# ------------------------------------------------------------------ the worker process
def _address_space_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


def _limit_memory(extra_bytes: int | None):
    """Cap this process's address space at what it holds now plus `extra_bytes`; returns the limit to restore."""
    try:
        import resource

        old = resource.getrlimit(resource.RLIMIT_AS)
        if extra_bytes is not None:
            resource.setrlimit(resource.RLIMIT_AS, (_address_space_bytes() + extra_bytes, old[1]))
        return old
    except (ImportError, OSError, ValueError):  # no rlimits here (not Linux): the time budget still holds
        return None


def _restore_memory(old) -> None:
    if old is not None:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, old)


def _worker_main(conn, env: dict | None = None, caller_pid: int | None = None) -> None:
    """Answer tasks until the parent closes the pipe: (part key, geometry or None, grids it had not sent, method,
    gripper, dp, options, memory bytes, scope) -> ("ok", Prediction, grid params used) or ("memory",). During a
    call the worker may ask ("training", gripper) and gets ("training", TrainingSet) or ("error", message): the
    training set is read in the parent, so a worker never opens the results database. `env`: the parent's
    environment, for a worker started clean (its server's is the one it had when it started)."""
    import signal

    from . import assess
    from .executor import die_with

    if env is not None:
        os.environ.clear()
        os.environ.update(env)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it cancels the work
    devnull = os.open(os.devnull, os.O_WRONLY)  # a forked TUI's terminal is not the worker's to write on
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    die_with(os.getppid() if caller_pid is None else caller_pid)
    parts: OrderedDict = OrderedDict()
    scope: dict = {}  # one assessment's (the caller's scope id): its gripper object, training set, raw answers

    def training_from_parent(gripper):
        conn.send(("training", gripper))
        kind, value = conn.recv()
        if kind == "error":
            raise WorkbenchError(value)
        return value

    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            os._exit(0)
        except Exception as exc:  # noqa: BLE001 - e.g. a method class this process cannot import
            conn.send(("unreadable", f"{type(exc).__name__}: {exc}"))
            continue
        if task is None:
            os._exit(0)
        if task[0] == PREPARE:
            conn.send(_prepare_states(*task[1:], training_from_parent))
            continue
        key, geom, grids, method, gripper, dp_bar, options, memory_bytes, scope_id = task
        if geom is not None:
            parts[key] = (geom, {})
            while len(parts) > PARTS_KEPT:
                parts.popitem(last=False)
        parts.move_to_end(key)
        geom, kept = parts[key]
        kept.update(grids or {})
        used: list = []

        def get_grid(params, geom=geom, kept=kept):
            from . import cache

            if params not in kept:
                kept[params] = cache.grid_for(geom, params)
            if params not in used:
                used.append(params)
            return kept[params]

        if scope.get("id") != scope_id or scope_id is None:
            scope = {"id": scope_id, "gripper": gripper}
        if scope["gripper"] == gripper:  # the same object call after call: what is shared is keyed by its id
            gripper = scope["gripper"]
        method.fit = _guarded(method.fit)
        method.predict = _guarded(method.predict)

        def answer(method=method, geom=geom, gripper=gripper, dp_bar=dp_bar, options=options, get_grid=get_grid,
                   used=used, scope=scope):
            # every training set asked for in this scope (a stacked method's bases too) comes from the parent,
            # once per scope
            with assess.shared_in(scope, training_from_parent):
                pred = assess.predict_one(method, geom, gripper, dp_bar, get_grid=_guarded(get_grid),
                                          options=options)
            return ("ok", pred, used)

        reply = _within_memory(memory_bytes, answer)
        try:
            conn.send(reply)
        except Exception as exc:  # noqa: BLE001 - an answer that does not pickle is that method's error
            from .methods import Prediction

            conn.send(("ok", Prediction(method.name, None, dp_bar, None, None,
                                        error=f"its answer cannot leave the worker: {type(exc).__name__}: {exc}"),
                       used))


PREPARE = "prepare"  # a task's first item: work out states before any part (a part's key is a hash, never this)


def _within_memory(memory_bytes: int | None, work) -> tuple:
    """`work()`'s reply with the address space capped `memory_bytes` above what the worker holds, or ("memory",)
    when an allocation failed under the cap."""
    old = _limit_memory(memory_bytes)
    try:
        return work()
    except OverMemory:
        return ("memory",)
    finally:
        _restore_memory(old)


def _prepare_states(methods, gripper, memory_bytes, training_source) -> tuple:
    """In a worker: each method's state for `gripper` (`assess.state_for`: a stored calibration, a fit from the
    fits cache, cpd's cached clouds), kept in this process as its first answers would keep them. A method that
    cannot is left to its own call, which says why (OverMemory is a BaseException: it ends the preparation)."""
    from . import assess

    def prepare():
        with assess.shared_in({}, training_source):
            for method in methods:
                method.fit = _guarded(method.fit)
                try:
                    assess.state_for(method, gripper)
                except Exception:  # noqa: BLE001 - the method's own call reports it
                    pass
        return ("prepared",)

    return _within_memory(memory_bytes, prepare)


# modules a worker imports lazily: imported in the parent before a fork, so that no worker is forked while another
# thread of the parent holds one of their import locks half way (the child would wait on it for good); a clean
# start's server imports them (and the plugins) once, before any worker
_WORKER_IMPORTS = ("workbench.assess", "workbench.cache", "workbench.datasets", "workbench.training",
                   "workbench.geometry", "workbench.openings", "workbench.leak", "workbench.intervals",
                   "workbench.decisions", "workbench.methods", "workbench.store")


# and what a worker's first answer would import (measured: about 0.4 s of CPU): once, in the clean start's server,
# or in the parent before a fork (which needs them for the part's own grid and openings anyway)
_FIRST_ANSWER_IMPORTS = ("workbench.fits_cache", "workbench.guards", "workbench.poses", "scipy.ndimage", "shapely")


def _import_what_workers_import() -> None:
    import importlib

    for name in (*_WORKER_IMPORTS, *_FIRST_ANSWER_IMPORTS):
        importlib.import_module(name)


# ------------------------------------------------------------------ how a worker starts
CLEAN_START = "forkserver"
_clean_lock = threading.Lock()
_clean_started = False


def start_method(requested: str | None = None) -> str:
    """How a worker started now starts: `requested` if given; else a fork when that is safe (no thread of this
    process can hold a lock across it), else a clean start; a spawn where there is neither."""
    import multiprocessing as mp

    from .executor import fork_is_safe

    if requested:
        return requested
    if fork_is_safe():
        return "fork"
    return CLEAN_START if CLEAN_START in mp.get_all_start_methods() else "spawn"


def _preload_modules() -> list[str]:
    """What the clean start's server imports before any worker: the modules a worker runs and every plugin
    installed through its entry point (with the modules its methods live in)."""
    import types

    from .plugins import CORE_PLUGINS, get_manager

    pm = get_manager()
    names = [__name__, "workbench.plugins", *CORE_PLUGINS, *_WORKER_IMPORTS, *_FIRST_ANSWER_IMPORTS]
    installed = {plugin.__name__ for plugin, _ in pm.pm.list_plugin_distinfo()
                 if isinstance(plugin, types.ModuleType)}
    names += sorted(installed)
    names += sorted({cls.__module__ for cls in pm.methods().values()
                     if cls.__module__.split(".")[0] in {n.split(".")[0] for n in installed}})
    return list(dict.fromkeys(names))


def prepare_clean_start() -> None:
    """Start the clean start's server if it is not running: it is started by exec (so it holds no lock of this
    process) and imports the workbench and its plugins, about a second of CPU, while the caller goes on; workers
    forked from it later start in milliseconds. The TUI calls this as Assess opens."""
    global _clean_started
    import multiprocessing as mp

    if CLEAN_START not in mp.get_all_start_methods():
        return
    from multiprocessing import forkserver

    with _clean_lock:
        if not _clean_started:
            forkserver.set_forkserver_preload(_preload_modules())
            _clean_started = True
        forkserver.ensure_running()  # again if it ended (it is restarted, with the same imports)


# ------------------------------------------------------------------ the pool
class _Worker:
    def __init__(self, start: str):
        import gc
        import multiprocessing as mp

        clean = start != "fork"
        if start == CLEAN_START:
            prepare_clean_start()
        elif not clean:
            _import_what_workers_import()
        self.start = start
        self.conn, child = mp.Pipe()
        self.process = mp.get_context(start).Process(target=_worker_main, args=(child, dict(os.environ) if clean
                                                                                   else None, os.getpid()),
                                                     daemon=True, name="workbench-method")
        if clean:
            self.process.start()
        else:
            # a forked worker's garbage collector would walk, and so copy page by page, the whole heap it shares
            # with the parent: frozen, the shared objects are left alone there (the parent thaws its own at once)
            gc.freeze()
            try:
                self.process.start()
            finally:
                gc.unfreeze()
        child.close()
        self._pipe_lock = threading.Lock()
        self._pipe_closed = False
        self.parts: OrderedDict = OrderedDict()  # part key -> the grid params it holds, as the worker keeps them
        self.abandoned = False  # its caller was cancelled: the answer nobody waits for is let finish, unless
        self.wanted = False  # a caller needs its place (then it is killed)

    def knows(self, key) -> bool:
        return key in self.parts

    def unsent(self, key, grids: dict | None) -> dict:
        """The grids it does not hold yet (each grid goes to a worker once)."""
        held = self.parts.get(key, ())
        return {p: g for p, g in (grids or {}).items() if p not in held}

    def sent(self, key, params=()) -> None:
        self.parts.setdefault(key, set()).update(params)
        self.parts.move_to_end(key)
        while len(self.parts) > PARTS_KEPT:
            self.parts.popitem(last=False)

    def kill(self) -> None:
        """End the process now and wait for it: its memory is the machine's again."""
        try:
            self.process.kill()
            self.process.join(5)
        finally:
            self.close_pipe()

    def close_pipe(self) -> None:
        """Once, whichever thread comes first (a drained call's and the pool's close may meet here): a second
        os.close of its number could close a file another thread has opened since."""
        with self._pipe_lock:
            if not self._pipe_closed:
                self._pipe_closed = True
                self.conn.close()


class MethodPool:
    """`workers` warm worker processes (started on first use) that answer `predict_one` under a Budget. Safe to
    call from several threads at once (the TUI runs each method in its own): a call waits for a free worker.
    `start`: how workers start ("fork", "forkserver", "spawn"); by default decided at each start (start_method)."""

    def __init__(self, workers: int = 1, budget: Budget | None = None, start: str | None = None):
        self.workers = max(1, workers)
        self.budget = budget or Budget()
        self._start = start
        self._idle: list[_Worker] = []
        self._busy: set = set()
        self._started = 0
        self._cond = threading.Condition()
        self._closed = False
        self.replaced = 0  # workers killed (past a budget, cancelled) and so started anew
        self._training: OrderedDict = OrderedDict()  # (scope, gripper id) -> (gripper, training set) served
        self._training_lock = threading.Lock()

    # the pids of the live workers (tests, benchmarks: their CPU time counts)
    def pids(self) -> list[int]:
        with self._cond:
            return [w.process.pid for w in [*self._idle, *self._busy]]

    def _new_worker(self) -> _Worker:
        return _Worker(start_method(self._start))

    def _acquire(self, cancelled) -> _Worker | None:
        since = time.monotonic()
        with self._cond:
            while True:
                if self._closed:
                    raise WorkbenchError("the method pool is closed")
                if cancelled():
                    return None
                if self._idle:
                    w = self._idle.pop()
                    self._busy.add(w)
                    return w
                if self._started < self.workers:
                    self._started += 1
                    break
                if time.monotonic() - since > ABANDONED_GRACE_S:  # a cancelled run's work holds up new work
                    for w in self._busy:
                        if w.abandoned:
                            w.wanted = True
                self._cond.wait(POLL_S * 4)
        try:
            w = self._new_worker()
        except BaseException:
            with self._cond:
                self._started -= 1
                self._cond.notify()
            raise
        with self._cond:
            self._busy.add(w)
        return w

    def _release(self, w: _Worker, alive: bool) -> None:
        if not alive:
            w.kill()
        with self._cond:
            self._busy.discard(w)
            if alive and not self._closed:
                self._idle.append(w)
            else:
                self._started -= 1
                if not alive:
                    self.replaced += 1
            self._cond.notify()
        if alive and self._closed:
            w.kill()

    def _serve_training(self, w: _Worker, asked, call_gripper, scope, provider) -> None:
        """A worker's method asked for the training set: read here (once per scope and gripper) and sent."""
        gripper = call_gripper if asked == call_gripper else asked
        try:
            with self._training_lock:
                key = (scope, id(gripper))
                if scope is None or key not in self._training:
                    self._training[key] = (gripper, provider(gripper))
                    while len(self._training) > 4:
                        self._training.popitem(last=False)
                training = self._training[key][1]
            reply = ("training", training)
        except Exception as exc:  # noqa: BLE001 - the method's error, as predict_one reports a failing method
            reply = ("error", str(exc) if isinstance(exc, WorkbenchError) else f"{type(exc).__name__}: {exc}")
        w.conn.send(reply)

    def predict(self, method, geom, gripper, dp_bar=None, options=None, grids: dict | None = None,
                cancelled=lambda: False, scope: str | None = None, training=None):
        """`assess.predict_one` in a worker under the budget: (Prediction, the grid params it used), or None when
        `cancelled()` turned true first. Calls with one `scope` (an assessment's id) share the training set and
        raw answers there as `assess.assess` shares them in one process. `training(gripper)` reads the training
        set when the worker's method asks for it (default: assess.default_training); the time it takes is not
        the method's."""
        from . import assess, cache
        from .methods import Prediction

        options = options or assess.Options()
        provider = training or assess.default_training
        key = cache.geometry_hash(geom)
        dp = gripper.dp_max_bar if dp_bar is None else dp_bar
        w = self._acquire(cancelled)
        if w is None:
            return None
        b = self.budget
        fresh = not w.knows(key)
        new_grids = w.unsent(key, grids)
        try:
            w.conn.send((key, geom if fresh else None, new_grids, method, gripper, dp_bar, options, b.memory_bytes,
                         scope))
        except (OSError, EOFError) as exc:  # the worker died between two calls
            self._release(w, False)
            return Prediction(method.name, None, dp, None, None, error=f"its worker ended: {exc}"), []
        except Exception as exc:  # noqa: BLE001 - nothing was sent: the worker is fine
            self._release(w, True)
            return Prediction(method.name, None, dp, None, None,
                              error=f"cannot be sent to a worker: {type(exc).__name__}: {exc}"), []
        w.sent(key, new_grids)
        t0 = time.monotonic()
        while True:
            try:
                reply, served_s = self._next_reply(w, gripper, scope, provider)
                t0 += served_s  # reading the training set is not the method's time
            except (EOFError, OSError):  # it died (or the pool closed under this call)
                w.process.join(1)
                code = w.process.exitcode
                self._release(w, False)
                why = f"signal {-code}" if code is not None and code < 0 else f"exit status {code}"
                return Prediction(method.name, None, dp, None, None,
                                  error=f"cancelled: its worker ended ({why})"), []
            if reply is not None:
                if reply[0] == "memory":
                    self._release(w, False)  # an allocation failed inside it: a fresh worker is the safe one
                    return _cancelled(method.name, dp, b.memory_text(), time.monotonic() - t0), []
                if reply[0] == "unreadable":
                    self._release(w, True)
                    return Prediction(method.name, None, dp, None, None,
                                      error=f"cannot be read in a worker: {reply[1]}"), []
                w.sent(key, reply[2])  # the grids it built for itself
                self._release(w, True)
                return reply[1], reply[2]
            if cancelled():
                # a new run (another Δp, the gate box) need not lose this warm worker: it finishes in the
                # background and is killed only if new work waits for its place, or at the deadline
                w.abandoned = True
                threading.Thread(target=self._drain, args=(w, t0, key, gripper, scope, provider),
                                 name="workbench-drain", daemon=True).start()
                return None
            if b.time_s is not None and time.monotonic() - t0 > b.time_s:
                self._release(w, False)
                return _cancelled(method.name, dp, b.time_text(), time.monotonic() - t0), []

    def _drain(self, w: _Worker, t0: float, key, gripper, scope, provider) -> None:
        """Wait for an abandoned call's answer (thrown away) and give the worker back; kill it when its place is
        wanted, past the deadline, or once the pool closes."""
        b = self.budget
        while True:
            try:
                reply, _ = self._next_reply(w, gripper, scope, provider)
            except (EOFError, OSError):
                self._release(w, False)
                return
            if reply is not None:
                w.abandoned = w.wanted = False
                if reply[0] == "ok":
                    w.sent(key, reply[2])
                self._release(w, reply[0] in ("ok", "unreadable"))
                return
            if w.wanted or self._closed or (b.time_s is not None and time.monotonic() - t0 > b.time_s):
                self._release(w, False)
                return

    def _next_reply(self, w: _Worker, gripper, scope, provider) -> tuple:
        """(the worker's reply, or None when none came within POLL_S; seconds spent serving the training set it
        asked for meanwhile). Raises EOFError/OSError when it died."""
        if not w.conn.poll(POLL_S):
            return None, 0.0
        reply = w.conn.recv()
        if reply[0] != "training":
            return reply, 0.0
        t0 = time.monotonic()
        self._serve_training(w, reply[1], gripper, scope, provider)
        return None, time.monotonic() - t0

    def warm(self, prepare: tuple | None = None, training=None) -> None:
        """Start every worker now: before a job that writes the database from another thread (a first-use build),
        so that the first answers need not wait for a worker to start. `prepare`: (methods, gripper): each worker
        started then works out those methods' states for the gripper first (under the budget), so a first answer
        in it does not (cpd's clouds and the bases of a stacked method took 0.1 s of a new worker's first answers);
        `training(gripper)` reads the training set a state asks for (default: assess.default_training)."""
        while True:
            with self._cond:
                if self._closed or self._started >= self.workers:
                    return
                self._started += 1
            try:
                w = self._new_worker()
            except BaseException:
                with self._cond:
                    self._started -= 1
                raise
            with self._cond:
                self._busy.add(w)
            self._release(w, prepare is None or self._prepare(w, *prepare, training))

    def _prepare(self, w: _Worker, methods, gripper, training) -> bool:
        """`_prepare_states` in worker `w`: True when it is done and the worker fine, False when it died or ran past
        the budget (it is then replaced like any worker)."""
        from . import assess

        b = self.budget
        provider = training or assess.default_training
        try:
            w.conn.send((PREPARE, methods, gripper, b.memory_bytes))
        except Exception:  # noqa: BLE001 - an unpicklable method, a closed pipe: the worker answers unprepared
            return w.process.is_alive()
        t0 = time.monotonic()
        while True:
            try:
                reply, served_s = self._next_reply(w, gripper, None, provider)
                t0 += served_s
            except (EOFError, OSError):
                return False
            if reply is not None:
                return reply[0] == "prepared"
            if self._closed or (b.time_s is not None and time.monotonic() - t0 > b.time_s):
                return False

    def close(self) -> None:
        with self._cond:
            self._closed = True
            idle, self._idle = self._idle, []
            busy = list(self._busy)
            self._cond.notify_all()
        for w in idle + busy:
            try:
                with w._pipe_lock:
                    if not w._pipe_closed:
                        w.conn.send(None)
            except (OSError, EOFError, ValueError):
                pass
        for w in idle + busy:
            w.process.join(0.5)
            if w.process.is_alive():
                w.kill()
            else:
                w.close_pipe()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _cancelled(name: str, dp_bar: float, why: str, seconds: float):
    from .methods import Prediction

    pred = Prediction(name, None, dp_bar, None, None, error=why)
    pred.seconds = seconds
    return pred


_shared: dict = {}
_shared_lock = threading.Lock()


def shared_pool(budget: Budget) -> "MethodPool | None":
    """One pool per process and budget, kept warm between calls (a batch worker's parts one after another)."""
    import multiprocessing as mp

    if mp.current_process().daemon:  # a daemonic worker (Dask's) may not start processes: in-process, no budget
        return None
    with _shared_lock:
        pool = _shared.get(budget)
        if pool is None:
            pool = _shared[budget] = MethodPool(1, budget)
        return pool
