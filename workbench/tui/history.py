"""History: every assessment on record, newest first, with the measured C_combined once the part has results;
Enter reopens one on the Assess screen (the part as it was judged, its gripper and units), `w` writes its report.

Opened from anywhere with F6 (or the command palette); Escape goes back.
"""

from __future__ import annotations

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.message import Message
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Static

from .common import error_text, fmt, thread_worker

COLUMNS = [("id", "#"), ("time", "time (UTC)"), ("part", "part"), ("gripper", "gripper"), ("via", "via"),
           ("answers", "C and decision per method"), ("measured", "measured C")]
DECISION_STYLE = {"grasp": "bold green", "test": "bold yellow", "reject": "bold red"}


class HistoryLoaded(Message):
    def __init__(self, rows: list, measured: dict, scored: dict | None, problem: str | None = None):
        super().__init__()
        self.rows, self.measured, self.scored, self.problem = rows, measured, scored, problem


def answers_text(a) -> Text:
    """Every method's answer of an assessment (`store.Assessment`) on one line."""
    text = Text()
    for i, m in enumerate(a.methods):
        if i:
            text.append(" · ", style="dim")
        text.append(f"{m.method} ")
        if m.error:
            text.append("error", style="red")
            continue
        text.append(fmt(m.c_combined, ".2f"))
        if m.decision:
            text.append(f" {m.decision}", style=DECISION_STYLE.get(m.decision, ""))
    return text


class HistoryScreen(Screen):
    CSS = """
    HistoryScreen { layout: vertical; }
    #history-title { height: auto; max-height: 3; padding: 0 1; background: $panel; }
    #assessments { height: 1fr; }
    #history-detail { height: auto; max-height: 8; padding: 0 1; }
    """
    BINDINGS = [
        Binding("escape", "back", "Back", id="history.back"),
        Binding("enter", "reopen", "Reopen", tooltip="Reopen on the Assess screen", id="history.reopen"),
        Binding("w", "report", "Report", tooltip="Write the HTML report of the highlighted assessment",
                id="history.report"),
        Binding("f5", "reload", "Reload", id="history.reload"),
    ]

    def __init__(self):
        super().__init__()
        self._rows: list[dict] = []
        self._measured: dict = {}

    def compose(self) -> ComposeResult:
        yield Static("History · every assessment on record (Enter reopens, w writes its report)",
                     id="history-title")
        table = DataTable(id="assessments", cursor_type="row", zebra_stripes=True)
        for key, label in COLUMNS:
            table.add_column(label, key=key)
        yield table
        yield Static("loading …", id="history-detail")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#assessments", DataTable).focus()
        self.action_reload()

    def action_reload(self) -> None:
        self._load()

    @thread_worker("history", exclusive=True, ask_before_quit=False)
    def _load(self) -> None:
        try:
            from .. import history
            from .data_access import opened

            with opened() as st:
                rows = st.assessments()
                measured = history.measured_map(st)
                scored = history.scored(store=st)
            self.post_message(HistoryLoaded(rows, measured, scored))
        except Exception as exc:  # noqa: BLE001 - an unreadable store is a message
            self.post_message(HistoryLoaded([], {}, None, error_text(exc)))

    def on_history_loaded(self, message: HistoryLoaded) -> None:
        detail = self.query_one("#history-detail", Static)
        if message.problem:
            detail.update(Text(message.problem, style="bold red"))
            return
        self._rows = list(reversed(message.rows))
        self._measured = message.measured
        table = self.query_one("#assessments", DataTable)
        table.clear()
        for a in self._rows:
            m = self._measured.get((a.geometry_hash, a.gripper))
            table.add_row(str(a.id), a.created.replace("+00:00", "").replace("T", " "), Text(a.file_name),
                          a.gripper, a.source, answers_text(a),
                          fmt(m.c_combined) if m else "–", key=str(a.id))
        if not self._rows:
            detail.update("No assessments yet: assess a part (Assess screen, or `workbench predict`).")
            return
        sc = message.scored or {}
        title = self.query_one("#history-title", Static)
        if sc.get("n_parts"):  # the deployment's own accuracy, as `workbench history --scored`
            parts = [f"{name} RMSE {s['rmse']:.3f}, {s['false_grasps']} false/{s['missed_grasps']} missed"
                     for name, s in sc["methods"].items()]
            title.update(Text(f"History · {len(self._rows)} assessments · on {sc['n_parts']} measured parts: "
                              + "; ".join(parts)))
        else:
            title.update(Text(f"History · {len(self._rows)} assessments · none of their parts measured yet "
                              "(Enter reopens, w writes its report)"))
        self.on_data_table_row_highlighted(None)

    def _current(self):
        table = self.query_one("#assessments", DataTable)
        if not self._rows or table.cursor_row is None or table.cursor_row >= len(self._rows):
            return None
        return self._rows[table.cursor_row]

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        a = self._current()
        if a is None:
            return
        m = self._measured.get((a.geometry_hash, a.gripper))
        lines = Text(f"#{a.id} {a.file} · {a.operator} · calibration {a.calibration} · "
                     f"Δp {fmt(a.dp_bar, 'g')} bar")
        if m:
            lines.append(f"\nmeasured C {m.c_combined:.3f} ({m.dataset}/{m.object}): ")
            errs = [f"{r.method} {r.c_combined - m.c_combined:+.3f}" for r in a.methods
                    if r.c_combined is not None]
            lines.append("error " + ", ".join(errs) if errs else "no method gave a C")
        self.query_one("#history-detail", Static).update(lines)

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()  # Enter on a row is the table's "select": it reopens the assessment
        self.action_reopen()

    def action_back(self) -> None:
        self.app.pop_screen()

    def action_reopen(self) -> None:
        a = self._current()
        if a is None:
            return
        from .. import history
        from ..errors import WorkbenchError

        try:
            found = history.reopen(a.id)
        except WorkbenchError as exc:
            self.notify(str(exc), severity="error", timeout=8)
            return
        app = self.app
        app.pop_screen()
        app.reopen_assessment(found)

    def action_report(self) -> None:
        a = self._current()
        if a is not None:
            self._report(a.id)

    @thread_worker("history-report", ask_before_quit=False)
    def _report(self, assessment_id: int) -> None:
        from .. import report

        try:
            path = report.report_of_record(assessment_id)
            self.app.call_from_thread(self.notify, f"report written to {path}", timeout=10)
        except Exception as exc:  # noqa: BLE001
            self.app.call_from_thread(self.notify, error_text(exc), severity="error", timeout=10)
