"""Validation: leave-one-out never sees the held-out object, the JSON shape, classify-only methods, and
train-on-training / predict-validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from test_calibrate import synthetic_training
from workbench import gripper as gripper_mod
from workbench.hookspecs import hookimpl
from workbench.methods import Method
from workbench.plugins import get_manager
from workbench.validate import validate


class Spy(Method):
    """Predicts the mean C_combined of what it was fitted on, and records what each fit saw."""

    name = "spy"
    description = "test spy: mean of the training values"
    needs_training = True
    fits: list = []
    predictions: list = []

    def fit(self, training, gripper, progress=None):
        names = sorted(training.names)
        Spy.fits.append(names)
        return {"mean": float(np.mean([o.c_combined for o in training])),
                "hashes": sorted(o.geometry_hash for o in training), "names": names}

    def predict(self, grid, gripper, state, dp_bar=None):
        Spy.predictions.append((grid.meta["source_hash"], tuple(state["hashes"])))
        return self.answer(state["mean"], gripper, dp_bar)


class _SpyPlugin:
    @hookimpl
    def workbench_register_methods(self, register):
        register(Spy)


@pytest.fixture(scope="module")
def spy_registered():
    plugin = _SpyPlugin()
    get_manager().register(plugin, name="test-spy")
    yield
    get_manager().unregister(plugin)


@pytest.fixture(autouse=True)
def _reset_spy():
    Spy.fits, Spy.predictions = [], []


def test_leave_one_out_never_sees_the_held_out_object(spy_registered):
    train = synthetic_training(6)
    g = gripper_mod.get("default")
    res = validate(g, methods=["spy"], objects=train, interval_folds=0, gate=False)
    m = res["methods"]["spy"]
    loo = [r for r in m["per_object"] if r["mode"] == "loo"]
    assert [r["name"] for r in loo] == train.names
    # one fit on everything (in-sample), then one per held-out object on the others only
    assert Spy.fits[0] == sorted(train.names)
    assert sorted(map(tuple, Spy.fits[1:])) == sorted(tuple(sorted(train.without(n).names)) for n in train.names)
    held_out_predictions = Spy.predictions[len(train):]
    assert len(held_out_predictions) == len(train)
    for predicted_hash, fitted_hashes in held_out_predictions:
        assert predicted_hash not in fitted_hashes
    # the figures are the mean-of-the-others baseline, computed here independently
    c = np.array([o.c_combined for o in train])
    loo_pred = np.array([(c.sum() - ci) / (len(c) - 1) for ci in c])
    f = g.force_n(1.0)
    assert m["loo_rmse_n"] == pytest.approx(f * math.sqrt(np.mean((loo_pred - c) ** 2)))
    assert m["rmse_n"] == pytest.approx(f * math.sqrt(np.mean((c.mean() - c) ** 2)))
    assert m["loo_rmse_n"] > m["rmse_n"]
    for r, p, ci in zip(loo, loo_pred, c):
        assert r["predicted_c"] == pytest.approx(p)
        assert r["measured_force_n"] == pytest.approx(g.force_n(ci))
        assert r["error_n"] == pytest.approx(g.force_n(p) - g.force_n(ci))


def test_json_shape_with_every_kind_of_method(spy_registered):
    train = synthetic_training(5)
    g = gripper_mod.get("default")
    res = validate(g, methods=["spy", "permeability", "acs"], objects=train, fast=True)
    assert set(res["methods"]) == {"spy", "permeability", "acs"}
    assert res["n_training"] == 5 and res["n_validation"] == 0
    for name, m in res["methods"].items():
        assert "error" not in m, m.get("error")
        for key in ("rmse_n", "loo_rmse_n", "false_positives", "false_negatives", "per_object"):
            assert key in m
        assert len(m["per_object"]) == 5
        for row in m["per_object"]:
            assert {"name", "category", "measured_c", "predicted_c", "measured_force_n", "predicted_force_n",
                    "error_n", "outcome"} <= set(row)
    # permeability only classifies: FP/FN but no RMSE
    p = res["methods"]["permeability"]
    assert p["rmse_n"] is None and p["loo_rmse_n"] is None
    assert all(r["predicted_c"] is None and r["predicted_graspable"] is not None for r in p["per_object"])
    # the 60 mm plate leaves most of the 95 mm porous area open; a 95 mm square covers it
    rows = {r["name"]: r for r in p["per_object"]}
    assert rows["plate60"]["predicted_graspable"] is False and rows["plate60"]["outcome"] == "TN"
    assert rows["plate95"]["predicted_graspable"] is True
    counts = {o: sum(r["outcome"] == o for r in p["per_object"]) for o in ("FP", "FN")}
    assert (p["false_positives"], p["false_negatives"]) == (counts["FP"], counts["FN"])
    assert res["methods"]["acs"]["loo_rmse_n"] is not None
    assert res["methods"]["acs"]["loo_rmse_n"] >= res["methods"]["acs"]["rmse_n"] - 1e-9
    import json

    json.dumps(res)  # JSON-serialisable as it is


def test_false_positives_and_negatives_follow_the_threshold(spy_registered):
    train = synthetic_training(5)
    g = gripper_mod.get("default")
    res = validate(g, methods=["spy"], objects=train)
    for r in res["methods"]["spy"]["per_object"]:
        pred_ok = r["predicted_c"] >= g.threshold_c
        meas_ok = r["measured_c"] >= g.threshold_c
        expected = {(True, False): "FP", (False, True): "FN", (True, True): "TP", (False, False): "TN"}
        assert r["outcome"] == expected[(pred_ok, meas_ok)]


def test_validation_objects_are_predicted_from_the_training_fit(spy_registered):
    objs = synthetic_training(5, validation=2)
    g = gripper_mod.get("default")
    res = validate(g, methods=["spy"], objects=objs)
    m = res["methods"]["spy"]
    assert res["n_training"] == 5 and res["n_validation"] == 2
    val_rows = [r for r in m["per_object"] if r["mode"] == "validation"]
    assert [r["split"] for r in val_rows] == ["validation", "validation"]
    train_c = [o.c_combined for o in objs if o.split == "training"]
    assert all(r["predicted_c"] == pytest.approx(np.mean(train_c)) for r in val_rows)
    for names in Spy.fits:  # no fit ever saw a validation object
        assert not {o.name for o in objs if o.split == "validation"} & set(names)
    assert m["validation"]["rmse_n"] is not None and m["validation_rmse_n"] == m["validation"]["rmse_n"]


def test_a_failing_method_is_reported_not_raised(spy_registered, monkeypatch):
    def broken(self, training, gripper, progress=None):
        raise RuntimeError("boom")

    monkeypatch.setattr(Spy, "fit", broken)
    res = validate(gripper_mod.get("default"), methods=["spy", "permeability"], objects=synthetic_training(3))
    assert "boom" in res["methods"]["spy"]["error"]
    assert "error" not in res["methods"]["permeability"]


def test_cli_unknown_dataset_is_one_line_error(cli, fresh_home):
    from workbench.store import Store

    with Store() as st:  # a workspace with a dataset: the shipped one is not built on first use
        st.add_dataset("other")
    r = cli("validate", "--dataset", "no-such-dataset", "--method", "acs", "--json",
            env={"WORKBENCH_HOME": str(fresh_home)})
    assert r.returncode == 2 and "no-such-dataset" in r.stderr and "Traceback" not in r.stderr


def test_intervals_are_fitted_without_the_held_out_object(spy_registered):
    """Every K-fold fit behind a held-out object's interval uses only the other objects."""
    train = synthetic_training(8)
    g = gripper_mod.get("default")
    k = 3
    res = validate(g, methods=["spy"], objects=train, interval_folds=k, level=0.9, gate=False)
    m = res["methods"]["spy"]
    assert len(Spy.fits) == 1 + len(train) * (1 + k)
    for b, name in enumerate(sorted(train.names, key=train.names.index)):
        outer = Spy.fits[1 + b * (1 + k)]
        assert name not in outer
        for inner in Spy.fits[2 + b * (1 + k): 2 + b * (1 + k) + k]:
            assert name not in inner and set(inner) < set(outer)
    for pred_hash, fitted in Spy.predictions[len(train):]:
        assert pred_hash not in fitted
    loo = [r for r in m["per_object"] if r["mode"] == "loo"]
    for r in loo:
        lo, hi = r["interval"]
        assert 0 <= lo <= r["predicted_c"] <= hi <= 1
        assert r["conservative_graspable"] == (lo >= g.threshold_c)
    cons = m["conservative"]
    assert 0 <= cons["coverage"] <= 1 and cons["folds"] == k
    # a conservative verdict never adds a false positive
    assert cons["false_positives"] <= m["false_positives"]


