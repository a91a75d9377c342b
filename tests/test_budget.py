"""A method past its time or memory budget is cancelled for real (its worker process is killed, its memory freed)
with a clear error; the other methods answer, from a worker started in its place."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from workbench import assess
from workbench.budget import Budget, MethodPool
from workbench.geometry import Geometry
from workbench.gripper import get as get_gripper
from workbench.methods import Method
from workbench.hookspecs import hookimpl
from workbench.plugins import get_manager


class Quick(Method):
    name = "budget-quick"
    description = "test: C = 0.3 at once"

    def predict(self, grid, gripper, state, dp_bar=None):
        return self.answer(0.3, gripper, dp_bar, {"pid": os.getpid()})


class _Beat:
    """The test's files, in a folder named by the environment: a worker started clean (workbench.budget) imports
    this module anew, and gets the parent's environment, not what the test set in its own memory."""

    def __get__(self, obj, cls) -> Path:
        return Path(os.environ[BEAT_DIR]) / f"{cls.__name__.lower()}.beat"


BEAT_DIR = "WORKBENCH_TEST_BEAT_DIR"


class Sleeper(Method):
    """Works (a heartbeat file grows every 20 ms) far past any test's time budget."""

    name = "budget-sleeper"
    description = "test: works for a minute"
    beat = _Beat()

    def predict(self, grid, gripper, state, dp_bar=None):
        Sleeper.beat.with_suffix(".pid").write_text(str(os.getpid()))
        for _ in range(3000):
            with open(Sleeper.beat, "a") as fh:
                fh.write(".")
            time.sleep(0.02)
        return self.answer(0.9, gripper, dp_bar)


class Nap(Method):
    name = "budget-nap"
    description = "test: answers after 0.3 s"

    def predict(self, grid, gripper, state, dp_bar=None):
        time.sleep(0.3)
        Sleeper.beat.with_suffix(".nap").write_text(str(os.getpid()))
        return self.answer(0.2, gripper, dp_bar)


class Hog(Method):
    """Asks for 2 GiB, touched (so it would be resident), far past a small memory budget."""

    name = "budget-hog"
    description = "test: allocates 2 GiB"
    beat = _Beat()

    def predict(self, grid, gripper, state, dp_bar=None):
        Hog.beat.with_suffix(".pid").write_text(str(os.getpid()))
        block = np.ones(2 << 30, np.uint8)
        return self.answer(float(block[0]) * 0.5, gripper, dp_bar)


class _Plugin:
    @hookimpl
    def workbench_register_methods(self, register):
        for m in (Quick, Sleeper, Nap, Hog):
            register(m)


@pytest.fixture
def test_methods(tmp_path, monkeypatch):
    monkeypatch.setenv(BEAT_DIR, str(tmp_path))
    plugin = _Plugin()
    get_manager().register(plugin, name="test-budget")
    yield
    get_manager().unregister(plugin)


def plate() -> Geometry:
    import trimesh

    box = trimesh.creation.box((120.0, 120.0, 10.0))
    return Geometry(np.asarray(box.vertices, float), np.asarray(box.faces), source="plate")


