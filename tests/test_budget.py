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


class Sleeper(Method):
    """Works (a heartbeat file grows every 20 ms) far past any test's time budget."""

    name = "budget-sleeper"
    description = "test: works for a minute"
    beat: Path | None = None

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
    beat: Path | None = None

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
def test_methods(tmp_path):
    Sleeper.beat = tmp_path / "sleeper.beat"
    Hog.beat = tmp_path / "hog.beat"
    plugin = _Plugin()
    get_manager().register(plugin, name="test-budget")
    yield
    get_manager().unregister(plugin)


def plate() -> Geometry:
    import trimesh

    box = trimesh.creation.box((120.0, 120.0, 10.0))
    return Geometry(np.asarray(box.vertices, float), np.asarray(box.faces), source="plate")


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
        threading.Timer(0.5, stop.set).start()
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
