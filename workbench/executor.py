"""One interface for the embarrassingly parallel work (calibration tables, leave-one-out, similarity matrices,
batch prediction): local worker processes by default, or Dask distributed.

    ex = get_executor()                          # local processes, all cores
    ex = get_executor("dask")                    # a LocalCluster on this machine
    ex = get_executor(scheduler="tcp://host:8786")   # an existing Dask cluster
    for i, result in ex.map_unordered(fn, items): ...
    results = ex.map(fn, items, progress)        # in order

`fn` must be a picklable top-level function; items are sent to workers as they are. A task that raises is
returned as a `TaskError` in its place, so one bad item never stops the others.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator


@dataclass
class TaskError:
    item: object
    error: str


def _safe(fn, item):
    try:
        return fn(item)
    except Exception as exc:  # noqa: BLE001 - reported in the item's place
        return TaskError(item, f"{type(exc).__name__}: {exc}" if not str(exc).startswith(str(item)) else str(exc))


class _Call:
    """Picklable `_safe(fn, item)`."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, item):
        return _safe(self.fn, item)


class Executor:
    name = "base"
    workers = 1

    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator[tuple[int, object]]:
        raise NotImplementedError

    def map(self, fn: Callable, items: Iterable, progress=None) -> list:
        items = list(items)
        out = [None] * len(items)
        for done, (i, res) in enumerate(self.map_unordered(fn, items), 1):
            out[i] = res
            if progress:
                progress(done, len(items), "")
        return out

    def close(self) -> None:
        pass

    def abort(self) -> None:
        """Stop at once, dropping work under way (Ctrl-C, an error): by default the same as `close`."""
        self.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is not None:  # Ctrl-C or an error: nobody wants the parts still running
            self.abort()
        else:
            self.close()


class SerialExecutor(Executor):
    name = "serial"

    def map_unordered(self, fn, items):
        for i, item in enumerate(items):
            yield i, _safe(fn, item)


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it cancels the work


class LocalExecutor(Executor):
    """Worker processes on this machine: spawned (no state leaks from the parent) by default. `start="auto"`
    forks when that is safe (`fork_is_safe`): quick to start, and a user's script calling a method's `fit` needs
    no `if __name__ == "__main__"` guard; beside other threads (the TUI) it spawns."""

    name = "local"

    def __init__(self, jobs: int | None = None, start: str = "spawn"):
        self.workers = max(1, jobs or os.cpu_count() or 1)
        self.start = start
        self._pool = None

    def _get_pool(self):
        if self._pool is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            fork = fork_is_safe() if self.start == "auto" else \
                self.start == "fork" and "fork" in mp.get_all_start_methods()
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("fork" if fork else "spawn"),
                                             initializer=_worker_init, initargs=(os.getpid(), fork))
        return self._pool

    def map_unordered(self, fn, items):
        from concurrent.futures import as_completed

        items = list(items)
        if self.workers == 1 or len(items) <= 1:
            yield from SerialExecutor().map_unordered(fn, items)
            return
        pool = self._get_pool()
        futures = {pool.submit(_Call(fn), item): i for i, item in enumerate(items)}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def abort(self):
        """End the workers now: a Ctrl-C of `predict DIR` must not wait for the parts they are working on (the
        workers of a forked pool ignore SIGINT, so the parent's shutdown would wait for each to finish)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        terminate = getattr(pool, "terminate_workers", None)  # Python 3.14+
        if terminate is not None:
            terminate()
            return
        for proc in list((getattr(pool, "_processes", None) or {}).values()):  # before 3.14: no public way
            proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


# threads of the workbench's own that only sleep and look at a pid (`die_with`): a fork beside them inherits no
# lock the child could need
LOCK_FREE_THREADS = {"die-with-parent"}


def fork_is_safe() -> bool:
    """Whether a worker may be forked now: there is a fork here and this process runs no thread but its own pid
    watches. A fork copies the locks other threads hold at that instant (SQLite's mutexes, an import's lock)
    without the threads that would release them, and the child would wait on them for good."""
    import multiprocessing as mp
    import threading

    me = threading.current_thread()
    return "fork" in mp.get_all_start_methods() and \
        all(t is me or t.name in LOCK_FREE_THREADS for t in threading.enumerate())


PARENT_POLL_S = 0.5


def _worker_init(parent_pid: int, forked: bool) -> None:
    if forked:
        _ignore_sigint()
    die_with(parent_pid)


def die_with(pid: int) -> None:
    """In a worker: end this process when process `pid` is gone (SIGTERM or SIGKILL of `predict DIR --jobs N` or
    of the TUI leaves no worker running on; the resource tracker then ends with its last user). A daemon thread
    polls, since a killed process runs no clean-up of its own. When `pid` is this process's parent, its going is
    seen as the parent pid changing (its pid may be reused at once); else (a method worker started clean: its
    parent is the clean start's server, which lives on while any of its workers holds its lifeline) as `pid`
    no longer existing."""
    import threading
    import time

    gone = _parent_gone if pid == os.getppid() else _process_gone

    def watch():
        while not gone(pid):
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _parent_gone(parent_pid: int) -> bool:
    return os.getppid() != parent_pid


def _process_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, someone else's now only if its pid was reused
        pass
    return False


class _ChunkCall:
    """Picklable: `fn` over a chunk of items, each result (or TaskError) in its place."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, chunk):
        return [_safe(self.fn, item) for item in chunk]


# Measured on the 100-part batch (benchmarks/bench_batch.py, 2 cores): with Dask's defaults the same tasks took
# about 40 % more time in a worker than in a local process. Most of it is the worker's statistical profiler (a
# thread that takes the GIL every 10 ms to walk the stack); the rest is the 64 KiB MALLOC_TRIM_THRESHOLD_ the
# nanny sets, which returns freed numpy buffers to the OS and faults them back in on the next part. Neither
# changes a result. For workers started by hand: `DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False` does the same.
WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": 128 * 1024 * 1024,
}


