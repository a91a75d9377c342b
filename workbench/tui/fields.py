"""Small widgets of the Assess screen: the part path that lets screen keys through once its path was assessed, and
a check box whose state reads without colour."""

from __future__ import annotations

from textual import events
from textual.widgets import Checkbox, Input, SelectionList

from .common import MODES

SCREEN_KEYS = {key for key, _ in MODES.values()}


class PathInput(Input):
    """The part path. After Enter its path is assessed and the field is no longer being typed in: a screen key
    (1-5) then switches screens instead of being added to the path; any other key starts editing again."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.submitted_value: str | None = None

    @property
    def typing(self) -> bool:
        return self.submitted_value is None or self.value != self.submitted_value

    def mark_submitted(self) -> None:
        self.submitted_value = self.value

    def check_consume_key(self, key: str, character: str | None) -> bool:
        if character in SCREEN_KEYS and not self.typing:
            return False  # the app's screen binding gets it
        return super().check_consume_key(key, character)

    def on_key(self, event: events.Key) -> None:
        if event.character in SCREEN_KEYS and not self.typing:
            event.prevent_default()  # not typed (Input's own handler is skipped); it bubbles on to the app's keys


class Tick(Checkbox):
    """A check box showing ✓ when on and nothing when off, so on and off differ in monochrome too (the stock one
    shows X either way and only changes colour)."""

    @property
    def BUTTON_INNER(self) -> str:  # noqa: N802 - the name ToggleButton reads
        return "✓" if self.value else " "


class TickList(SelectionList):
    """A SelectionList whose boxes show ✓ when selected and nothing when not (the stock one shows X either way)."""

    def render_line(self, y: int):
        from rich.segment import Segment
        from textual.strip import Strip

        strip = super().render_line(y)
        segments = list(strip)
        if len(segments) < 3 or segments[1].text != Checkbox.BUTTON_INNER:  # the stock mark (a class attribute)
            return strip
        try:
            selection = self.get_option_at_index(self.scroll_offset.y + y)
        except Exception:  # noqa: BLE001 - a line past the options: as drawn
            return strip
        mark = "✓" if selection.value in self.selected else " "
        segments[1] = Segment(mark, segments[1].style, segments[1].control)
        return Strip(segments, strip.cell_length)
