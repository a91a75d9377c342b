"""Learning from pulls: which results the stored fit has not seen (known answers on hand-made stamps, then on a
store), a refit from the store with leave-one-out before and after, written only when it is accepted, and the TUI's
prompt after Register saves (Pilot, waiting for conditions)."""

from __future__ import annotations

import pytest

from test_calibrate import tiny_dataset  # noqa: F401 - a fixture
from workbench import calibrate, gripper as gripper_mod, refit
from workbench.store import Store

FIT = "2026-12-15T10:00:00+00:00"


def _state(when, fingerprint):
    return {"coefficients": [0.1], "calibrated_at": when, "training_fingerprint": fingerprint}


def test_count_new_counts_results_written_after_the_oldest_fit_that_has_not_seen_them():
    stamped = [("plate", "2026-12-15T09:00:00+00:00", "d1"), ("wavy", "2026-12-15T11:00:00+00:00", "d2"),
               ("beads", "2026-12-16T08:00:00+00:00", "d3"), ("cone", None, "d4")]
    fits = {"acs": _state(FIT, "old"), "cushion": _state("2026-12-15T12:00:00+00:00", "old"),
            "ensemble": {"weights": [1.0]}}  # no date: says nothing about what it saw
    new = refit.count_new(fits, stamped, "today", "default")
    assert (new.n_new, new.objects, new.last_fit, new.stale, new.n_now) == \
        (2, ("wavy", "beads"), FIT, ("acs", "cushion"), 4)
    # acs has seen today's set: only what came after cushion's fit is new to it
    fits["acs"] = _state("2026-12-16T09:00:00+00:00", "today")
    new = refit.count_new(fits, stamped, "today")
    assert (new.n_new, new.objects, new.stale) == (1, ("beads",), ("cushion",))
    # every fit saw today's set (a freshly built paper set written after the shipped fit): nothing is new
    assert refit.count_new({"acs": _state(FIT, "today")}, stamped, "today").n_new == 0
    assert refit.count_new({"ensemble": {"weights": [1.0]}}, stamped, "today").n_new == 0
    # a naive stamp is UTC
    assert refit.count_new({"acs": _state("2026-12-15T10:00:00", "old")}, stamped, "today").n_new == 2


def test_a_fit_with_digests_knows_exactly_what_it_saw():
    """The paper set built after the fit (every result written later) with one result changed by a new pull:
    only that one is new, whatever the times say."""
    stamped = [("plate", "2026-12-16T08:00:00+00:00", "d1"), ("wavy", "2026-12-16T08:00:00+00:00", "d2x"),
               ("new", "2026-12-16T09:00:00+00:00", "d5")]
    fit = {**_state(FIT, "old"), "training_digests": ["d1", "d2", "d3"]}
    new = refit.count_new({"acs": fit}, stamped, "today")
    assert (new.n_new, new.objects) == (2, ("wavy", "new"))
    from workbench.training import digest

    assert digest("plate", 0.25) == digest("plate", 0.25) != digest("plate", 0.26)
    assert refit.count_new({"acs": {**fit, "training_digests": ["d1", "d2x", "d5", "d9"]}}, stamped, "today").n_new == 0


def test_records_and_their_summary():
    g = gripper_mod.get("default")
    rec = refit.stored_records(g)["cushion"]  # the shipped record (validate --save-intervals)
    assert rec.n == 31 and rec.grasp + rec.test + rec.reject == 31 and rec.recommended
    assert rec.false_grasps == 0 and f"{rec.grasp}/{rec.test}/{rec.reject}" in rec.summary()
    assert refit.loo_methods_for(g) == ["cushion"]
    assert refit.stored_records(g, ["acs-plus-not-a-method"]) == {}


def _only_acs(dataset="tiny"):
    """The default gripper with one calibration, acs (fast), fitted now on the tiny dataset; no intervals."""
    g = gripper_mod.get("default")
    g.methods = {"acs": calibrate.calibrate("acs", g, dataset, fast=True).state}
    g.intervals = {}
    gripper_mod.save(g)
    return gripper_mod.get("default")


def _pull_later(monkeypatch, obj="plate88"):
    """Two attempts on `obj` registered a minute after the fit (the store's clock moved on)."""
    import workbench.store.database as store_db

    monkeypatch.setattr(store_db, "_now", lambda: "2099-01-01T00:01:00+00:00")
    with Store() as st:
        st.add_attempts(obj, "default", [(0.2, 60.0), (0.4, 120.0)], dataset="tiny")


