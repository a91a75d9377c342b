"""The Compare screen's decisions (Pilot, 80 × 24): the recommended method named with its reason, each object's
grasp / test / reject in its colour with the interval, a false grasp marked, and the decision record per method."""

from __future__ import annotations

from test_tui import SIZE, cell_text, plain, switch_to, wait_until
from workbench.tui.app import WorkbenchApp
from workbench.tui.compare import CompareDone, DECISION_STYLE, FALSE_DECISION_STYLE
from workbench.validate import decision_quality, recommend_method


def _row(name, measured, c, interval, decision):
    return {"name": name, "category": "flat", "split": "training", "mode": "loo", "measured_c": measured,
            "predicted_c": c, "in_sample_c": c, "measured_force_n": 100 * measured, "predicted_force_n": 100 * c,
            "error_n": 100 * (c - measured), "measured_graspable": measured >= 0.15, "predicted_graspable": c >= 0.15,
            "outcome": None, "error": None, "interval": interval, "decision": decision, "covered": True}


def _method(rows):
    return {"description": "", "params": {}, "rmse_n": 10.0, "loo_rmse_n": 20.0, "false_positives": 0,
            "false_negatives": 0, "per_object": rows, "loo": {"rmse_by_category_n": {"flat": 20.0}},
            "decisions": decision_quality(rows, 0.15),
            "intervals": {"coverage": 0.75, "mean_width_c": 0.12}}


def _result():
    safe = _method([_row("plate", 0.40, 0.30, [0.22, 0.38], "grasp"), _row("beads", 0.30, 0.18, [0.10, 0.26], "test"),
                    _row("edge", 0.02, 0.05, [0.0, 0.12], "reject"), _row("wavy", 0.05, 0.16, [0.05, 0.27], "test")])
    risky = _method([_row("plate", 0.40, 0.33, [0.25, 0.41], "grasp"), _row("beads", 0.30, 0.25, [0.17, 0.33], "grasp"),
                     _row("edge", 0.02, 0.03, [0.0, 0.10], "reject"), _row("wavy", 0.05, 0.24, [0.16, 0.32], "grasp")])
    methods = {"risky": risky, "safe": safe}
    return {"gripper": "default", "dataset": "lab", "fast": False, "recommended": recommend_method(methods),
            "threshold_c": 0.15, "newtons_per_c": 100.0, "n_training": 4, "n_validation": 0,
            "validation_left_out": [], "gate": True, "interval_folds": 5, "level": 0.9, "methods": methods,
            "seconds": 1.0}


async def test_compare_shows_the_three_decisions_and_the_recommended_method(fresh_home):
    from textual.widgets import DataTable, Static, TabbedContent

    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await switch_to(pilot, app, "3")
        screen.post_message(CompareDone(_result()))
        await wait_until(pilot, lambda: screen.result is not None, what="the result shown")
        assert "recommended: safe" in plain(screen.query_one("#status", Static))
        screen.query_one("#tabs", TabbedContent).active = "tab-decisions"
        await wait_until(pilot, lambda: screen.query_one("#decisions").region.width > 0, what="the decisions tab")
        banner = plain(screen.query_one("#recommended", Static))
        assert "recommended: safe" in banner and "no false grasp" in banner
        record = screen.query_one("#decisions", DataTable)
        assert [r.value for r in record.rows] == ["safe", "risky"]  # the recommended one first
        assert cell_text(record, "safe", "method") == "safe ★"
        assert [cell_text(record, "safe", k) for k in ("grasp", "test", "reject", "false grasp")] == \
            ["1", "2", "1", "0"]
        assert cell_text(record, "risky", "false grasp") == "1"
        assert record.get_cell("risky", "false grasp").style == FALSE_DECISION_STYLE
        objects = screen.query_one("#object-decisions", DataTable)
        cells = {n: objects.get_cell(n, "safe") for n in ("plate", "beads", "edge")}
        assert [c.plain for c in cells.values()] == ["grasp 0.22–0.38", "test 0.10–0.26", "reject 0.00–0.12"]
        assert [c.style for c in cells.values()] == [DECISION_STYLE[d] for d in ("grasp", "test", "reject")]
        # risky decided grasp on the corrugated part measured 0.05: marked as the costly error
        wrong = objects.get_cell("wavy", "risky")
        assert wrong.plain.endswith("✗") and wrong.style == FALSE_DECISION_STYLE
        await pilot.press("o")  # the other tabs are unchanged
        await wait_until(pilot, lambda: screen.query_one("#tabs", TabbedContent).active == "tab-objects",
                         what="the objects tab")
