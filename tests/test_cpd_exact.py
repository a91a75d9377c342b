"""cpd's speed-ups of issue 15 give the same pair results to the bit: the score's distances from pykdtree against
scipy's k-d trees (what the code did before), and pairs registered in worker processes (rustcpd single-threaded)
against pairs registered in threads (rustcpd multi-threaded)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from workbench_cpd import pairs as pairs_mod, registration
from workbench_cpd.clouds import Cloud, rotation_z
from workbench_cpd.pairs import Engine, PairCache, _chunks, _pair_cost
from workbench_cpd.registration import pose_rms, register_pair, register_reference

from test_cpd import cloud_of, geoms, gripper, method  # noqa: F401 - geoms is a fixture

SHAPES = ["plate", "edge_vex_90", "cyl_cave_40", "cone_vex", "corrugated", "steps", "ramp_bump"]


@pytest.fixture(scope="module")
def clouds(geoms):  # noqa: F811
    return [cloud_of(geoms[name]) for name in SHAPES]


def _same(r1, r2) -> bool:
    return (r1.rms_mm == r2.rms_mm and r1.rotation_deg == r2.rotation_deg and r1.registrations == r2.registrations
            and np.array_equal(r1.matrix, r2.matrix) and np.array_equal(r1.translation, r2.translation))


def _scipy_trees(monkeypatch):
    """The trees as they were before pykdtree: scipy's, the scoring clouds' built unbalanced with larger leaves,
    the others with scipy's defaults."""
    def distance_tree(self, which="points"):
        key = ("scipy", which)
        if key not in self._trees:
            kw = {"leafsize": 32, "compact_nodes": False, "balanced_tree": False} if which == "points" else {}
            self._trees[key] = cKDTree(getattr(self, f"{which}_mm"), **kw)
        return self._trees[key]

    monkeypatch.setattr(Cloud, "distance_tree", distance_tree)
    # and the polish's neighbours straight from scipy's tree
    monkeypatch.setattr(registration, "nearest", lambda cloud, which, q: cloud.tree(which).query(q))


def test_score_distances_are_scipys_to_the_bit(clouds, monkeypatch):
    rng = np.random.default_rng(7)
    poses = [(rotation_z(float(rng.uniform(0, 360))), rng.normal(0, s, 3))
             for s in (0.2, 3.0, 25.0) for _ in range(4)]  # near, and far from the other surface (wide searches)
    for (a, b), which in itertools.product(itertools.combinations(clouds, 2), ("points", "refine", "coarse")):
        for m, t in poses:
            fast = pose_rms(a, b, m, t, which)
            q = getattr(a, f"{which}_mm") @ m + t
            assert np.array_equal(b.distance_tree(which).query(q)[0], cKDTree(getattr(b, f"{which}_mm")).query(q)[0])
            with monkeypatch.context() as mp:
                _scipy_trees(mp)
                assert pose_rms(a, b, m, t, which) == fast


def test_pair_results_are_the_ones_before(clouds, monkeypatch):
    p = method().cpd_params()
    for a, b in list(itertools.combinations(clouds, 2))[::2]:
        a, b = Engine.canonical(a, b)
        new = register_pair(a, b, p)
        with monkeypatch.context() as mp:
            _scipy_trees(mp)
            before = register_pair(a, b, p)
        assert _same(new, before)
        assert _same(register_pair(a, b, p, parallel=False), new)  # rustcpd one thread or its pool: the same
    for a, b in list(itertools.combinations(clouds, 2))[1:4]:  # the slow reference polishes and scores alike
        new = register_reference(a, b, p)
        with monkeypatch.context() as mp:
            _scipy_trees(mp)
            assert _same(register_reference(a, b, p), new)


def test_matrix_in_worker_processes_is_the_matrix_in_threads(clouds, tmp_path, monkeypatch):
    m = method()
    g = gripper()
    threads = Engine(m.grid_params().key(), m.cloud_params(g), m.cpd_params(), cache=PairCache(tmp_path / "t.sqlite"))
    rms_t, _ = threads.matrix(clouds)
    monkeypatch.setattr(pairs_mod, "PROCESS_MIN_PAIRS", 2)
    used = []
    real = Engine._register_in_processes
    monkeypatch.setattr(Engine, "_register_in_processes", lambda self, *a, **k: used.append(1) or real(self, *a, **k))
    procs = Engine(m.grid_params().key(), m.cloud_params(g), m.cpd_params(), cache=PairCache(tmp_path / "p.sqlite"))
    rms_p, stats = procs.matrix(clouds)
    assert used and stats["computed"] == len(clouds) * (len(clouds) - 1) // 2
    assert np.array_equal(rms_p, rms_t)
    # every pair result the same as in one thread, pose included
    jobs = [((a.key, b.key), (a, b)) for a, b in (Engine.canonical(x, y) for x, y in itertools.combinations(clouds, 2))]
    in_procs = dict(procs._register_in_processes(jobs))
    for k, (a, b) in jobs:
        assert _same(in_procs[k], register_pair(a, b, m.cpd_params()))
    # and the second matrix reads every pair from the cache written from the workers' results
    _, again = Engine(m.grid_params().key(), m.cloud_params(g), m.cpd_params(),
                      cache=PairCache(tmp_path / "p.sqlite")).matrix(clouds)
    assert again["computed"] == 0


def test_chunks_keep_every_job_once_in_order_and_shrink(clouds):
    p = method().cpd_params()
    jobs = [((a.key, b.key), (a, b)) for a, b in itertools.combinations(clouds, 2)]
    jobs.sort(key=lambda j: -_pair_cost(*j[1], p))
    chunks = _chunks(jobs, 2, p)
    assert [j for c in chunks for j in c] == jobs
    assert len(chunks[0]) >= len(chunks[-1]) == 1 and all(chunks)


def test_pykdtree_runs_one_thread_and_leaves_the_environment_alone():
    """Its OpenMP pool would start threads that a forked worker does not have (and oversubscribe the cores)."""
    import subprocess
    import sys

    code = ("import os, numpy as np\n"
            "threads = lambda: [l for l in open('/proc/self/status') if l.startswith('Threads:')][0].split()[1]\n"
            "before = threads()\n"
            "from workbench_cpd.clouds import _pykdtree\n"
            "tree = _pykdtree().KDTree(np.random.default_rng(0).random((50000, 3)))\n"
            "tree.query(np.random.default_rng(1).random((50000, 3)))\n"
            "print(os.environ.get('OMP_NUM_THREADS'), threads() == before)\n")
    env = {k: v for k, v in __import__("os").environ.items() if k != "OMP_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    assert out.split() == ["None", "True"]


def _helps_in_a_worker(n):
    return pairs_mod._processes_help([None] * n, 2)


def test_a_worker_process_registers_its_matrix_in_threads():
    """No pool of pools: a matrix asked in a worker (validate's folds, a method pool) stays in that worker."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    n = pairs_mod.PROCESS_MIN_PAIRS
    assert pairs_mod._processes_help([None] * n, 2) and not pairs_mod._processes_help([None] * (n - 1), 2)
    assert not pairs_mod._processes_help([None] * n, 1)
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as ex:
        assert ex.submit(_helps_in_a_worker, n).result() is False
