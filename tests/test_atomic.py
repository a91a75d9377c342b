"""Atomic writes: threads writing the same cache entry at once (the TUI runs every method in its own thread, and
`ensemble` fits `cpd` as well) all succeed, and a reader only ever sees a whole file."""

from __future__ import annotations

import threading

import numpy as np

from workbench.atomic import atomic_path, write_bytes


def test_threads_writing_the_same_file_all_succeed_and_leave_one_whole_file(tmp_path):
    path = tmp_path / "entry.npz"
    payloads = [np.full(50_000, i, dtype=np.int32) for i in range(6)]
    start, errors = threading.Barrier(len(payloads)), []

    def writer(a):
        start.wait()
        try:
            for _ in range(20):
                with atomic_path(path) as tmp, open(tmp, "wb") as fh:
                    np.savez(fh, a=a)
        except Exception as exc:  # noqa: BLE001 - collected for the assertion
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(a,)) for a in payloads]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    with np.load(path) as z:
        a = z["a"]
    assert any(np.array_equal(a, p) for p in payloads)
    assert [p.name for p in tmp_path.iterdir()] == ["entry.npz"]  # no temporary file left behind


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "settings.json"
    write_bytes(path, b"old")
    try:
        with atomic_path(path) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("killed mid-write")
    except RuntimeError:
        pass
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["settings.json"]