def _until(condition, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < end:
        time.sleep(0.01)


def gone(pid: int) -> bool:
    return not Path(f"/proc/{pid}").exists()


def test_a_method_past_the_time_budget_is_killed_and_the_next_answers_from_a_new_worker(test_methods):
    g = get_gripper("default")
    geom = plate()
    with MethodPool(1, Budget(time_s=1.0, memory_gib=None)) as pool:
        pred, _ = pool.predict(Quick(), geom, g)
        first_worker = pred.details["pid"]
        t0 = time.monotonic()
        pred, _ = pool.predict(Sleeper(), geom, g)
        waited = time.monotonic() - t0
        assert pred.error == "cancelled: ran past 1 s (the time budget, budget.time_s)"
        assert pred.c_combined is None and 1.0 <= waited < 5.0
        pid = int(Sleeper.beat.with_suffix(".pid").read_text())
        assert pid == first_worker and gone(pid)  # killed and reaped: its memory is the machine's again
        size = Sleeper.beat.stat().st_size
        time.sleep(0.3)
        assert Sleeper.beat.stat().st_size == size  # its work stopped
        pred, _ = pool.predict(Quick(), geom, g)
        assert pred.error is None and pred.c_combined == pytest.approx(0.3)
        assert pred.details["pid"] != first_worker and pool.replaced == 1


def test_a_method_past_the_memory_budget_is_cancelled_and_its_worker_replaced(test_methods):
    g = get_gripper("default")
    geom = plate()
    with MethodPool(1, Budget(time_s=60.0, memory_gib=0.5)) as pool:
        t0 = time.monotonic()
        pred, _ = pool.predict(Hog(), geom, g)
        assert pred.error == "cancelled: over 0.5 GiB (the memory budget, budget.memory_gib)"
        assert time.monotonic() - t0 < 30  # refused at the allocation, not at the deadline
        assert gone(int(Hog.beat.with_suffix(".pid").read_text()))
        pred, used = pool.predict(Quick(), geom, g)
        assert pred.c_combined == pytest.approx(0.3) and pool.replaced == 1
        assert used == [Quick().grid_params(g)]  # the grid it answered on, for the caller's picture


def test_assess_with_a_pool_answers_every_method_and_cancels_only_the_slow_one(test_methods):
    g = get_gripper("default")
    geom = plate()
    methods = assess.instantiate(["budget-quick", "budget-sleeper", "permeability", "budget-quick"])
    with MethodPool(1, Budget(time_s=1.0)) as pool:
        res = assess.assess(geom, g, methods, options=assess.Options(gate=False), pool=pool)
        inproc = assess.assess(geom, g, assess.instantiate(["permeability"]), options=assess.Options(gate=False))
    preds = res["predictions"]
    assert preds["budget-sleeper"].error.startswith("cancelled: ran past 1 s")
    assert preds["budget-quick"].c_combined == pytest.approx(0.3)
    assert preds["permeability"].graspable == inproc["predictions"]["permeability"].graspable
    assert preds["permeability"].details["s_a_permeability"] == inproc["predictions"]["permeability"].details[
        "s_a_permeability"]


def test_work_a_cancelled_run_left_is_killed_when_new_work_needs_its_worker(test_methods):
    import threading

    g = get_gripper("default")
    stop = threading.Event()
    with MethodPool(1, Budget(time_s=None)) as pool:
        # cancelled (from another thread, as the TUI's) once the sleeper works: its worker may start clean
        threading.Thread(target=lambda: _until(Sleeper.beat.exists) or stop.set(), daemon=True).start()
        assert pool.predict(Sleeper(), plate(), g, cancelled=stop.is_set) is None
        pid = int(Sleeper.beat.with_suffix(".pid").read_text())
        assert not gone(pid)  # nothing waits for its place yet: a short answer would keep the worker warm
        pred, _ = pool.predict(Quick(), plate(), g)  # the new run's method
        assert pred.c_combined == pytest.approx(0.3) and pred.details["pid"] != pid
        assert gone(pid) and pool.replaced == 1


def test_a_cancelled_call_that_soon_finishes_keeps_its_warm_worker(test_methods):
    g = get_gripper("default")
    with MethodPool(1, Budget(time_s=None)) as pool:
        pid = pool.predict(Quick(), plate(), g)[0].details["pid"]
        t0 = time.monotonic()
        assert pool.predict(Nap(), plate(), g, cancelled=lambda: time.monotonic() - t0 > 0.1) is None
        pred, _ = pool.predict(Quick(), plate(), g)  # waits for the nap, in the same worker
        assert pred.details["pid"] == pid and pool.replaced == 0
        assert Sleeper.beat.with_suffix(".nap").read_text() == str(pid)  # the nap did finish there


def test_the_budget_comes_from_the_workspace_settings_and_flags_override_it(tmp_path, monkeypatch):
    from workbench.errors import WorkbenchError
    from workbench.workspace import save_setting

    monkeypatch.setenv("WORKBENCH_HOME", str(tmp_path / "home"))
    assert Budget.from_settings() == Budget(180.0, 4.0)
    save_setting("budget.time_s", 30)
    save_setting("budget.memory_gib", 0)
    assert Budget.from_settings() == Budget(30.0, None)  # 0: no limit
    assert Budget.from_settings(time_s=5, memory_gib=2) == Budget(5.0, 2.0)
    save_setting("budget.time_s", "soon")
    with pytest.raises(WorkbenchError, match="budget.time_s: 'soon' is not a number"):
        Budget.from_settings()


def test_predict_reports_the_cancelled_method_and_the_others(test_methods, cli, tmp_path):
    import trimesh

    part = tmp_path / "plate.stl"
    trimesh.creation.box((120, 120, 10)).export(part)
    t0 = time.monotonic()
    r = cli("predict", part, "-m", "budget-sleeper", "-m", "budget-quick", "--time-budget", "1", "--json",
            "--no-record", "--no-gate")
    assert time.monotonic() - t0 < 30
    import json

    assert r.returncode == 0, r.stderr
    preds = json.loads(r.stdout)[0]["predictions"]
    assert preds["budget-sleeper"]["error"].startswith("cancelled: ran past 1 s")
    assert preds["budget-quick"]["c_combined"] == pytest.approx(0.3)


class Trained(Method):
    """Fitted on the training set: C = 0.1 per training object (so the answer says which set it saw)."""

    name = "budget-trained"
    description = "test: fitted on the store's training set"
    needs_training = True

    def fit(self, training, gripper, progress=None):
        return {"n": len(training)}

    def predict(self, grid, gripper, state, dp_bar=None):
        return self.answer(0.1 * state["n"], gripper, dp_bar)


def test_a_worker_fits_on_the_training_set_the_parent_read_and_never_opens_the_database(fresh_home, tmp_path,
                                                                                          monkeypatch):
    """A forked worker that opened SQLite could hang for good on a mutex another thread of the parent held at the
    fork (the TUI's first-use build writes the database while methods start): the parent reads the training set
    and sends it."""
    import trimesh

    from workbench.store import Store
    from workbench.store import transactions

    with Store() as s:
        s.add_dataset("mine")
        for name, side in (("a", 120), ("b", 130)):
            trimesh.creation.box((side, side, 10)).export(tmp_path / f"{name}.stl")
            s.add_object("mine", name, tmp_path / f"{name}.stl", category="flat", split="training")
            s.set_c_combined(name, "default", 0.3, source="paper", dataset="mine")
    parent, real_init = os.getpid(), transactions.Database.__init__

    def parent_only(self, *args, **kwargs):
        if os.getpid() != parent:
            raise AssertionError("a method's worker opened the results database")
        real_init(self, *args, **kwargs)

    monkeypatch.setattr(transactions.Database, "__init__", parent_only)
    g = get_gripper("default")
    pool = MethodPool(1, Budget(30, 0))
    try:
        pred, _ = pool.predict(Trained(), plate(), g, options=assess.Options(gate=False))
    finally:
        pool.close()
    assert pred.error is None
    assert pred.c_combined == pytest.approx(0.2)


def test_warm_starts_every_worker_once_and_they_answer(test_methods):
    g = get_gripper("default")
    pool = MethodPool(2, Budget(30, 0))
    try:
        pool.warm()
        pids = pool.pids()
        assert len(pids) == 2 and all(not gone(p) for p in pids)
        pool.warm()  # already warm: nothing new
        assert pool.pids() == pids
        pred, _ = pool.predict(Quick(), plate(), g, options=assess.Options(gate=False))
        assert pred.c_combined == pytest.approx(0.3) and pred.details["pid"] in pids
    finally:
        pool.close()


class CountedFit(Method):
    """Fitted on the training set, each fit a line in the test's file (which process fitted, on how many)."""

    name = "budget-counted"
    description = "test: C = 0.1 per training object, fits counted"
    needs_training = True
    beat = _Beat()

    def fit(self, training, gripper, progress=None):
        with open(CountedFit.beat, "a") as fh:
            fh.write(f"{os.getpid()} {len(training)}\n")
        return {"n": len(training)}

    def predict(self, grid, gripper, state, dp_bar=None):
        return self.answer(0.1 * state["n"], gripper, dp_bar, {"pid": os.getpid()})


@pytest.mark.parametrize("start", ["fork", "forkserver"])
def test_workers_prepared_as_they_start_have_their_states_before_any_part(fresh_home, monkeypatch, tmp_path, start):
    """A new worker's first answers worked out every state (cpd's clouds, a stacked method's bases) on the
    operator's clock: warmed with `prepare`, each worker fits once as it starts, on the training set the parent
    reads, and its answers fit nothing again; a state that cannot be had then is left to the method's own call."""
    monkeypatch.setenv(BEAT_DIR, str(tmp_path))
    reads = []

    def training(g):
        reads.append(1)
        return _made_up_training(4)

    def no_training(g):
        from workbench.errors import WorkbenchError

        raise WorkbenchError("the training dataset is not built yet")

    g = get_gripper("default")
    with MethodPool(2, Budget(60, 0), start=start) as pool:
        pool.warm(([CountedFit(), Quick()], g), training=training)
        fits = CountedFit.beat.read_text().split("\n")[:-1]
        assert sorted(int(line.split()[0]) for line in fits) == sorted(pool.pids())  # each worker, once, at start
        assert all(line.split()[1] == "4" for line in fits) and len(reads) == 2
        for scope in ("a", "b"):
            pred, _ = pool.predict(CountedFit(), plate(), g, options=assess.Options(gate=False), scope=scope,
                                   training=training)
            assert pred.error is None and pred.c_combined == pytest.approx(0.4)
        assert CountedFit.beat.read_text().split("\n")[:-1] == fits  # no fit again
    CountedFit.beat.unlink()
    with MethodPool(1, Budget(60, 0), start=start) as pool:
        pool.warm(([CountedFit()], g), training=no_training)  # nothing to fit on yet: started, not prepared
        assert len(pool.pids()) == 1 and not CountedFit.beat.exists()
        pred, _ = pool.predict(CountedFit(), plate(), g, options=assess.Options(gate=False), training=training)
        assert pred.c_combined == pytest.approx(0.4) and CountedFit.beat.exists()


# ------------------------------------------------------------------ workers that start clean
def _no_geometry():
    raise AssertionError("the test's training objects have no geometry")


def _made_up_training(n: int):
    from workbench.methods import TrainingObject, TrainingSet

    return TrainingSet([TrainingObject(f"obj{i}", "flat", 0.3, f"hash{i}", _no_geometry) for i in range(n)], "test")


class Stacked(Method):
    """Combines a base method that needs training, as ensemble's bases (cpd) do: the base's state is fitted in
    the worker during this method's call, on the training set the worker asks the parent for."""

    name = "budget-stacked"
    description = "test: C = 0.1 per training object of its base"

    def predict(self, grid, gripper, state, dp_bar=None):
        base = assess.state_for(Trained(), gripper)
        return self.answer(0.1 * base["n"], gripper, dp_bar, {"pid": os.getpid()})


@pytest.mark.parametrize("start", ["fork", "forkserver"])
def test_a_stacked_methods_base_fits_in_the_worker_on_the_training_set_the_parent_reads(fresh_home, monkeypatch,
                                                                                         start):
    """Nothing in the worker opens the results database, not even for a base method's fit: the training set the
    parent's `training.training_set` gives is the one the base is fitted on (3 objects here; the workspace has none),
    and the database file was never made."""
    from workbench import training
    from workbench.store.transactions import DB_NAME

    reads = []
    monkeypatch.setattr(training, "training_set", lambda g, dataset=None: reads.append(1) or _made_up_training(3))
    g = get_gripper("default")
    with MethodPool(1, Budget(60, 0), start=start) as pool:
        pred, _ = pool.predict(Stacked(), plate(), g, options=assess.Options(gate=False), scope="one")
        again, _ = pool.predict(Stacked(), plate(), g, options=assess.Options(gate=False), scope="one")
    assert pred.error is None and pred.c_combined == pytest.approx(0.3)
    assert again.c_combined == pytest.approx(0.3) and pred.details["pid"] != os.getpid()
    assert len(reads) == 1  # once per scope
    assert not (fresh_home / DB_NAME).exists()


def test_a_method_that_cannot_have_its_training_set_says_why(fresh_home, monkeypatch):
    from workbench import training
    from workbench.errors import WorkbenchError

    def none(g, dataset=None):
        raise WorkbenchError("no dataset here (the test's)")

    monkeypatch.setattr(training, "training_set", none)
    with MethodPool(1, Budget(60, 0), start="forkserver") as pool:
        pred, _ = pool.predict(Stacked(), plate(), get_gripper("default"), options=assess.Options(gate=False))
    assert pred.error == "no dataset here (the test's)"


SLOW_MODULE = "budget_slow_import"


class Importer(Method):
    """Imports a module that, in the test's own process, another thread is half way through importing."""

    name = "budget-importer"
    description = "test: imports a module, C = its VALUE"

    def predict(self, grid, gripper, state, dp_bar=None):
        import importlib

        return self.answer(importlib.import_module(SLOW_MODULE).VALUE, gripper, dp_bar, {"pid": os.getpid()})


def test_a_worker_replaced_after_a_cancellation_while_another_thread_holds_an_import_lock_answers(
        test_methods, tmp_path, monkeypatch):
    """The TUI starts a worker whenever a cancelled run's worker is killed, while its other threads go on (a
    history write, a build). Forked then, the new worker inherited the lock of a module another thread was half
    way through importing, without that thread, and waited on it for good; started clean it answers."""
    import importlib
    import sys
    import threading

    go = tmp_path / "go"
    (tmp_path / f"{SLOW_MODULE}.py").write_text(
        "import os, time\nfrom pathlib import Path\n"
        f"if os.getpid() == {os.getpid()}:  # only in the test's process: its import waits for the test\n"
        f"    while not Path({str(go)!r}).exists():\n        time.sleep(0.01)\nVALUE = 0.4\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importer = threading.Thread(target=importlib.import_module, args=(SLOW_MODULE,), daemon=True)
    importer.start()
    try:
        while SLOW_MODULE not in sys.modules:  # the other thread is inside the import, holding its lock
            time.sleep(0.01)
        g = get_gripper("default")
        with MethodPool(1, Budget(time_s=20.0, memory_gib=None)) as pool:
            t0 = time.monotonic()
            assert pool.predict(Sleeper(), plate(), g, cancelled=lambda: time.monotonic() - t0 > 0.3) is None
            pred, _ = pool.predict(Importer(), plate(), g, options=assess.Options(gate=False))
            assert pool.replaced == 1  # the cancelled run's worker was killed for the new work's sake
        assert pred.error is None, pred.error
        assert pred.c_combined == pytest.approx(0.4)
    finally:
        go.touch()
        importer.join(10)
        sys.modules.pop(SLOW_MODULE, None)


def test_workers_started_clean_end_with_the_process_that_asked_for_them(tmp_path):
    """A killed TUI leaves no worker running on: a clean start's worker is the server's child, not the caller's,
    so it watches the caller itself."""
    import signal
    import subprocess
    import sys

    script = tmp_path / "caller.py"
    script.write_text("import sys, time\nfrom workbench.budget import MethodPool\n"
                      "if __name__ == '__main__':\n"
                      "    pool = MethodPool(2, start='forkserver')\n    pool.warm()\n"
                      "    print(*pool.pids(), flush=True)\n    time.sleep(120)\n")
    caller = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in caller.stdout.readline().split()]
        assert len(pids) == 2 and not any(gone(p) for p in pids)
    finally:
        caller.send_signal(signal.SIGKILL)
        caller.wait(10)
    _until(lambda: all(gone(p) for p in pids), 15.0)
    assert all(gone(p) for p in pids)


def test_a_worker_forks_only_from_a_process_without_other_threads(monkeypatch):
    """Forked beside a thread that may hold a lock (anything but the workbench's own pid watch), a worker starts
    clean instead; alone, or beside a batch worker's watch on its parent, it forks (milliseconds). The threads
    are this process's as the pool sees them (a test runner may have threads of its own)."""
    import threading

    from workbench import budget

    me = threading.current_thread()
    watch = threading.Thread(target=lambda: None, name="die-with-parent")
    other = threading.Thread(target=lambda: None, name="a-build")
    assert budget.start_method("spawn") == "spawn"
    monkeypatch.setattr(budget.threading, "enumerate", lambda: [me])
    assert budget.start_method() == "fork"
    monkeypatch.setattr(budget.threading, "enumerate", lambda: [me, watch])
    assert budget.start_method() == "fork"
    monkeypatch.setattr(budget.threading, "enumerate", lambda: [me, watch, other])
    assert budget.start_method() == budget.CLEAN_START
