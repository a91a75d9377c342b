"""The first verdict in a fresh workspace does not wait for the shipped dataset's build: methods with a stored
calibration answer while it runs, the methods fitted on it answer once it is done."""

from __future__ import annotations

import os
import threading

import trimesh

from test_tui import SIZE, cell_text, wait_until
from workbench.store import Store
from workbench.tui.app import WorkbenchApp


async def test_calibrated_methods_answer_while_the_first_use_build_runs(fresh_home, tmp_path, monkeypatch):
    from textual.widgets import DataTable

    import workbench.datasets as datasets

    trimesh.creation.box((200, 200, 10)).export(tmp_path / "plate.stl")
    release, started = threading.Event(), threading.Event()
    built = threading.Lock()

    main_pid = os.getpid()

    def slow_first_use(progress=None):  # the paper's 31 shapes take seconds: one object, behind a gate
        if os.getpid() == main_pid:  # the TUI's build; a method's worker process (forked, with a copy of the gate
            started.set()  # that nobody sets) asks only once the TUI's build is done
            assert release.wait(60)
        with built, Store() as s:
            if not s.list_datasets():
                s.add_dataset("mine")
                s.add_object("mine", "Flat surface", tmp_path / "plate.stl", category="flat", split="training")
                s.set_c_combined("Flat surface", "default", 0.3, source="paper", dataset="mine")

    monkeypatch.setattr(datasets, "ensure_training_data", slow_first_use)
    app = WorkbenchApp(file=str(tmp_path / "plate.stl"))
    async with app.run_test(size=SIZE) as pilot:
        table = app.screen.query_one("#methods", DataTable)
        await wait_until(pilot, lambda: table.row_count > 0 and cell_text(table, "acs", "c") != "pending",
                         what="acs from its stored calibration")
        await wait_until(pilot, started.is_set, what="the first-use build under way")
        assert cell_text(table, "acs", "grasp") in ("yes", "no")
        assert cell_text(table, "cpd", "c") == "pending"  # fitted on the dataset being built
        release.set()
        await wait_until(pilot, lambda: cell_text(table, "cpd", "c") != "pending", what="cpd after the build")


async def test_a_new_run_during_the_first_use_build_stops_the_old_runs_waits(fresh_home, tmp_path, monkeypatch):
    """The old run's methods waiting for the build (in their threads, or a stacked method's bases while it holds a
    method worker) waited on through F5 until the build ended: now a new run ends their waits at once."""
    from textual.widgets import DataTable

    import workbench.datasets as datasets
    from workbench.tui.assess import AssessScreen

    trimesh.creation.box((200, 200, 10)).export(tmp_path / "plate.stl")
    release, started = threading.Event(), threading.Event()
    main_pid = os.getpid()

    def slow_first_use(progress=None):
        if os.getpid() == main_pid:
            started.set()
            assert release.wait(60)
        with Store() as s:
            if not s.list_datasets():
                s.add_dataset("mine")
                s.add_object("mine", "Flat surface", tmp_path / "plate.stl", category="flat", split="training")
                s.set_c_combined("Flat surface", "default", 0.3, source="paper", dataset="mine")

    gave_up = []
    built = AssessScreen._training_built

    def spy(self, worker):
        done = built(self, worker)
        if not done:
            gave_up.append(worker)
        return done

    monkeypatch.setattr(datasets, "ensure_training_data", slow_first_use)
    monkeypatch.setattr(AssessScreen, "_training_built", spy)
    app = WorkbenchApp(file=str(tmp_path / "plate.stl"))
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        table = screen.query_one("#methods", DataTable)
        await wait_until(pilot, started.is_set, what="the first-use build under way")
        first = screen._run_id
        screen.action_run()  # F5: the same part again while the build runs
        await wait_until(pilot, lambda: gave_up, what="the first run's waiting methods giving up")
        assert screen._run_id == first + 1
        release.set()
        await wait_until(pilot, lambda: screen._order and len(screen._predictions) == len(screen._order),
                         what="every method of the new run")
        assert cell_text(table, "cpd", "c") not in ("pending", "")
