"""The Register screen's draft of attempts, without an app: add, edit and remove rows by the store's rules, load a
results CSV, and what a save writes."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from workbench.errors import WorkbenchError
from workbench.gripper import Gripper
from workbench.tui.models.draft import Attempt, DraftAttempts

GRIPPER = Gripper(name="g150")  # 150 mm, Δp max 0.42 bar
A_TMAX_MM2 = math.pi * 75**2


def force_n(c, dp_bar):
    return c * dp_bar * 0.1 * A_TMAX_MM2  # Eq. 1 with 1 bar = 0.1 N/mm²


def test_the_model_imports_no_textual():
    code = "import sys, workbench.tui.models.draft; print('textual' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_add_edit_remove_and_the_fit():
    d = DraftAttempts(GRIPPER)
    d.add("0.4", f"{force_n(0.2, 0.4):.6f}")
    d.add("0,2", str(force_n(0.3, 0.2)))  # a decimal comma typed in a field
    assert [a.dp_bar for a in d.rows] == [0.4, 0.2]
    d.edit(1, "0.2", str(force_n(0.2, 0.2)))
    fit = d.fit()
    assert fit.c_combined == pytest.approx(0.2, abs=1e-6) and fit.n_attempts == 2
    removed = d.remove(0)
    assert removed.dp_bar == 0.4 and len(d) == 1
    assert DraftAttempts(GRIPPER).fit() is None


@pytest.mark.parametrize("dp, force, message", [
    ("0.5", "100", r"outside \[0.001, 0.42\] bar"),  # above the gripper's Δp max
    ("0.0001", "1", r"outside \[0.001, 0.42\] bar"),  # below the store's smallest Δp
    ("0.3", "-1", "must be >= 0"),
    ("0.3", "1e9", "not physical"),  # a unit slip
    ("0.3", "inf", "finite"),
    ("abc", "1", "not a number"),
])
def test_rows_are_checked_by_the_stores_rules(dp, force, message):
    d = DraftAttempts(GRIPPER)
    with pytest.raises(WorkbenchError, match=message):
        d.add(dp, force)
    assert d.rows == []


def test_a_zero_force_attempt_is_a_measurement():
    d = DraftAttempts(GRIPPER)
    assert d.add("0.3", "0").force_n == 0.0


def test_without_a_gripper_only_the_gripper_free_rules_apply():
    d = DraftAttempts(None)
    assert d.add("0.9", "10").dp_bar == 0.9  # the range is the gripper's: checked when one is chosen / on save
    with pytest.raises(WorkbenchError, match="at least 0.001"):
        d.add("0", "10")
    with pytest.raises(WorkbenchError, match="choose a gripper"):
        d.fit()


def test_saved_attempts_are_not_edited_or_removed_from_the_draft():
    d = DraftAttempts(GRIPPER)
    d.show_saved([Attempt(0.3, 100.0, saved_id=7, timestamp="2026-12-01T10:00:00+00:00", operator="ann")])
    d.add("0.2", "50")
    with pytest.raises(WorkbenchError, match="not edited"):
        d.edit(0, "0.3", "90")
    with pytest.raises(WorkbenchError, match="database"):
        d.remove(0)
    # the history read again keeps the new attempt after it
    d.show_saved([])
    assert [(a.dp_bar, a.saved) for a in d.rows] == [(0.2, False)]


def test_what_a_save_writes_and_an_attempt_entered_meanwhile_stays():
    d = DraftAttempts(GRIPPER)
    d.add("0.3", "100")
    d.load_rows([{"line": 2, "dp_bar": "0.2", "force_n": "60", "timestamp": "2026-12-01T10:00:00+00:00",
                  "operator": "ann"}])
    batch = d.begin_save()
    assert len(batch) == 2 and d.saving and d.unsaved == []
    assert d.begin_save() == []  # never written twice
    entries = d.entries(batch, "part-7", "lab", "g150", "bob")
    assert entries == [
        {"object": "part-7", "dataset": "lab", "gripper": "g150", "dp_bar": 0.3, "force_n": 100.0,
         "dp_reached_bar": None, "operator": "bob", "timestamp": None, "line": 1},
        {"object": "part-7", "dataset": "lab", "gripper": "g150", "dp_bar": 0.2, "force_n": 60.0,
         "dp_reached_bar": None, "operator": "ann", "timestamp": "2026-12-01T10:00:00+00:00", "line": 2},
    ]
    d.add("0.4", "130")  # typed while the save is written
    d.save_done()
    assert [(a.dp_bar, a.saved) for a in d.rows] == [(0.4, False)] and not d.saving
    d.begin_save()
    d.save_failed()
    assert [a.dp_bar for a in d.unsaved] == [0.4]  # a failed save leaves them to save again


def test_two_equal_attempts_typed_are_two_attempts():
    d = DraftAttempts(GRIPPER)
    d.add("0.3", "100")
    d.add("0.3", "100")
    assert len(d.begin_save()) == 2


def test_discard_keeps_what_is_being_saved():
    d = DraftAttempts(GRIPPER)
    d.add("0.3", "100")
    d.begin_save()
    d.add("0.2", "60")
    assert d.discard_unsaved() == 1
    assert [a.dp_bar for a in d.rows] == [0.3]


def test_loading_a_csv_skips_saved_attempts_and_direct_values_and_refuses_another_object():
    d = DraftAttempts(GRIPPER)
    d.show_saved([Attempt(0.3, 100.0, saved_id=1, timestamp="t1", operator="ann"),
                  Attempt(0.3, 100.0, saved_id=2, timestamp="t2", operator="ann")])
    rows = [
        {"line": 2, "object": "part-7", "dp_bar": "0.3", "force_n": "100.0", "timestamp": "t1", "operator": "ann"},
        {"line": 3, "object": "part-7", "dp_bar": "0.3", "force_n": "100.0"},  # matches the second saved one
        {"line": 4, "object": "part-7", "dp_bar": "0.3", "force_n": "100.0"},  # a third copy: new
        {"line": 5, "object": "part-7", "dp_bar": "0.2", "force_n": "60", "dp_reached_bar": "0.18"},
        {"line": 6, "object": "part-7", "c_combined": "0.25", "dp_bar": "", "force_n": ""},
    ]
    assert d.load_rows(rows, "part-7", "lab", "g150") == (2, 2, 1)
    assert [(a.dp_bar, a.dp_reached_bar) for a in d.new] == [(0.3, None), (0.2, 0.18)]
    with pytest.raises(WorkbenchError, match="line 2: object 'other' is not 'part-7'"):
        d.load_rows([{"line": 2, "object": "other", "dp_bar": "0.3", "force_n": "1"}], "part-7", "lab", "g150")
    with pytest.raises(WorkbenchError, match="line 3: gripper 'g95' is not 'g150'"):
        d.load_rows([{"line": 3, "gripper": "g95", "dp_bar": "0.3", "force_n": "1"}], "part-7", "lab", "g150")
    # a bad row loads nothing
    before = len(d)
    with pytest.raises(WorkbenchError, match="line 3: Δp = 0.9 bar is outside"):
        d.load_rows([{"line": 2, "dp_bar": "0.3", "force_n": "1"}, {"line": 3, "dp_bar": "0.9", "force_n": "1"}])
    assert len(d) == before
