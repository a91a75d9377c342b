"""The Data screen at 80 × 24: the dataset choice offers "none" only while there is no dataset, choosing a dataset
refreshes the object list, its status and the picture together, and every column of the object list is readable."""

from __future__ import annotations

import pytest
import trimesh

from test_tui import SIZE, busy, cell_text, plain, settle, switch_to, wait_until
from workbench.store import Store
from workbench.tui.app import WorkbenchApp

# long names as the paper's (up to 30 characters), its longest category, both splits
LONG = [(f"Edged corrugated surface {10 + i} mm", "tetrahedron" if i % 2 else "corrugated",
         "validation" if i % 3 == 0 else "training") for i in range(20)]


@pytest.fixture
def two_datasets(fresh_home, tmp_path):
    parts = tmp_path / "parts"
    parts.mkdir()
    trimesh.creation.box((200, 200, 10)).export(parts / "plate.stl")
    trimesh.creation.cylinder(40, 30).export(parts / "cyl80.stl")
    with Store() as s:
        s.add_dataset("long")
        for i, (name, cat, split) in enumerate(LONG):
            s.add_object("long", name, parts / "plate.stl", category=cat, split=split)
            s.set_c_combined(name, "default", 0.1 + 0.01 * i, source="test", dataset="long")
        s.add_dataset("one")
        s.add_object("one", "cyl80", parts / "cyl80.stl", category="round", split="training")
    return fresh_home


def options(select) -> list[str]:
    """The entries the dataset choice offers, as its list shows them."""
    from textual.widgets._select import SelectOverlay

    overlay = select.query_one(SelectOverlay)
    return [str(overlay.get_option_at_index(i).prompt) for i in range(overlay.option_count)]


async def open_data(pilot, app):
    screen = await switch_to(pilot, app, "5")
    await wait_until(pilot, lambda: plain(screen.query_one("#status")) and not busy(screen), what="the data screen")
    await settle(pilot)  # laid out
    return screen


async def choose(pilot, select, index: int):
    """Open the dataset list and pick entry `index` with the keyboard, as an operator does; back once the screen
    has followed the choice."""
    select.focus()
    await pilot.press("enter")
    await wait_until(pilot, lambda: select.expanded, what="the dataset list open")
    await pilot.press("home", *["down"] * index, "enter")
    await wait_until(pilot, lambda: not select.expanded, what="the dataset list closed")
    await settle(pilot)
    await wait_until(pilot, lambda: not busy(select.screen), what="the screen following the choice")


async def test_the_dataset_list_offers_none_only_without_datasets_and_every_choice_refreshes(two_datasets):
    from textual.widgets import DataTable, Select, Static

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_data(pilot, app)
        sel = screen.query_one("#dataset", Select)
        status = screen.query_one("#status", Static)
        info = screen.query_one("#object-info", Static)
        picture = screen.query_one("#object-picture")
        table = screen.query_one("#objects", DataTable)
        assert options(sel) == ["long (20 objects)", "one (1 object)"]  # no "(none: …)" entry
        assert sel.value == "long"
        await wait_until(pilot, lambda: LONG[0][0] in plain(info) and picture.rgb is not None, what="first grid")
        long_rgb = picture.rgb
        await choose(pilot, sel, 1)
        assert sel.value == "one"
        assert plain(status) == "1 object · C for gripper default"
        assert [r.value for r in table.rows] == ["cyl80"]
        # the plate's picture is not left beside the cylinder's row: cleared, then the cylinder's
        assert picture.rgb is None or "cyl80" in plain(info)
        await wait_until(pilot, lambda: "cyl80" in plain(info) and picture.rgb is not None, what="cylinder grid")
        assert picture.rgb.shape != long_rgb.shape or (picture.rgb != long_rgb).any()
        await choose(pilot, sel, 0)  # the first entry is a dataset, not a blank
        assert sel.value == "long"
        assert plain(status) == "20 objects · C for gripper default"
        await wait_until(pilot, lambda: LONG[0][0] in plain(info), what="the long dataset's first grid")


async def test_without_datasets_the_list_says_how_to_build_one_and_drops_that_once_built(fresh_home, tmp_path,
                                                                                         monkeypatch):
    from textual.widgets import DataTable, Select, Static

    import workbench.datasets as datasets

    trimesh.creation.box((200, 200, 10)).export(tmp_path / "plate.stl")

    def fake_build(name, progress=None):  # the paper's 31 shapes take seconds: one object does here
        with Store() as s:
            s.add_dataset(name)
            s.add_object(name, "Flat surface", tmp_path / "plate.stl", category="flat", split="training")
        return {"objects": 1, "built": 1}

    monkeypatch.setattr(datasets, "build_dataset", fake_build)
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_data(pilot, app)
        sel = screen.query_one("#dataset", Select)
        status = screen.query_one("#status", Static)
        assert options(sel) == ["(none: ctrl+b builds paper-training)"]
        assert plain(status) == "no dataset yet: ctrl+b builds paper-training"
        assert screen.query_one("#object-picture").rgb is None
        await pilot.press("ctrl+b")
        objects = screen.query_one("#objects", DataTable)
        # the build's summary is on the status line before the new dataset's objects are read and listed
        await wait_until(pilot, lambda: plain(status) == "paper-training: 1 object, 1 built" and objects.row_count,
                         what="the build and the new dataset's objects")
        assert options(sel) == ["paper-training (1 object)"]
        assert sel.value == "paper-training"
        assert [r.value for r in objects.rows] == ["Flat surface"]
        await choose(pilot, sel, 0)
        assert sel.value == "paper-training"


async def test_every_column_of_the_object_list_is_readable_at_80_columns(two_datasets):
    from textual.widgets import DataTable

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_data(pilot, app)
        table = screen.query_one("#objects", DataTable)
        # the whole table is in view: nothing to scroll to the right (the tester saw category and split cut to
        # one letter)
        assert table.virtual_size.width <= table.scrollable_content_region.width
        assert table.max_scroll_x == 0
        name, category, split = LONG[1]
        assert cell_text(table, name, "category") == category == "tetrahedron"
        assert cell_text(table, name, "split") == "train"
        assert cell_text(table, LONG[0][0], "split") == "valid"
        # a long name is shortened in the list (the caption under the picture gives it whole)
        # a long name is shortened in its middle, keeping the end that tells a series apart (the tester saw
        # "Structured " four times)
        shown = cell_text(table, name, "name")
        head, _, tail = shown.partition("…")
        assert tail and name.startswith(head) and name.endswith(tail)
        assert len({cell_text(table, n, "name") for n, _, _ in LONG}) == len(LONG)