def test_new_results_on_a_store_then_a_refit_learns_them(tiny_dataset, monkeypatch):  # noqa: F811
    g = _only_acs()
    assert g.calibration("acs")["calibrated_at"] and refit.new_results(g).n_new == 0
    _pull_later(monkeypatch)
    new = refit.new_results(g)
    assert (new.n_new, new.objects, new.stale, new.n_now) == (1, ("plate88",), ("acs",), 4)
    out = refit.refit(g, loo_methods=["acs"], fast=True, folds=3)
    assert out.before == {}  # no record was stored before
    (r,) = out.refits
    assert r.calibration.method == "acs" and r.calibration.n_objects == 4 and r.new_results
    after = out.after["acs"]
    assert after.n == 4 and after.grasp + after.test + after.reject == 4 and after.rmse_n > 0
    assert gripper_mod.get("default").intervals == {}  # nothing written before accept
    refit.accept(out)
    stored = gripper_mod.get("default")
    assert refit.new_results(stored).n_new == 0  # the fit has seen them now
    assert refit.stored_records(stored)["acs"] == after  # the next prompt's "before" is this "after"
    # four objects are too few for a per-part scale model: the leave-one-out half-width is stored
    assert stored.intervals["acs"]["q_c"] > 0 and stored.intervals["acs"]["quality"]["n"] == 4


def test_a_cancelled_refit_writes_nothing(tiny_dataset, monkeypatch):  # noqa: F811
    from workbench.progress import Cancelled

    g = _only_acs()
    _pull_later(monkeypatch)
    before = gripper_mod.get("default").to_dict()

    def stop(done, total, msg=""):
        if "leave-one-out" in msg:
            raise Cancelled("cancelled")

    with pytest.raises(Cancelled):
        refit.refit(g, loo_methods=["acs"], fast=True, folds=3, progress=stop)
    assert gripper_mod.get("default").to_dict() == before


async def test_register_save_offers_the_refit_and_yes_refits_in_the_background(tiny_dataset, monkeypatch):  # noqa: F811
    from textual.widgets import Static

    from test_tui import SIZE, plain, wait_for_dialog, wait_until
    from test_tui_register import choose_object, open_register
    from workbench.tui import refit_dialog
    from workbench.tui.app import WorkbenchApp

    _only_acs()
    monkeypatch.setitem(refit_dialog.REFIT_OPTIONS, "fast", True)
    monkeypatch.setitem(refit_dialog.REFIT_OPTIONS, "folds", 3)
    import workbench.store.database as store_db

    monkeypatch.setattr(store_db, "_now", lambda: "2099-01-01T00:01:00+00:00")
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        screen = await open_register(pilot, app)
        await choose_object(pilot, screen, ("tiny", "plate88"))
        await pilot.click("#dp")
        await pilot.press(*"0.4", "enter", *"120", "enter", *"0.2", "enter", *"60", "enter")
        await pilot.press("ctrl+s")
        # the dialog composed and laid out, not only pushed (a fast key reached it before its widgets existed)
        dialog = await wait_for_dialog(pilot, app, "RefitDialog", "#refit-text")
        text = plain(dialog.query_one("#refit-text", Static))
        assert "1 new result since the last fit" in text and "plate88" in text and "acs" in text
        await pilot.press("y")
        await wait_until(pilot, lambda: dialog.outcome is not None, timeout=120, what="the refit done")
        text = plain(dialog.query_one("#refit-text", Static))
        assert "acs ★ leave-one-out" in text and "before: no stored record" in text and "after:  (4) RMSE" in text
        await pilot.press("n")
        await wait_until(pilot, lambda: app.screen is screen, what="the dialog closed")
    stored = gripper_mod.get("default")
    assert refit.new_results(stored).n_new == 0 and stored.intervals["acs"]["quality"]["n"] == 4


async def test_later_is_not_asked_again_until_more_results_come(tiny_dataset, monkeypatch):  # noqa: F811
    from test_tui import SIZE, wait_for_dialog, wait_until
    from workbench.tui import refit_dialog
    from workbench.tui.app import WorkbenchApp

    _only_acs()
    _pull_later(monkeypatch)
    app = WorkbenchApp()
    async with app.run_test(size=SIZE) as pilot:
        first = app.screen
        refit_dialog.offer_refit(app, "default")
        await wait_for_dialog(pilot, app, "RefitDialog", "#refit-no")
        await pilot.press("n")
        await wait_until(pilot, lambda: app.screen is first, what="declined")
        assert refit_dialog.offers_of(app).declined == {"default": 1}
        refit_dialog.offer_refit(app, "default")
        await wait_until(pilot, lambda: not any(w.group == "refit-check" and not w.is_finished for w in app.workers),
                         what="the second look")
        assert app.screen is first  # the same one result: not asked again
        assert not refit_dialog.offers_of(app).should_offer("default", 1)
        assert refit_dialog.offers_of(app).should_offer("default", 2)


def test_cli_calibrate_all_says_what_it_learns(cli, tiny_dataset, monkeypatch):  # noqa: F811
    import json

    _only_acs()
    _pull_later(monkeypatch)
    env = {"WORKBENCH_HOME": str(tiny_dataset)}
    r = cli("calibrate", "--all", "--fast", "--folds", "2", "--dry-run", "--json", env=env)
    assert r.returncode == 0, r.stderr
    new = json.loads(r.stdout)["new_since_last_fit"]
    assert new["n"] == 1 and new["objects"] == ["plate88"] and new["last_fit"]
    r = cli("calibrate", "--all", "--fast", "--folds", "2", env=env)
    assert r.returncode == 0 and "1 new result since the last fit" in r.stdout and "plate88" in r.stdout
    assert refit.new_results(gripper_mod.get("default")).n_new == 0
