"""Help: every key binding of every screen, read from the screens' own BINDINGS so it cannot drift."""

from __future__ import annotations

import importlib

from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Label, Static

# (title, module, class) of each screen, in the order of the top bar
SCREENS = [
    ("Assess (1)", "assess", "AssessScreen"),
    ("Register results (2)", "register", "RegisterScreen"),
    ("Compare methods (3)", "compare", "CompareScreen"),
    ("Calibrate (4)", "calibrate", "CalibrateScreen"),
    ("Datasets and grippers (5)", "datasets", "DataScreen"),
    ("History (F6)", "history", "HistoryScreen"),
]

INTRO = (
    "Keyboard only: Tab / shift+Tab move between fields, arrows move in tables and lists, Enter runs or opens, "
    "Space toggles a layer or a check box. 1-5 switch screens outside text fields (Escape leaves the Part or a "
    "number field), ctrl+p opens the command palette, ctrl+q quits (asking first when attempts are unsaved or a "
    "long job runs). Long jobs run in the background; Escape or the Cancel button stops them."
)


def binding_rows(app, bindings) -> list[tuple[str, str]]:
    """(keys, what they do) of each binding with a description; the tooltip, when a binding has one, is the
    longer description (the footer shows the short one)."""
    rows = []
    for b in Binding.make_bindings(bindings):
        if not b.description:
            continue
        does = b.tooltip or b.description
        keys = ", ".join(app.get_key_display(Binding(k.strip(), b.action)) for k in b.key.split(","))
        if rows and rows[-1][1] == does:
            rows[-1] = (rows[-1][0] + ", " + keys, does)
        else:
            rows.append((keys, does))
    return rows


class HelpScreen(ModalScreen[None]):
    CSS_PATH = "help.tcss"
    BINDINGS = [Binding("escape,q,question_mark", "close", "Close help", id="help.close")]

    def compose(self) -> ComposeResult:
        with Vertical(id="help"):
            yield Label("Grip Workbench · help (Escape closes)", id="help-title")
            with VerticalScroll(id="help-body"):
                yield Static(Text(INTRO), id="help-intro")
                yield Static(self._table("Everywhere", self.app.BINDINGS), classes="help-table")
                for title, module, cls in SCREENS:
                    screen_cls = getattr(importlib.import_module(f"workbench.tui.{module}"), cls)
                    yield Static(self._table(title, screen_cls.BINDINGS), classes="help-table")

    def on_mount(self) -> None:
        self.query_one("#help-body").focus()

    def _table(self, title: str, bindings) -> Table:
        table = Table(title=title, title_justify="left", title_style="bold", show_header=False, box=None,
                      padding=(0, 1), expand=False)
        table.add_column("keys", style="bold cyan", no_wrap=True)
        table.add_column("does")
        for keys, description in binding_rows(self.app, bindings):
            table.add_row(keys, description)
        return table

    def action_close(self) -> None:
        self.dismiss(None)
