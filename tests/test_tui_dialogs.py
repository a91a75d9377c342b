"""The modal dialogs on their own and where the screens use them: a form takes the first keys typed (the first
field has the focus), the unsaved-work question answers with its keys and starts on Stay."""

from __future__ import annotations

from textual.app import App
from textual.widgets import Input

from test_tui import SIZE, open_copy_gripper_form, plain, settle, wait_for_dialog, wait_until
from workbench.tui.app import WorkbenchApp
from workbench.tui.dialogs import FormDialog, UnsavedDialog


class Host(App):
    """An app that opens one dialog and keeps what it answered."""

    def __init__(self, dialog):
        super().__init__()
        self.dialog, self.answers = dialog, []

    def on_mount(self) -> None:
        self.push_screen(self.dialog, self.answers.append)


async def test_form_dialog_focuses_its_first_field_and_takes_what_is_typed():
    form = FormDialog("Two numbers", [("a", "first", "1"), ("b", "second", "2")], lambda v: None)
    app = Host(form)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for_dialog(pilot, app, "FormDialog", "Input")
        await settle(pilot)
        assert app.focused is form.query_one("#f-a", Input)
        await pilot.press(*"42", "enter", *"7", "ctrl+s")  # Enter moves to the next field
        await wait_until(pilot, lambda: app.answers, what="the form's answer")
    assert app.answers == [{"a": "42", "b": "7"}]


async def test_unsaved_dialog_starts_on_stay_and_answers_with_its_keys():
    for keys, expected in ((["enter"], "cancel"), (["escape"], "cancel"), (["s"], "save"), (["d"], "discard")):
        app = Host(UnsavedDialog("Switch?", "1 unsaved attempt", can_save=True))
        async with app.run_test(size=SIZE) as pilot:
            await wait_for_dialog(pilot, app, "UnsavedDialog", "Button")
            assert "1 unsaved attempt" in plain(app.dialog.query_one("#unsaved-text"))
            await pilot.press(*keys)
            await wait_until(pilot, lambda: app.answers, what=f"the answer to {keys}")
        assert app.answers == [expected], keys
    app = Host(UnsavedDialog("Switch?", "cannot be saved", can_save=False))
    async with app.run_test(size=SIZE) as pilot:
        await wait_for_dialog(pilot, app, "UnsavedDialog", "Button")
        assert not app.dialog.query("#save")
        await pilot.press("s")  # no saving offered: nothing happens
        await settle(pilot)
        assert app.answers == [] and app.screen is app.dialog


async def test_copy_gripper_form_takes_the_first_keys_typed(fresh_home):
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        form = await open_copy_gripper_form(pilot, app)
        assert isinstance(form, FormDialog)
        assert app.focused is form.query_one("#f-name", Input)
        await pilot.press(*"soft")
        assert form.query_one("#f-name", Input).value == "soft"  # the proposed name was selected: replaced
