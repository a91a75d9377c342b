"""Similarities between clouds: the score, the on-disk pair cache, ranking a query against a pool, the matrix.

A pair's result is a pure function of the two geometries and the settings, so it is cached on disk
(`cache/cpd/pairs.sqlite`) under the settings' key and the two geometry keys in canonical order (the smaller key
is the cloud that is turned and registered). The similarity is therefore symmetric, and a matrix over n objects
needs n (n - 1) / 2 registrations; adding an object to a dataset computes only its own row (paper 4.2).
"""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .clouds import Cloud, CloudParams
from .registration import CPDParams, PairResult, register_pair, screen_pair, start_angles

# a batch of at least this many pairs (more than a new object's row of the paper set) is registered in worker
# processes, which take up to a second or two to start (see `Engine._register_in_processes`)
PROCESS_MIN_PAIRS = 48
SCHEME = "coarse-to-fine-v3"  # bump when register_pair changes its answers
# bump when what a cloud key names changes: v2, placement windows are keyed by their points, not the part's hash
# (v1 caches may hold a window's result under the whole part's key, so they are left behind)
KEYS = 2


def similarity(rms_mm, length_mm: float):
    """Similarity from the registration residual: exp(-rms / length). 1 for identical clouds (rms = 0), falls
    towards 0 as the registered shapes move apart; weights s_i / sum(s) then depend only on the differences of
    the residuals (a softmax over -rms / length), not on how far the whole pool is from the query."""
    return np.exp(-np.asarray(rms_mm, float) / length_mm)


