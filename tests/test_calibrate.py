"""Calibration: the fits on synthetic data (Eq. 4-6), the grid search end to end on small synthetic training sets,
storing the calibration in the gripper, and a clean stop on Ctrl-C."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from workbench import assess, cache, gripper as gripper_mod
from workbench.calibrate import accept, calibrate
from workbench.geometry import Geometry
from workbench.methods import TrainingObject, TrainingSet
from workbench.progress import Cancelled
from workbench_acs import fits, table


# ------------------------------------------------------------------------------------------ synthetic training set
def plate(side_x: float, side_y: float, step: float = 0.0) -> Geometry:
    """A 10 mm plate, optionally with a raised half (a step of `step` mm), centred on the origin."""
    import trimesh

    parts = [trimesh.creation.box((side_x, side_y, 10.0))]
    if step:
        top = trimesh.creation.box((side_x / 2, side_y, 10.0))
        top.apply_translation((side_x / 4, 0.0, step))
        parts.append(top)
    m = trimesh.util.concatenate(parts)
    return Geometry(np.asarray(m.vertices, float), np.asarray(m.faces), source=f"plate {side_x}x{side_y}+{step}")


def _obj(name, category, c, geom_fn, split="training") -> TrainingObject:
    geom = geom_fn()
    return TrainingObject(name, category, c, cache.geometry_hash(geom), geom_fn, split)


def synthetic_training(n: int = 7, noise: float = 0.0, seed: int = 0, validation: int = 0) -> TrainingSet:
    """Plates from 60 to 200 mm wide; C_combined grows with the covered fraction of the 150 mm disc
    (0.05 + 0.33 x fraction), optionally with noise. `validation` extra plates carry split 'validation'."""
    rng = np.random.default_rng(seed)
    sides = np.linspace(60.0, 200.0, n + validation)
    objs = []
    for k, side in enumerate(sides):
        frac = min(side * side, np.pi * 75**2) / (np.pi * 75**2) if side < 106 else None
        if frac is None:  # a square wider than 106 mm covers the disc partly beyond its corners
            xs = np.arange(-75, 75.5, 1.0)
            x, y = np.meshgrid(xs, xs)
            inside = np.hypot(x, y) <= 75
            frac = (inside & (np.abs(x) <= side / 2) & (np.abs(y) <= side / 2)).sum() / inside.sum()
        c = float(np.clip(0.05 + 0.33 * frac + rng.normal(0, noise), 0, 1))
        split = "validation" if k >= n else "training"
        category = "small" if side < 106 else "large"
        objs.append(_obj(f"plate{side:.0f}", category, c, functools.partial(plate, float(side), float(side)), split))
    return TrainingSet(objs, "synthetic")


# ------------------------------------------------------------------------------------------ fits
@pytest.fixture(scope="module")
def table_s():
    rng = np.random.default_rng(3)
    return rng.random((20, 6, 50))  # objects x combinations x diameters


def test_linear_fit_recovers_known_line(table_s):
    C = 0.4 * table_s[:, 2, 17] - 0.05 + 0.1  # the truth lives at combination 2, diameter 17
    res = fits.search(table_s, C, newtons_per_c=742.2, fits=("linear",))["linear"]
    assert (res["combo"], res["diameter_index"]) == (2, 17)
    assert res["best_rmse_n"] == pytest.approx(0.0, abs=1e-9)
    assert res["coefficients"] == pytest.approx([0.4, 0.05])


def test_quadratic_fit_recovers_known_parabola(table_s):
    S = table_s[:, 4, 30]
    C = 0.5 * S**2 - 0.2 * S + 0.1
    res = fits.search(table_s, C, newtons_per_c=1.0, fits=("quadratic",))["quadratic"]
    assert (res["combo"], res["diameter_index"]) == (4, 30)
    assert res["coefficients"] == pytest.approx([0.5, -0.2, 0.1])
    # the same against numpy's polyfit on a noisy version
    C2 = C + np.random.default_rng(0).normal(0, 0.01, len(C))
    coef = fits._coefficients(S, C2, "quadratic")
    assert coef == pytest.approx(np.polyfit(S, C2, 2), rel=1e-6, abs=1e-9)


def test_unmodified_fit_scales_by_the_largest_measured_value(table_s):
    S = table_s[:, 1, 5]
    C = 0.35 * S / S.max()
    res = fits.search(table_s, C, newtons_per_c=1.0, fits=("unmodified",))["unmodified"]
    assert res["coefficients"] == pytest.approx([C.max()])
    pred = fits.predict_c(table_s[:, res["combo"], res["diameter_index"]], res["coefficients"])
    assert np.sqrt(np.mean((pred - C) ** 2)) == pytest.approx(res["best_rmse_n"])


def test_rmse_is_in_newtons_and_predictions_are_clipped():
    S = np.array([[[0.0]], [[0.5]], [[1.0]]])
    C = np.array([0.0, 0.0, 0.9])  # the line through these goes below 0 at S = 0
    r, coef = fits.rmse_c(S, C, "linear")
    pred = np.clip(np.polyval(coef[0, 0], S[:, 0, 0]), 0, 1)
    assert r[0, 0] == pytest.approx(np.sqrt(np.mean((pred - C) ** 2)))
    res = fits.search(S, C, newtons_per_c=100.0, fits=("linear",))["linear"]
    assert res["best_rmse_n"] == pytest.approx(100.0 * r[0, 0])


def test_degenerate_columns_fall_back_to_the_mean():
    S = np.full((5, 1, 1), 0.7)
    C = np.array([0.1, 0.2, 0.3, 0.2, 0.2])
    for f in ("linear", "quadratic"):
        coef = fits._coefficients(S, C, f)
        assert fits.predict_c(0.7, coef[0, 0]) == pytest.approx(C.mean())
        assert fits.predict_c(0.1, coef[0, 0]) == pytest.approx(C.mean())  # a flat line, no blow-up


# ------------------------------------------------------------------------------------------ end to end
def test_calibrate_and_accept(fresh_home):
    train = synthetic_training(7)
    g = gripper_mod.get("default")
    calls = []
    res = calibrate("acs", g, objects=train, fast=True, progress=lambda d, t, m="": calls.append((d, t)))
    assert calls and calls[-1][0] == calls[-1][1]
    st = res.state
    assert "report" not in st and res.report["n_diameters"] == 1001
    assert st["fit"] == "linear" and set(st["fits"]) == set(fits.FITS)
    assert st["rmse_n"] < 3.0  # C was made from the covered fraction: the linear fit is near exact
    assert st["coefficients"][0] == pytest.approx(0.33, abs=0.03)
    assert len(res.report["best_rmse_by_diameter_n"]["linear"]) == 1001
    assert [o["name"] for o in res.report["objects"]] == train.names
    # the fitted values in the report are what predict answers for each object
    (m,) = assess.instantiate(["acs"])
    for obj, row in zip(train, res.report["objects"]):
        p = m.predict(obj.grid(m.grid_params(g, st)), g, st)
        assert p.c_combined == pytest.approx(row["fitted_c"], abs=1e-6)
        assert p.details["s_a_extended"] == pytest.approx(row["s_a_extended"], abs=1e-6)
    path = accept(res, g)
    stored = gripper_mod.get("default").calibration("acs")
    assert path.exists() and stored["coefficients"] == pytest.approx(st["coefficients"])
    assert "report" not in stored
    # the stored calibration is what predict uses from now on, without fitting
    pred = assess.predict_one(m, plate(150.0, 150.0), gripper_mod.get("default"),
                              training_provider=lambda _g: pytest.fail("fitted instead of using the calibration"))
    assert pred.error is None and pred.c_combined > 0.3


def test_more_parameter_combinations_never_fit_worse(fresh_home):
    train = synthetic_training(6, noise=0.02, seed=4)
    g = gripper_mod.get("default")
    small = calibrate("acs", g, objects=train, fast=True).state["rmse_n"]
    from workbench_acs.method import Acs

    wide = Acs(**{**Acs.fast_params(), "z_comb_mm": [0.0, 2.0, 5.0, 10.0, 20.0]}).fit(train, g)
    assert wide["rmse_n"] <= small + 1e-9


def test_table_is_memoised_and_cached_on_disk(fresh_home):
    train = synthetic_training(4)
    space = table.SearchSpace((1.0,), (0.2,), (3.0, 5.0), (0.0, 2.0))
    a = table.training_table(train, space, workers=1)
    assert a.shape == (4, 4, 1001)
    files = list((fresh_home / "cache" / "acs").rglob("*.npz"))
    assert len(files) == 4
    table.clear_memo()
    calls = []
    b = table.training_table(train, space, progress=lambda d, t, m="": calls.append(d), workers=1)
    assert np.array_equal(a, b) and calls == [4]  # everything from disk: nothing computed


def test_ctrl_c_stops_without_writing(fresh_home):
    train = synthetic_training(6)
    g = gripper_mod.get("default")
    seen = []

    def cancel_after_two(done, total, msg=""):
        seen.append(done)
        if done >= 2:
            raise Cancelled()

    before = gripper_mod.get("default").calibration("acs")  # the shipped calibration, or None
    with pytest.raises(Cancelled):
        calibrate("acs", g, objects=train, fast=True, progress=cancel_after_two)
    assert not (fresh_home / "grippers" / "default.toml").exists()
    assert gripper_mod.get("default").calibration("acs") == before

    def interrupt(done, total, msg=""):
        if done >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        calibrate("acs", g, objects=train, fast=True, progress=interrupt)
    assert not (fresh_home / "grippers" / "default.toml").exists()
    for f in (fresh_home / "cache" / "acs").rglob("*"):
        assert not f.name.endswith(".tmp")  # whole cache files or none


def test_calibrate_refuses_methods_without_stored_state_and_empty_sets(fresh_home):
    from workbench.errors import WorkbenchError

    g = gripper_mod.get("default")
    with pytest.raises(WorkbenchError, match="no calibration"):
        calibrate("permeability", g, objects=synthetic_training(3))
    with pytest.raises(WorkbenchError, match="no training objects"):
        calibrate("acs", g, objects=TrainingSet())


# ------------------------------------------------------------------------------------------ the CLI
@pytest.fixture
def tiny_dataset(fresh_home, tmp_path):
    """A store with a dataset of 6 plates (4 training, 2 validation) with results for the default gripper."""
    from workbench.store import Store

    objs = synthetic_training(4, validation=2)
    with Store() as st:
        st.add_dataset("tiny")
        for o in objs:
            path = tmp_path / f"{o.name}.stl"
            import trimesh

            g = o.load_geometry()
            trimesh.Trimesh(g.vertices, g.faces, process=False).export(path)
            st.add_object("tiny", o.name, path, o.category, split=o.split)
            st.set_c_combined(o.name, "default", o.c_combined, dataset="tiny")
    return fresh_home


def test_cli_calibrate_json_and_stores(cli, tiny_dataset):
    import json

    env = {"WORKBENCH_HOME": str(tiny_dataset)}
    r = cli("calibrate", "--dataset", "tiny", "--fast", "--json", env=env)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["method"] == "acs" and out["n_objects"] == 4 and out["saved"]
    assert "report" not in out["state"] and len(out["report"]["diameter_mm"]) == 1001
    stored = gripper_mod.load_file(out["saved"]).calibration("acs")
    assert stored["coefficients"] == pytest.approx(out["state"]["coefficients"])
    # the human-readable form: the table, the two plots
    r = cli("calibrate", "--dataset", "tiny", "--fast", "--dry-run", env=env)
    assert r.returncode == 0, r.stderr
    assert "Fig. 13a" in r.stdout and "Fig. 14" in r.stdout and "dry run" in r.stdout


def test_cli_validate_json(cli, tiny_dataset):
    import json

    env = {"WORKBENCH_HOME": str(tiny_dataset)}
    r = cli("validate", "--dataset", "tiny", "--method", "acs", "--method", "permeability", "--fast", "--json",
            env=env)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["n_training"] == 4 and out["n_validation"] == 2
    assert set(out["methods"]) == {"acs", "permeability"}
    acs = out["methods"]["acs"]
    assert acs["loo_rmse_n"] is not None and acs["validation"]["rmse_n"] is not None
    assert [r["mode"] for r in acs["per_object"]].count("validation") == 2
    assert out["methods"]["permeability"]["rmse_n"] is None
    r = cli("validate", "--dataset", "tiny", "--method", "acs", "--fast", env=env)
    assert r.returncode == 0 and "LOO" in r.stdout and "leave-one-out predicted vs measured" in r.stdout


def test_cli_calibrate_shows_any_methods_own_settings(cli, tiny_dataset, tmp_path):
    """The table is built from what the method's fit holds, not from acs's parameter names."""
    from conftest import install_plugin

    env = install_plugin(tmp_path, "mean_wb",
        "from workbench.hookspecs import hookimpl\nfrom workbench.methods import Method\n"
        "class Mean(Method):\n    name = 'mean-c'\n    description = 'the mean C'\n"
        "    needs_training = True\n    stores_state = True\n"
        "    def fit(self, training, gripper, progress=None):\n"
        "        cs = [o.c_combined for o in training]\n"
        "        return {'bandwidth_mm': 7.5, 'kernel': 'flat', 'coefficients': [sum(cs) / len(cs)], 'rmse_n': 12.0}\n"
        "    def predict(self, grid, gripper, state=None, dp_bar=None):\n"
        "        return self.answer(state['coefficients'][0], gripper, dp_bar)\n"
        "@hookimpl\ndef workbench_register_methods(register):\n    register(Mean)\n")
    env["WORKBENCH_HOME"] = str(tiny_dataset)
    r = cli("calibrate", "--dataset", "tiny", "--method", "mean-c", "--dry-run", env={**env, "COLUMNS": "80"})
    assert r.returncode == 0, r.stderr
    assert "bandwidth mm" in r.stdout and "7.5" in r.stdout and "flat" in r.stdout
    assert "Z_grasp" not in r.stdout and "z_grasp" not in r.stdout


def test_the_rmse_curve_legend_is_valid_markup_for_every_fit():
    """The TUI renders the legend with rich markup: a colour name rich does not know crashed the app."""
    from rich.style import Style
    from rich.text import Text

    from workbench import plots

    legend = plots.rmse_curve_legend({name: [1.0] for name in plots.FIT_COLOURS}, 95.0)
    text = Text.from_markup(legend)
    for span in text.spans:
        Style.parse(str(span.style))  # raises for a colour rich does not know, as the TUI's render did
    assert all(name in text.plain for name in plots.FIT_COLOURS) and "95 mm porous area" in text.plain
