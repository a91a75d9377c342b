"""Snapshots of a few stable screens at 80 × 24 (pytest-textual-snapshot). After an intended change of a screen's
look, review and refresh them with `pytest tests/test_tui_snapshots.py --snapshot-update`."""

from __future__ import annotations

import pytest

from test_tui import MODES, busy, settle, wait_for_dialog, wait_until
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
    await wait_until(pilot, lambda: not busy(pilot.app.screen), what="the screen's reads done")
    await settle(pilot)


def test_assess_screen_at_start(app, snap_compare):
    assert snap_compare(app, terminal_size=SIZE, run_before=steady)


def test_help_screen(app, snap_compare):
    async def open_help(pilot):
        app.screen.query_one("#methods").focus()
        await pilot.press("question_mark")
        await wait_for_dialog(pilot, app, "HelpScreen", "#help-intro")
        await steady(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=open_help)


def test_register_screen_empty_store(app, snap_compare):
    async def go(pilot):
        app.screen.query_one("#methods").focus()
        await pilot.press("2")
        await wait_until(pilot, lambda: app.current_mode == MODES["2"] and app.screen.is_mounted, what="register")
        app.screen.query_one("#operator").value = "operator"  # the login name differs between machines
        await steady(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=go)


def test_copy_gripper_form(app, snap_compare):
    async def go(pilot):
        from textual.widgets import TabbedContent

        app.screen.query_one("#methods").focus()
        await pilot.press("5")
        await wait_until(pilot, lambda: app.current_mode == MODES["5"] and app.screen.is_mounted, what="data")
        app.screen.query_one("#tabs", TabbedContent).active = "tab-grippers"
        grippers = app.screen.query_one("#grippers")
        await wait_until(pilot, lambda: grippers.row_count and grippers.region.width > 0, what="the grippers tab")
        grippers.focus()
        await pilot.press("c")
        await wait_for_dialog(pilot, app, "FormDialog", ".form-label")
        await steady(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=go)