def test_validate_applies_the_permeability_gate_like_predict(spy_registered):
    train = synthetic_training(6)
    g = gripper_mod.get("default")
    rows = {r["name"]: r for r in validate(g, methods=["spy"], objects=train, interval_folds=0)
            ["methods"]["spy"]["per_object"]}
    small = rows["plate60"]  # a 60 mm plate leaves the 95 mm porous area half open: gated
    assert small["predicted_c"] == 0.0 and small["predicted_graspable"] is False
    assert rows["plate200"]["predicted_c"] > 0


def _copy(obj, name, split="training", c=None):
    """The same geometry registered again under another name (another dataset's copy of the part)."""
    from workbench.methods import TrainingObject

    return TrainingObject(name, obj.category, obj.c_combined if c is None else c, obj.geometry_hash,
                          obj.load_geometry, split)


def test_a_copy_of_the_held_out_part_is_held_out_with_it(spy_registered):
    from workbench import intervals
    from workbench.methods import TrainingSet

    base = synthetic_training(5)
    train = TrainingSet([*base, _copy(base[0], "copy-of-" + base[0].name, c=0.9)], base.name)
    g = gripper_mod.get("default")
    res = validate(g, methods=["spy"], objects=train, interval_folds=0, gate=False)
    assert res["n_training"] == 6
    held_out_predictions = Spy.predictions[len(train):]
    assert len(held_out_predictions) == len(train)
    for predicted_hash, fitted_hashes in held_out_predictions:
        assert predicted_hash not in fitted_hashes  # neither the part nor its copy was fitted on
    # both objects of the twin pair fitted on the 4 others only
    assert Spy.fits[1:].count(sorted(o.name for o in base[1:])) == 2
    # K folds keep the twins together
    for fit_on, held in intervals.folds(train, 3):
        assert not {o.geometry_hash for o in fit_on} & {o.geometry_hash for o in held}


