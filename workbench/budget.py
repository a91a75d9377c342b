"""A time and a memory budget for each method's answer, with real cancellation: every method runs in a worker
process of a small warm pool, and one that runs past its deadline or asks for more memory than its budget is
killed (its work stops, its memory goes back to the machine) and reported as "cancelled: ran past 180 s" or
"cancelled: over 4 GiB"; the pool starts a new worker and the other methods go on.

    with MethodPool(budget=Budget.from_settings()) as pool:
        pred, used = pool.predict(method, geom, gripper, dp_bar, options, grids)

Workers are forked where the platform can (they start in milliseconds with the parent's plugins, fitted states
and grids, nothing imported twice) and spawned elsewhere. A worker keeps what it fitted and the grids of the last
parts it saw, so a new Δp or gripper answers from its memory; the parent sends a part's geometry and the grids it
already holds once per worker. The memory budget is an address-space limit (RLIMIT_AS) set for each call above what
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


def _worker_main(conn, parent_pid: int) -> None:
    """Answer tasks until the parent closes the pipe: (part key, geometry or None, grids, method, gripper, dp,
    options, memory bytes, scope, training set or None) -> ("ok", Prediction, grid params used) or ("memory",).
    The training set comes from the parent, so a worker never opens the results database."""
    import signal

    from . import assess
    from .executor import _die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it cancels the work
    devnull = os.open(os.devnull, os.O_WRONLY)  # a forked TUI's terminal is not the worker's to write on
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    _die_with_parent(parent_pid)
    parts: OrderedDict = OrderedDict()
    scope: dict = {}  # one assessment's (the caller's scope id): its gripper object, training set, raw answers
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            os._exit(0)
        if task is None:
            os._exit(0)
        key, geom, grids, method, gripper, dp_bar, options, memory_bytes, scope_id, training = task
        if geom is not None:
            parts[key] = (geom, dict(grids or {}))
            while len(parts) > PARTS_KEPT:
                parts.popitem(last=False)
        parts.move_to_end(key)
        geom, kept = parts[key]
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
        if training is not None:  # every training set asked for in this scope (a stacked method's bases too)
            scope.setdefault("shared", {})[("training", id(gripper))] = (gripper, training)
        old = _limit_memory(memory_bytes)
        try:
            with assess.shared_in(scope):
                pred = assess.predict_one(method, geom, gripper, dp_bar, get_grid=_guarded(get_grid),
                                          options=options,
                                          training_provider=None if training is None else (lambda g: training))
            reply = ("ok", pred, used)
        except OverMemory:
            reply = ("memory",)
        finally:
            _restore_memory(old)
        try:
            conn.send(reply)
        except Exception as exc:  # noqa: BLE001 - an answer that does not pickle is that method's error
            from .methods import Prediction

            conn.send(("ok", Prediction(method.name, None, dp_bar, None, None,
                                        error=f"its answer cannot leave the worker: {type(exc).__name__}: {exc}"),
                       used))


# modules a worker imports lazily: imported in the parent before a fork, so that no worker is forked while another
# thread of the parent holds one of their import locks half way (the child would wait on it for good)
_WORKER_IMPORTS = ("workbench.assess", "workbench.cache", "workbench.datasets", "workbench.training",
                   "workbench.geometry", "workbench.openings", "workbench.leak", "workbench.intervals",
                   "workbench.decisions", "workbench.methods", "workbench.store")


def _import_what_workers_import() -> None:
    import importlib

    for name in _WORKER_IMPORTS:
        importlib.import_module(name)


# ------------------------------------------------------------------ the pool
class _Worker:
    def __init__(self, ctx):
        import multiprocessing as mp

        _import_what_workers_import()
        self.conn, child = mp.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True,
                                   name="workbench-method")
        import gc

        # a forked worker's garbage collector would walk, and so copy page by page, the whole heap it shares with
        # the parent: frozen, the shared objects are left alone there (the parent thaws its own at once)
        gc.freeze()
        try:
            self.process.start()
        finally:
            gc.unfreeze()
        child.close()
        self.parts: OrderedDict = OrderedDict()  # the part keys it holds, as the worker keeps them
        self.abandoned = False  # its caller was cancelled: the answer nobody waits for is let finish, unless
        self.wanted = False  # a caller needs its place (then it is killed)

    def knows(self, key) -> bool:
        return key in self.parts

    def sent(self, key) -> None:
        self.parts[key] = True
        self.parts.move_to_end(key)
        while len(self.parts) > PARTS_KEPT:
            self.parts.popitem(last=False)

    def kill(self) -> None:
        """End the process now and wait for it: its memory is the machine's again."""
        try:
            self.process.kill()
            self.process.join(5)
        finally:
            self.conn.close()