class DaskExecutor(Executor):
    """Dask distributed: an existing scheduler (`tcp://HOST:PORT`) or a LocalCluster started here.

    Items go to the workers in chunks (about 8 per worker in all): Dask's per-task cost (scheduling, a round
    trip, serialising the result) is some tens of ms, as much as predicting a small part, so one task per item
    would make a batch of small parts a third slower than local processes."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            from .errors import WorkbenchError

            raise WorkbenchError("Dask distributed is not installed (pip install 'dask[distributed]')") from exc
        self._cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                from .errors import WorkbenchError

                raise WorkbenchError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        else:
            import dask

            n = max(1, workers or os.cpu_count() or 1)
            with dask.config.set(WORKER_CONFIG):
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             host="127.0.0.1", dashboard_address=None)
            self.client = Client(self._cluster)
        self.workers = len(self.client.scheduler_info().get("workers", {})) or 1

    def map_unordered(self, fn, items):
        from distributed import as_completed

        items = list(items)
        size = max(1, len(items) // (self.workers * 8))
        starts = list(range(0, len(items), size))
        futures = self.client.map(_ChunkCall(fn), [items[s:s + size] for s in starts], pure=False)
        index = {f.key: s for s, f in zip(starts, futures)}
        try:
            for fut in as_completed(futures):
                for k, res in enumerate(fut.result()):
                    yield index[fut.key] + k, res
        finally:
            self.client.cancel(futures)

    def close(self):
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def get_executor(kind: str | None = None, jobs: int | None = None, scheduler: str | None = None,
                 start: str = "spawn") -> Executor:
    """`local` (default; `jobs` workers, all cores by default; `start` as LocalExecutor's), `serial`, or `dask`
    (`scheduler` given: that one)."""
    if scheduler:
        return DaskExecutor(scheduler=scheduler)
    kind = kind or "local"
    if kind == "dask":
        return DaskExecutor(workers=jobs)
    if kind == "serial" or jobs == 1:
        return SerialExecutor()
    if kind == "local":
        return LocalExecutor(jobs, start)
    from .errors import WorkbenchError

    raise WorkbenchError(f"unknown executor {kind!r} (local, serial, dask)")
