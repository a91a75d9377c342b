"""The one array cache methods keep geometry-derived tables in: memory, then disk, then a build; atomic files; a
damaged or stale file is rebuilt, never trusted."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from workbench import cache


def test_built_once_then_from_memory_then_from_disk(fresh_home):
    calls = []

    def build():
        calls.append(1)
        return {"a": np.arange(3.0), "b": np.eye(2)}

    key = cache.array_key("hash", "params", {"z": [1, 2]})
    first = cache.get_or_build("t", key, build)
    again = cache.get_or_build("t", key, build)
    assert calls == [1] and again is first
    cache.clear_memory("t")
    disk = cache.get_or_build("t", key, build)
    assert calls == [1] and np.array_equal(disk["b"], np.eye(2)) and disk is not first
    assert [p.name for p in (fresh_home / "cache" / "t").rglob("*")] == [key[:2], f"{key}.npz"]


def test_a_single_array_comes_back_as_an_array(fresh_home):
    key = cache.array_key("one")
    cache.get_or_build("t", key, lambda: np.ones((2, 3), np.float32))
    cache.clear_memory()
    value = cache.get_or_build("t", key, lambda: pytest.fail("rebuilt"))
    assert isinstance(value, np.ndarray) and value.dtype == np.float32 and value.shape == (2, 3)


@pytest.mark.parametrize("damage", [b"", b"not a zip file", None])
def test_a_damaged_or_stale_file_is_rebuilt(fresh_home, damage):
    key = cache.array_key("d")
    cache.get_or_build("t", key, lambda: np.zeros(4))
    cache.clear_memory()
    path = cache.array_path("t", key)
    if damage is not None:
        path.write_bytes(damage)
    # None: a readable file of an older shape, which the check rejects
    value = cache.get_or_build("t", key, lambda: np.full(5, 7.0), check=lambda v: v.shape == (5,))
    assert np.array_equal(value, np.full(5, 7.0))
    cache.clear_memory()
    assert np.array_equal(cache.cached_array("t", key), np.full(5, 7.0))  # the rebuilt one was written


def test_a_failing_build_leaves_no_file(fresh_home):
    key = cache.array_key("boom")
    with pytest.raises(ZeroDivisionError):
        cache.get_or_build("t", key, lambda: 1 / 0)
    assert not cache.array_path("t", key).exists()
    assert list((fresh_home / "cache" / "t").rglob("*.tmp")) == []


def test_threads_asking_for_one_key_build_it_once(fresh_home):
    calls, out = [], []
    gate = threading.Event()

    def build():
        calls.append(1)
        gate.wait(1.0)
        return np.arange(10)

    key = cache.array_key("threads")
    threads = [threading.Thread(target=lambda: out.append(cache.get_or_build("t", key, build))) for _ in range(4)]
    for t in threads:
        t.start()
    gate.set()
    for t in threads:
        t.join()
    assert calls == [1] and len(out) == 4 and all(v is out[0] for v in out)


def test_memory_is_bounded_by_bytes_and_keeps_the_recent(fresh_home, monkeypatch):
    monkeypatch.setattr(cache, "MEMORY_MAX_BYTES", 3 * 800)
    cache.clear_memory()
    keys = [cache.array_key("m", i) for i in range(4)]
    for k in keys:
        cache.get_or_build("t", k, lambda: np.zeros(100))  # 800 bytes each
    assert cache._recall((str(fresh_home), "t", keys[0])) is None  # the oldest left memory ...
    assert cache.cached_array("t", keys[0]) is not None  # ... not the disk
    assert cache._recall((str(fresh_home), "t", keys[3])) is not None