def settings_key(grid_key: str, cloud: CloudParams, cpd: CPDParams) -> str:
    blob = json.dumps({"grid": grid_key, "cloud": cloud.key(), "cpd": cpd.key(), "scheme": SCHEME, "keys": KEYS},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


class PairCache:
    """Pair results in SQLite (safe for several processes); one connection per thread."""

    def __init__(self, path=None):
        if path is None:
            from workbench import workspace

            path = workspace.subdir("cache/cpd") / "pairs.sqlite"
        self.path = str(path)
        self._local = threading.local()
        with self._conn() as con:
            con.execute("CREATE TABLE IF NOT EXISTS pairs (settings TEXT, a TEXT, b TEXT, rms_mm REAL, "
                        "rotation_deg REAL, registrations INTEGER, seconds REAL, PRIMARY KEY (settings, a, b))")

    def _conn(self) -> sqlite3.Connection:
        con = getattr(self._local, "con", None)
        if con is None:
            con = sqlite3.connect(self.path, timeout=60)
            self._local.con = con
        return con

    def get(self, settings: str, pairs: list[tuple[str, str]]) -> dict:
        out = {}
        con = self._conn()
        for a, b in set(pairs):
            row = con.execute("SELECT rms_mm, rotation_deg FROM pairs WHERE settings=? AND a=? AND b=?",
                              (settings, a, b)).fetchone()
            if row is not None:
                out[(a, b)] = (math.inf if row[0] is None else row[0], row[1])
        return out

    def put(self, settings: str, a: str, b: str, r: PairResult) -> None:
        rms = None if not math.isfinite(r.rms_mm) else r.rms_mm
        with self._conn() as con:
            con.execute("INSERT OR REPLACE INTO pairs VALUES (?,?,?,?,?,?,?)",
                        (settings, a, b, rms, r.rotation_deg, r.registrations, r.seconds))

    def count(self, settings: str | None = None) -> int:
        q, args = ("SELECT COUNT(*) FROM pairs", ()) if settings is None else \
            ("SELECT COUNT(*) FROM pairs WHERE settings=?", (settings,))
        return self._conn().execute(q, args).fetchone()[0]


@dataclass
class PairScore:
    rms_mm: float
    rotation_deg: float  # start rotation of the canonical source (the cloud with the smaller key)
    cached: bool


class Engine:
    """Computes and caches pair residuals for one set of settings."""

    def __init__(self, grid_key: str, cloud: CloudParams, cpd: CPDParams, workers: int = 2,
                 cache: PairCache | None = None):
        self.cloud_params, self.cpd_params = cloud, cpd
        self.settings = settings_key(grid_key, cloud, cpd)
        self.cache = cache or PairCache()
        self.workers = max(1, int(workers))
        self.computed = 0  # registrations of pairs run by this engine (the cache test counts them)

    @staticmethod
    def canonical(x: Cloud, y: Cloud) -> tuple[Cloud, Cloud]:
        return (x, y) if x.key <= y.key else (y, x)

    def _register(self, jobs: list[tuple[tuple[str, str], tuple[Cloud, Cloud]]], progress=None, message=""):
        """Register the (key pair, (source, target)) jobs two at a time, store each result, yield them."""
        def run(job):
            k, (a, b) = job
            return k, register_pair(a, b, self.cpd_params)

        with ThreadPoolExecutor(self.workers) as ex:
            yield from self._stored(ex.map(run, jobs), len(jobs), progress, message)

    def _register_in_processes(self, jobs, progress=None, message=""):
        """`_register` for a large batch (a matrix): in worker processes, rustcpd single-threaded in each.
        In threads, the two registrations at a time share the GIL for their numpy and k-d tree parts and rustcpd's
        thread pool for their EM: 1.8 cores busy of 2, and rustcpd's threads cost ~8 % more CPU than one thread
        doing the same EM. The answers are the same (`register_pair` is a pure function, rustcpd's single- and
        multi-threaded EM agree to the bit). Costliest pairs first, in chunks that shrink towards the end, so
        that no worker is left with a long pair while the other waits; each chunk carries the clouds it needs,
        and a worker makes each cloud (and its k-d trees) once."""
        from workbench.executor import TaskError, get_executor

        items = [(self.settings, self.cpd_params, [k for k, _ in chunk],
                  {c.key: _cloud_arrays(c) for _, ab in chunk for c in ab})
                 for chunk in _chunks(jobs, self.workers, self.cpd_params)]

        def results(ex):
            for _, res in ex.map_unordered(_register_chunk, items):
                if isinstance(res, TaskError):
                    raise RuntimeError(f"cpd: registering pairs in a worker failed: {res.error}")
                for ka, kb, r in res:
                    yield (ka, kb), r

        with get_executor("local", self.workers, start="auto") as ex:
            yield from self._stored(results(ex), len(jobs), progress, message)

    def _stored(self, results, total: int, progress, message: str):
        """Each (key pair, result) as it comes: stored in the cache, counted, reported, yielded."""
        for done, (k, r) in enumerate(results, 1):
            self.cache.put(self.settings, k[0], k[1], r)
            self.computed += 1
            if progress:
                progress(done, total, message)
            yield k, r

    def scores(self, query: Cloud, pool: list[Cloud], progress=None) -> list[PairScore]:
        """Residual of the query against every cloud of the pool: from the cache, else registered (in parallel)."""
        pairs = [self.canonical(query, c) for c in pool]
        keys = [(a.key, b.key) for a, b in pairs]
        known = self.cache.get(self.settings, [k for k in keys if k[0] != k[1]])
        out: list[PairScore | None] = [None] * len(pool)
        todo: dict[tuple, list[int]] = {}
        for i, k in enumerate(keys):
            if k[0] == k[1]:
                out[i] = PairScore(0.0, 0.0, True)  # the same geometry: identical clouds
            elif k in known:
                out[i] = PairScore(*known[k], True)
            else:
                todo.setdefault(k, []).append(i)
        jobs = [(k, pairs[idx[0]]) for k, idx in todo.items()]
        for k, r in self._register(jobs, progress, "registering"):
            for i in todo[k]:
                out[i] = PairScore(r.rms_mm, r.rotation_deg, False)
        return out

    def shortlist(self, query: Cloud, pool: list[Cloud], n: int) -> list[int]:
        """Indices of the n pool clouds closest to the query by `screen_pair` (one CPD of 10 mm clouds each): the
        cheap first ranking, so that only the likely neighbours are registered in full."""
        if n >= len(pool):
            return list(range(len(pool)))

        # the screening distances are cached like the pairs (their own settings key): re-assessing a part, or a
        # second method that asks for the same neighbours, does not screen again
        settings = self.settings + ":screen"
        canon = [self.canonical(query, c) for c in pool]
        keys = [(a.key, b.key) for a, b in canon]
        known = self.cache.get(settings, [k for k in keys if k[0] != k[1]])

        def screen(i):
            a, b = canon[i]
            if a.key == b.key:
                return -1.0
            if keys[i] in known:
                return float(known[keys[i]][0])
            d = float(screen_pair(a, b, self.cpd_params))
            self.cache.put(settings, a.key, b.key, PairResult(d, 0.0, np.eye(3), np.zeros(3), 1))
            return d

        with ThreadPoolExecutor(self.workers) as ex:
            d = np.array(list(ex.map(screen, range(len(pool)))))
        return sorted(np.argsort(d, kind="stable")[:n].tolist())

    def matrix(self, clouds: list[Cloud], progress=None) -> tuple[np.ndarray, dict]:
        """Symmetric matrix of residuals (mm); only pairs missing from the cache are registered."""
        n = len(clouds)
        before, t0 = self.computed, time.perf_counter()
        canon = {(i, j): self.canonical(clouds[i], clouds[j]) for i in range(n) for j in range(i + 1, n)}
        uniq = {(a.key, b.key): (a, b) for a, b in canon.values() if a.key != b.key}
        results = {k: v[0] for k, v in self.cache.get(self.settings, list(uniq)).items()}
        jobs = [(k, ab) for k, ab in uniq.items() if k not in results]  # one batch: both cores busy across rows
        register = self._register_in_processes if _processes_help(jobs, self.workers) else self._register
        for k, r in register(jobs, progress, "registering pairs"):
            results[k] = r.rms_mm
        rms = np.zeros((n, n))
        for (i, j), (a, b) in canon.items():
            rms[i, j] = rms[j, i] = 0.0 if a.key == b.key else results[(a.key, b.key)]
        computed = self.computed - before
        stats = {"pairs": len(canon), "computed": computed, "cached": len(canon) - computed,
                 "seconds": time.perf_counter() - t0}
        return rms, stats


def _processes_help(jobs, workers: int) -> bool:
    """Worker processes for a batch large enough to pay for starting them, unless this is already a worker
    process (of validate's folds, a method pool): its siblings keep the other cores busy."""
    import multiprocessing as mp

    return workers > 1 and len(jobs) >= PROCESS_MIN_PAIRS and mp.parent_process() is None


def _pair_cost(a: Cloud, b: Cloud, p: CPDParams) -> float:
    """Relative cost of `register_pair`: the EM of each start rotation (coarse points x coarse points) and the
    k-d tree work of the polish and the score (measured: ~8 EM point pairs cost as much as one scored point)."""
    starts = min(p.coarse_rotations, len(start_angles(a, b, p.n_rotations)))
    return starts * len(a.coarse_mm) * len(b.coarse_mm) + 8.0 * (len(a.points_mm) + len(b.points_mm))


def _chunks(jobs, workers: int, p: CPDParams) -> list[list]:
    """The jobs, costliest first, cut into chunks of a decreasing share of what is left: few hand-overs at the
    start, single pairs at the end."""
    costs = [_pair_cost(*ab, p) for _, ab in jobs]
    order = sorted(range(len(jobs)), key=lambda i: -costs[i])  # stable: equal costs keep their order
    jobs, costs = [jobs[i] for i in order], [costs[i] for i in order]
    left, chunks, i = float(sum(costs)), [], 0
    while i < len(jobs):
        target, size, acc = left / (4 * workers), 0, 0.0
        while i + size < len(jobs) and (size == 0 or acc + costs[i + size] <= target):
            acc += costs[i + size]
            size += 1
        chunks.append(jobs[i:i + size])
        left -= acc
        i += size
    return chunks


def _cloud_arrays(c: Cloud) -> tuple:
    return c.points_mm, c.coarse_mm, c.refine_mm, c.screen_mm, c.symmetry


_WORKER_CLOUDS: dict = {}  # in a worker process: (key, settings key) -> Cloud, with the k-d trees it built


def _register_chunk(item) -> list[tuple[str, str, PairResult]]:
    """In a worker process: register a chunk of canonical pairs (rustcpd single-threaded: one pair per core)."""
    settings, cpd_params, keys, arrays = item
    if len(_WORKER_CLOUDS) > 256:  # another settings' or dataset's clouds: start afresh
        _WORKER_CLOUDS.clear()
    for key, arr in arrays.items():
        if (key, settings) not in _WORKER_CLOUDS:
            _WORKER_CLOUDS[(key, settings)] = Cloud(key, *arr)
    out = []
    for ka, kb in keys:
        r = register_pair(_WORKER_CLOUDS[(ka, settings)], _WORKER_CLOUDS[(kb, settings)], cpd_params,
                          parallel=False)
        out.append((ka, kb, r))
    return out