class MethodPool:
    """`workers` warm worker processes (started on first use) that answer `predict_one` under a Budget. Safe to
    call from several threads at once (the TUI runs each method in its own): a call waits for a free worker."""

    def __init__(self, workers: int = 1, budget: Budget | None = None, start: str | None = None):
        import multiprocessing as mp

        self.workers = max(1, workers)
        self.budget = budget or Budget()
        method = start or ("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        self._ctx = mp.get_context(method)
        self._idle: list[_Worker] = []
        self._busy: set = set()
        self._started = 0
        self._cond = threading.Condition()
        self._closed = False
        self.replaced = 0  # workers killed (past a budget, cancelled) and so started anew

    # the pids of the live workers (tests, benchmarks: their CPU time counts)
    def pids(self) -> list[int]:
        with self._cond:
            return [w.process.pid for w in [*self._idle, *self._busy]]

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
            w = _Worker(self._ctx)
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

    def predict(self, method, geom, gripper, dp_bar=None, options=None, grids: dict | None = None,
                cancelled=lambda: False, scope: str | None = None):
        """`assess.predict_one` in a worker under the budget: (Prediction, the grid params it used), or None when
        `cancelled()` turned true first. Calls with one `scope` (an assessment's id) share the training set and
        raw answers there as `assess.assess` shares them in one process."""
        from . import assess, cache
        from .methods import Prediction

        options = options or assess.Options()
        key = cache.geometry_hash(geom)
        dp = gripper.dp_max_bar if dp_bar is None else dp_bar
        training = None
        if method.needs_training and method.stored_state(gripper) is None:
            # read here and sent along: a forked worker never opens the database, whose SQLite mutexes another
            # thread of this process (a first-use build, a history write) may have held at the fork
            try:
                training = assess.default_training(gripper)
            except Exception as exc:  # noqa: BLE001 - as predict_one reports a failing method
                from .errors import WorkbenchError

                msg = str(exc) if isinstance(exc, WorkbenchError) else f"{type(exc).__name__}: {exc}"
                return Prediction(method.name, None, dp, None, None, error=msg), []
        w = self._acquire(cancelled)
        if w is None:
            return None
        b = self.budget
        memory = int(b.memory_gib * GIB) if b.memory_gib else None
        fresh = not w.knows(key)
        try:
            w.conn.send((key, geom if fresh else None, grids if fresh else None, method, gripper, dp_bar, options,
                         memory, scope, training))
        except (OSError, EOFError) as exc:  # the worker died between two calls
            self._release(w, False)
            return Prediction(method.name, None, dp, None, None, error=f"its worker ended: {exc}"), []
        except Exception as exc:  # noqa: BLE001 - nothing was sent: the worker is fine
            self._release(w, True)
            return Prediction(method.name, None, dp, None, None,
                              error=f"cannot be sent to a worker: {type(exc).__name__}: {exc}"), []
        w.sent(key)
        t0 = time.monotonic()
        while True:
            if w.conn.poll(POLL_S):
                try:
                    reply = w.conn.recv()
                except (EOFError, OSError):
                    w.process.join(1)
                    code = w.process.exitcode
                    self._release(w, False)
                    why = f"signal {-code}" if code is not None and code < 0 else f"exit status {code}"
                    return Prediction(method.name, None, dp, None, None,
                                      error=f"cancelled: its worker ended ({why})"), []
                if reply[0] == "memory":
                    self._release(w, False)  # an allocation failed inside it: a fresh worker is the safe one
                    return _cancelled(method.name, dp, b.memory_text(), time.monotonic() - t0), []
                self._release(w, True)
                return reply[1], reply[2]
            if cancelled():
                # a new run (another Δp, the gate box) need not lose this warm worker: it finishes in the
                # background and is killed only if new work waits for its place, or at the deadline
                w.abandoned = True
                threading.Thread(target=self._drain, args=(w, t0), name="workbench-drain", daemon=True).start()
                return None
            if b.time_s is not None and time.monotonic() - t0 > b.time_s:
                self._release(w, False)
                return _cancelled(method.name, dp, b.time_text(), time.monotonic() - t0), []

    def _drain(self, w: _Worker, t0: float) -> None:
        """Wait for an abandoned call's answer (thrown away) and give the worker back; kill it when its place is
        wanted, past the deadline, or once the pool closes."""
        b = self.budget
        while True:
            if w.conn.poll(POLL_S):
                try:
                    reply = w.conn.recv()
                except (EOFError, OSError):
                    self._release(w, False)
                    return
                w.abandoned = w.wanted = False
                self._release(w, reply[0] == "ok")
                return
            if w.wanted or self._closed or (b.time_s is not None and time.monotonic() - t0 > b.time_s):
                self._release(w, False)
                return

    def warm(self) -> None:
        """Start every worker now: before a job that writes the database from another thread (a first-use build),
        so that no worker is forked while that thread holds one of SQLite's mutexes."""
        while True:
            with self._cond:
                if self._closed or self._started >= self.workers:
                    return
                self._started += 1
            try:
                w = _Worker(self._ctx)
            except BaseException:
                with self._cond:
                    self._started -= 1
                raise
            with self._cond:
                self._idle.append(w)
                self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            idle, self._idle = self._idle, []
            busy = list(self._busy)
            self._cond.notify_all()
        for w in idle + busy:
            try:
                w.conn.send(None)
            except (OSError, EOFError, ValueError):
                pass
        for w in idle + busy:
            w.process.join(0.5)
            if w.process.is_alive():
                w.kill()
            else:
                w.conn.close()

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
