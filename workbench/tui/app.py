"""The terminal workbench application."""

from __future__ import annotations

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.widgets import Footer, Header, Static


class WorkbenchApp(App):
    TITLE = "Grip Workbench"
    BINDINGS = [Binding("q", "quit", "Quit", id="quit"), Binding("ctrl+q", "quit", "Quit", show=False, id="quit2")]

    def __init__(self, file: str | None = None, gripper_name: str | None = None):
        super().__init__()
        self.file = file
        self.gripper_name = gripper_name or "default"

    def compose(self) -> ComposeResult:
        yield Header()
        yield Static(f"Gripper: {self.gripper_name}\nPart: {self.file or '(none)'}", id="welcome")
        yield Footer()
