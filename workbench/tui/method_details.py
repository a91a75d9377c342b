"""Enter on a method's row in Assess: what that method measured on the part, its interval and decision, and the
picture layers its answer brings (shown with the row)."""

from __future__ import annotations

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

from .common import fmt


def details_text(p, gripper, layers: list[str], recommended: bool) -> Text:
    """The whole answer of one method, plainly: numbers first, then what it compared the part with."""
    import numpy as np

    from .. import recommendation as rec
    from ..methods import GATE

    t = Text()
    t.append(f"{p.method}" + ("  ★ recommended" if recommended else "") + "\n", style="bold")
    if p.error:
        t.append(f"error: {p.error}\n", style="red")
        return t
    thr = gripper.threshold_c
    t.append(f"C {rec.c_text(p.c_combined, thr)}   interval {rec.interval_text(p.interval, thr)}   "
             f"F {fmt(p.force_n, '.1f')} N at {p.dp_bar:g} bar   decision {p.decision or '–'}   "
             f"{fmt(p.graspable)} at the threshold {thr:g}\n")
    d = p.details or {}
    said = rec.measured_phrases(d)
    if said:
        t.append("measured: " + "; ".join(said) + "\n")
    gate = d.get(GATE)
    if isinstance(gate, dict):
        t.append(f"gate: porous area {gate.get('s_a_permeability_porous', 0):.1%} open (max "
                 f"{gate.get('max', 0):.0%}) → {'passed' if gate.get('passed') else 'closed'}", style=None)
        if gate.get("ungated_error"):
            t.append(f"; its own answer failed: {gate['ungated_error']}")
        elif gate.get("ungated_c_combined") is not None:
            t.append(f"; C before the gate {gate['ungated_c_combined']:.3f}")
        t.append("\n")
    for n in (d.get("neighbours") or [])[:5]:
        if isinstance(n, dict) and n.get("object"):
            t.append(f"  similar to {n['object']}: similarity {fmt(n.get('similarity'), '.2f')}, "
                     f"C {fmt(n.get('c_combined'), '.3f')}\n")
    scalars = [(k, v) for k, v in d.items() if isinstance(v, (int, float, np.number)) and not isinstance(v, bool)]
    if scalars:
        t.append("details: " + ", ".join(f"{k} {fmt(v, '.3g')}" for k, v in scalars) + "\n", style="dim")
    t.append("picture layers: " + ", ".join(layers) + "\n", style="dim")
    t.append(f"time {p.seconds:.2f} s\n", style="dim")
    return t


class MethodDetails(ModalScreen[None]):
    """One method's answer in full; Escape or Enter closes."""

    BINDINGS = [Binding("escape,enter,q", "dismiss", "Close", id="details.close")]

    def __init__(self, text: Text):
        super().__init__(classes="dialog-screen")
        self.text = text

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog", id="details-dialog"):
            with VerticalScroll():
                yield Static(self.text, id="details-text")
            yield Static(Text("Escape closes", style="dim"))

    def action_dismiss(self, result=None) -> None:
        self.dismiss(None)
