"""Modal dialogs: confirm, ask before quitting or before leaving unsaved work, ask for a path, browse for a part
file, edit a form of fields."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

from rich.cells import cell_len
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Button, DirectoryTree, Input, Label, Static


class ConfirmDialog(ModalScreen[bool]):
    """Yes or no; `y`/Enter confirm, `n`/Escape refuse."""

    BINDINGS = [
        Binding("y", "answer(True)", "Yes", id="confirm.yes"),
        Binding("n,escape", "answer(False)", "No", id="confirm.no"),
    ]

    def __init__(self, question: str, yes: str = "Yes", no: str = "No"):
        super().__init__(classes="dialog-screen")
        self.question, self.yes, self.no = question, yes, no

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog"):
            yield Static(self.question, classes="dialog-text")
            with Horizontal(classes="dialog-buttons"):
                yield Button(f"{self.yes} (y)", id="yes", variant="error", compact=True)
                yield Button(f"{self.no} (n)", id="no", compact=True)

    def on_mount(self) -> None:
        self.query_one("#no", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.dismiss(event.button.id == "yes")

    def action_answer(self, value: bool) -> None:
        self.dismiss(value)


class UnsavedDialog(ModalScreen[str]):
    """Leaving unsaved work behind (another object or gripper chosen): "save" (save it where it belongs, then go
    on), "discard" (go on without it) or "cancel" (stay). `s`, `d` and Escape/`n` answer; the focus starts on
    Stay, so a stray Enter loses nothing."""

    BINDINGS = [
        Binding("s", "answer('save')", "Save, then switch", id="unsaved.save"),
        Binding("d", "answer('discard')", "Discard", id="unsaved.discard"),
        Binding("n,escape", "answer('cancel')", "Stay", id="unsaved.cancel"),
    ]
    ID = "unsaved"  # the dialog's ids: `#unsaved-dialog`, `#unsaved-text`

    def __init__(self, title: str, text: str, can_save: bool, save: str = "Save, switch",
                 discard: str = "Discard, switch"):
        super().__init__(classes="dialog-screen")
        self.title_text, self.text, self.can_save = title, text, can_save
        self.save_label, self.discard_label = save, discard

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog", id=f"{self.ID}-dialog"):
            yield Label(self.title_text, classes="dialog-title")
            yield Static(self.text, classes="dialog-text", id=f"{self.ID}-text")
            with Horizontal(classes="dialog-buttons"):
                if self.can_save:
                    yield Button(f"{self.save_label} (s)", id="save", variant="primary", compact=True)
                yield Button(f"{self.discard_label} (d)", id="discard", variant="error", compact=True)
                yield Button("Stay (esc)", id="cancel", compact=True)

    def on_mount(self) -> None:
        self.query_one("#cancel", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_answer(event.button.id)

    def action_answer(self, choice: str) -> None:
        if choice == "save" and not self.can_save:
            return
        self.dismiss(choice)


class QuitDialog(UnsavedDialog):
    """Quitting would lose something: "save" (save, then quit), "discard" (quit anyway) or "cancel" (stay)."""

    BINDINGS = [
        Binding("s", "answer('save')", "Save and quit", id="quit.save"),
        Binding("d", "answer('discard')", "Quit anyway", id="quit.discard"),
        Binding("n,escape", "answer('cancel')", "Stay", id="quit.cancel"),
    ]
    ID = "quit"

    def __init__(self, lines: list[str], can_save: bool, unsaved: bool):
        """`lines`: what would be lost; `can_save`: offer to save first; `unsaved`: something is unsaved (the
        quit button then says "without saving")."""
        super().__init__("Quit Grip Workbench?", "\n".join(lines), can_save, save="Save and quit",
                         discard="Quit without saving" if unsaved else "Quit anyway")


class PathDialog(ModalScreen[str | None]):
    """Ask for a file path (export or import)."""

    BINDINGS = [Binding("escape", "cancel", "Cancel", id="path.cancel")]

    def __init__(self, title: str, value: str = "", placeholder: str = "path"):
        super().__init__(classes="dialog-screen")
        self.title_text, self.value, self.placeholder = title, value, placeholder

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog"):
            yield Label(self.title_text, classes="dialog-title")
            yield Input(self.value, placeholder=self.placeholder, id="path-input")
            yield Static("Enter to accept, Escape to cancel", classes="dialog-hint")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.dismiss(event.value.strip() or None)

    def action_cancel(self) -> None:
        self.dismiss(None)


class FilteredTree(DirectoryTree):
    """Directories and files with the given extensions only (hidden entries left out)."""

    def __init__(self, path, extensions: Iterable[str], **kw):
        self.extensions = {e.lower().lstrip(".") for e in extensions}
        super().__init__(path, **kw)

    def filter_paths(self, paths: Iterable[Path]) -> Iterable[Path]:
        out = []
        for p in paths:
            if p.name.startswith("."):
                continue
            try:
                if p.is_dir() or p.suffix.lower().lstrip(".") in self.extensions:
                    out.append(p)
            except OSError:
                continue
        return out


class FileBrowser(ModalScreen[str | None]):
    """Pick a part file under a root directory: arrows to move, Enter to open a folder or choose a file,
    Backspace for the parent folder."""

    BINDINGS = [
        Binding("escape", "cancel", "Cancel", id="browse.cancel"),
        Binding("backspace", "parent", "Parent folder", id="browse.parent"),
    ]

    def __init__(self, root: str | Path, extensions: Iterable[str]):
        super().__init__(classes="dialog-screen")
        self.root = Path(root).resolve()
        self.extensions = list(extensions)

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog browser"):
            yield Label(str(self.root), id="browser-root", classes="dialog-title")
            yield FilteredTree(self.root, self.extensions, id="tree")
            yield Static(f"formats: {', '.join(sorted(self.extensions))} · Backspace: parent · Esc: cancel",
                         classes="dialog-hint")

    def on_mount(self) -> None:
        self.query_one(FilteredTree).focus()

    def on_directory_tree_file_selected(self, event: DirectoryTree.FileSelected) -> None:
        event.stop()
        self.dismiss(str(event.path))

    def action_parent(self) -> None:
        tree = self.query_one(FilteredTree)
        parent = Path(tree.path).resolve().parent
        tree.path = parent
        self.query_one("#browser-root", Label).update(str(parent))

    def action_cancel(self) -> None:
        self.dismiss(None)


class FormDialog(ModalScreen[dict | None]):
    """A form of named text fields; `check(values)` returns None or a problem, shown without closing the form."""

    BINDINGS = [
        Binding("escape", "cancel", "Cancel", id="form.cancel"),
        Binding("ctrl+s", "save", "Save", id="form.save"),
    ]

    def __init__(self, title: str, fields: list[tuple[str, str, str]], check: Callable[[dict], str | None],
                 save_label: str = "Save"):
        """`fields`: (key, label, initial text)."""
        super().__init__(classes="dialog-screen")
        self.title_text, self.fields, self.check, self.save_label = title, fields, check, save_label

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog form"):
            yield Label(self.title_text, classes="dialog-title")
            # the label column is as wide as the longest label (up to 40 cells), so none is cut off
            width = min(40, max([cell_len(label) for _, label, _ in self.fields] + [23]) + 1)
            with VerticalScroll(classes="form-fields"):
                for key, label, value in self.fields:
                    with Horizontal(classes="form-row"):
                        yield Label(label, classes="form-label").set_styles(f"width: {width};")
                        yield Input(value, id=f"f-{key}", compact=True)
            yield Static("", id="form-problem", classes="problem")
            with Horizontal(classes="dialog-buttons"):
                yield Button(f"{self.save_label} (ctrl+s)", id="save", variant="primary", compact=True)
                yield Button("Cancel (esc)", id="cancel", compact=True)

    def on_mount(self) -> None:
        # the first field has the focus: what the operator types first goes into the form
        first = next((i for i in self.query(Input) if not i.disabled), None)
        if first is not None:
            first.focus()

    def values(self) -> dict:
        return {key: self.query_one(f"#f-{key}", Input).value for key, _, _ in self.fields}

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "save":
            self.action_save()
        else:
            self.dismiss(None)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.focus_next()

    def action_save(self) -> None:
        values = self.values()
        problem = self.check(values)
        if problem:
            self.query_one("#form-problem", Static).update(problem)
            return
        self.dismiss(values)

    def action_cancel(self) -> None:
        self.dismiss(None)
