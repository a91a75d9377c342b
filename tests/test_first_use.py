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
