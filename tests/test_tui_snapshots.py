"""Snapshots of a few stable screens at 80 × 24 (pytest-textual-snapshot). After an intended change of a screen's
look, review and refresh them with `pytest tests/test_tui_snapshots.py --snapshot-update`."""

from __future__ import annotations

import pytest

from workbench.tui.app import WorkbenchApp

SIZE = (80, 24)


@pytest.fixture
def app(fresh_home, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    return WorkbenchApp()


async def steady(pilot) -> None:
    """No blinking cursor in a text field: a snapshot taken mid-blink would differ from the stored one."""
    from textual.widgets import Input

    for field in pilot.app.screen.query(Input):
        field.cursor_blink = False
    await pilot.pause(0.05)


def test_assess_screen_at_start(app, snap_compare):
    assert snap_compare(app, terminal_size=SIZE, run_before=steady)


def test_help_screen(app, snap_compare):
    async def open_help(pilot):
        app.screen.query_one("#methods").focus()
        await pilot.press("question_mark")
        await pilot.pause(0.1)
        await steady(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=open_help)


def test_register_screen_empty_store(app, snap_compare):
    async def go(pilot):
        app.screen.query_one("#methods").focus()
        await pilot.press("2")
        await pilot.pause(0.2)
        app.screen.query_one("#operator").value = "operator"  # the login name differs between machines
        await steady(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=go)


def test_copy_gripper_form(app, snap_compare):
    async def go(pilot):
        from textual.widgets import TabbedContent

        app.screen.query_one("#methods").focus()
        await pilot.press("5")
        await pilot.pause(0.1)
        app.screen.query_one("#tabs", TabbedContent).active = "tab-grippers"
        app.screen.query_one("#grippers").focus()
        await pilot.pause(0.1)
        await pilot.press("c")
        await pilot.pause(0.2)
        await steady(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=go)
