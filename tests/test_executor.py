"""The executor interface: local processes and Dask give the same results; a failing task does not stop others."""

from __future__ import annotations

import json
import math

import pytest

from workbench.executor import TaskError, get_executor


def square_root(x):
    if x < 0:
        raise ValueError(f"{x} is negative")
    return math.sqrt(x)


ITEMS = [4.0, 2.0, -1.0, 9.0, 0.5]


def expected():
    return [2.0, math.sqrt(2.0), None, 3.0, math.sqrt(0.5)]


def _check(results):
    for got, want in zip(results, expected()):
        if want is None:
            assert isinstance(got, TaskError) and "negative" in got.error
        else:
            assert got == want  # bit for bit: the same function on the same input


def test_serial_and_local_processes():
    with get_executor("serial") as ex:
        _check(ex.map(square_root, ITEMS))
    with get_executor("local", jobs=2) as ex:
        _check(ex.map(square_root, ITEMS))
        assert ex.workers == 2


def test_dask_local_cluster_on_loopback_gives_the_same_results():
    pytest.importorskip("distributed")
    with get_executor("dask", jobs=2) as ex:
        _check(ex.map(square_root, ITEMS))


def test_batch_prediction_streams_lines_and_reports_bad_files(tmp_path, cli, shapes_dir):
    import shutil

    for name in ("plate.stl", "square60.stl"):
        shutil.copy(shapes_dir / name, tmp_path / name)
    (tmp_path / "broken.stl").write_bytes(b"not an stl at all")
    (tmp_path / "notes.txt.md").write_text("ignored: not a geometry extension")
    r = cli("predict", tmp_path, "--jobs", "2", "--json", "--method", "permeability")
    assert r.returncode == 2  # one part failed
    lines = [json.loads(ln) for ln in r.stdout.splitlines()]
    assert len(lines) == 3
    by_name = {ln["file"].rsplit("/", 1)[-1]: ln for ln in lines}
    assert "error" in by_name["broken.stl"] and "broken.stl" in by_name["broken.stl"]["error"]
    assert by_name["plate.stl"]["predictions"]["permeability"]["graspable"] is True
    assert by_name["square60.stl"]["predictions"]["permeability"]["graspable"] is False


def _worker_settings(dask_worker):
    import os

    return "profile" in dask_worker.periodic_callbacks, os.environ.get("MALLOC_TRIM_THRESHOLD_")


def test_dask_local_cluster_workers_run_without_the_profiler():
    """The profiler and the nanny's tiny malloc trim threshold made tasks ~40 % slower (bench_batch.py)."""
    pytest.importorskip("distributed")
    with get_executor("dask", jobs=1) as ex:
        settings = ex.client.run(_worker_settings)
    assert settings and all(s == (False, str(128 * 1024 * 1024)) for s in settings.values())