def test_a_validation_part_also_in_training_is_left_out_and_said(spy_registered):
    from workbench.methods import TrainingSet

    objs = synthetic_training(5, validation=2)
    twin = _copy(objs[1], "lab-copy", split="validation")
    res = validate(gripper_mod.get("default"), methods=["spy"], objects=TrainingSet([*objs, twin], objs.name),
                   interval_folds=0)
    assert res["n_validation"] == 2
    assert res["validation_left_out"] == [{"object": "lab-copy", "same_geometry_as": [objs[1].name]}]
    names = [r["name"] for r in res["methods"]["spy"]["per_object"] if r["mode"] == "validation"]
    assert "lab-copy" not in names and len(names) == 2


def test_progress_says_which_method_and_which_fold(spy_registered):
    """The CLI's bar and the TUI's status show validate's messages as they are: each names the method with its
    place in the run and the step with its count."""
    seen = []
    train = synthetic_training(3)
    validate(gripper_mod.get("default"), methods=["spy", "permeability"], objects=train, interval_folds=0,
             progress=lambda d, t, m: seen.append((d, t, m)))
    msgs = [m for _, _, m in seen]
    assert msgs[0] == "spy (1/2) · in-sample fit"
    assert "spy (1/2) · leave-one-out 2/3" in msgs and "spy (1/2) · leave-one-out 3/3" in msgs
    assert "permeability (2/2) · leave-one-out 1/3" in msgs
    assert all(t == 2 * (1 + 3) for _, t, _ in seen) and [d for d, _, _ in seen] == sorted(d for d, _, _ in seen)
