"""The ensemble: stacking weights learnt out of fold, bases found by name, weights cached per training set."""

from __future__ import annotations

import numpy as np
import pytest

from test_calibrate import synthetic_training
from workbench import gripper as gripper_mod
from workbench.plugins import get_manager


@pytest.fixture(scope="module")
def _acs_fitted_home(tmp_path_factory):
    """A workspace in which the ensemble was fitted once on the 7 synthetic plates: acs's S_a_extended tables and
    its fold fits are in its caches (the slow part, in worker processes), the ensemble's own weights are not."""
    import os
    import shutil

    home = tmp_path_factory.mktemp("ensemble-home")
    before = os.environ["WORKBENCH_HOME"]
    os.environ["WORKBENCH_HOME"] = str(home)
    try:
        get_manager().methods()["ensemble"](base=["acs"], folds=3, base_fast=True).fit(
            synthetic_training(7), gripper_mod.get("default"))
    finally:
        os.environ["WORKBENCH_HOME"] = before
    shutil.rmtree(home / "cache" / "ensemble")
    return home


@pytest.fixture
def acs_fitted_home(_acs_fitted_home, tmp_path, monkeypatch):
    """A workspace of the test's own, a copy of `_acs_fitted_home`: the ensemble fits its weights itself, on acs
    fits that come from the caches (the fit cache's own tests check a cached fit is the fit)."""
    import shutil

    home = tmp_path / "home"
    shutil.copytree(_acs_fitted_home, home)
    monkeypatch.setenv("WORKBENCH_HOME", str(home))
    return home


def test_ensemble_fits_weights_out_of_fold_and_predicts(acs_fitted_home):
    train = synthetic_training(7)
    g = gripper_mod.get("default")
    ens = get_manager().methods()["ensemble"](base=["acs"], folds=3, base_fast=True)
    state = ens.fit(train, g)
    assert state["features"] == ["acs", "s_a_permeability_porous", "intercept"]
    assert len(state["cv_residuals"]) == len(train) and sorted(state["cv_objects"]) == sorted(train.names)
    # on plates whose C grows with the covered fraction, the stacked out-of-fold fit beats the mean
    c = np.array([o.c_combined for o in train])
    by_name = dict(zip(state["cv_objects"], state["cv_residuals"]))
    cv_rmse = np.sqrt(np.mean([by_name[o.name] ** 2 for o in train]))
    assert cv_rmse < np.sqrt(np.mean((c - c.mean()) ** 2))
    assert all(np.isfinite(state["weights"]))
    obj = train[-1]
    grids = {k: obj.grid(p) for k, p in ens.grid_requests(g, state).items()}
    p = ens.predict(grids, g, state)
    assert p.c_combined == pytest.approx(obj.c_combined, abs=0.08)
    assert set(p.details["base_c"]) == {"acs"}


def test_weights_are_cached_per_training_set(acs_fitted_home):
    fresh_home = acs_fitted_home
    train = synthetic_training(7)
    g = gripper_mod.get("default")
    ens = get_manager().methods()["ensemble"](base=["acs"], folds=3, base_fast=True)
    a = ens.fit(train, g)
    assert len(list((fresh_home / "cache" / "ensemble").glob("*.json"))) == 1
    b = ens.fit(train, g)
    assert a["weights"] == b["weights"]
    ens.fit(train.without(train.names[0]), g)  # another set: its own weights
    assert len(list((fresh_home / "cache" / "ensemble").glob("*.json"))) == 2


def test_unknown_base_is_our_error():
    from workbench.errors import MethodError

    ens = get_manager().methods()["ensemble"](base=["nope"])
    with pytest.raises(MethodError):
        ens.fit(synthetic_training(5), gripper_mod.get("default"))


def test_ridge_recovers_exact_weights_and_picks_a_small_penalty():
    from workbench_ensemble import _ridge_loo

    rng = np.random.default_rng(0)
    X = np.column_stack([rng.random(30), rng.random(30), np.ones(30)])
    y = 0.6 * X[:, 0] - 0.2 * X[:, 1] + 0.05
    w, lam = _ridge_loo(X, y, [0.001, 1.0, 100.0])
    assert lam == 0.001
    assert w == pytest.approx([0.6, -0.2, 0.05], abs=0.01)
