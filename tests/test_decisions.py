"""Per-part intervals and the three-way decision: coverage with known heteroscedastic noise, the features of
hand-made grids and the decisions they lead to, the recommended method, the Δp a load needs, and a spy that no
interval fitted in a leave-one-out fold sees the held-out object."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from test_calibrate import synthetic_training, tiny_dataset  # noqa: F401 - a fixture
from test_validate import Spy, spy_registered  # noqa: F401 - the fixture registers the spy method
from workbench import assess, decisions, forces, gripper as gripper_mod, intervals
from workbench.grid import from_heights
from workbench.methods import Prediction


def _noisy(n, rng):
    """Residuals whose scale is known: sigma = 0.01 + 0.2 x, x uniform on [0, 1]; a second feature is noise."""
    x = rng.uniform(0, 1, n)
    other = rng.normal(0, 1, n)
    r = rng.normal(0, 0.01 + 0.2 * x)
    return np.column_stack([x, other]), r


def test_normalised_intervals_keep_coverage_and_follow_the_noise():
    rng = np.random.default_rng(7)
    coverage, narrow, wide = [], [], []
    for _ in range(20):  # 20 calibration sets of 60 residuals, each checked on 400 new parts
        x, r = _noisy(60, rng)
        model = intervals.fit_normalised(list(x), list(r), level=0.9)
        scale = intervals.ScaleModel.from_dict(model["scale"])
        xt, rt = _noisy(400, rng)
        half = model["q_norm"] * scale.sigma(xt)
        coverage.append(np.mean(np.abs(rt) <= half))
        narrow.append(half[xt[:, 0] < 0.2].mean())
        wide.append(half[xt[:, 0] > 0.8].mean())
    assert np.mean(coverage) == pytest.approx(0.9, abs=0.03)
    # where the noise is ten times smaller the interval is at least three times narrower
    assert np.mean(wide) > 3 * np.mean(narrow)
    # and a single half-width (split conformal) is wider than the per-part one where the noise is small
    x, r = _noisy(60, rng)
    assert intervals.conformal_q(r, 0.9) > 2 * np.mean(narrow)


def test_too_few_residuals_give_no_per_part_model():
    assert intervals.fit_normalised([[0.1, 0.0]] * 5, [0.01] * 5) is None


def _plate(size_mm=200):
    return from_heights(np.zeros((size_mm, size_mm)))


def _corrugated(size_mm=200, period_mm=30, depth_mm=15):
    x = np.arange(size_mm)
    return from_heights(np.tile(depth_mm / 2 * np.sin(2 * np.pi * x / period_mm), (size_mm, 1)))


def _bowl(size_mm=200, radius_mm=150):
    y, x = np.mgrid[:size_mm, :size_mm] - size_mm / 2
    return from_heights(radius_mm - np.sqrt(radius_mm**2 - np.minimum(x**2 + y**2, radius_mm**2 - 1)))


def test_features_of_hand_made_grids():
    g = gripper_mod.get("default")
    plate = intervals.part_features(_plate(), g)
    assert plate == pytest.approx({"s_a_permeability_porous": 0.0, "contact_fraction": 1.0, "relief_mm": 0.0},
                                  abs=1e-9)
    wavy = intervals.part_features(_corrugated(), g)
    assert wavy["relief_mm"] == pytest.approx(15, abs=1) and wavy["contact_fraction"] == 1.0
    bowl = intervals.part_features(_bowl(), g)
    assert 15 < bowl["relief_mm"] < 25  # a 150 mm sphere's cap over the 150 mm disc: 20 mm deep, 5-95 % a bit less
    small = intervals.part_features(_plate(60), g)
    assert small["s_a_permeability_porous"] > 0.4 and small["contact_fraction"] < 0.3


def _gripper_with_model(g, parts):
    """A stored per-part model learned from objects like `parts` (grid, residual) repeated with jitter."""
    rng = np.random.default_rng(1)
    xs, rs = [], []
    for grid, r_scale in parts:
        f = intervals.part_features(grid, g)
        for _ in range(8):
            xs.append(intervals.feature_vector(rng.uniform(0.02, 0.4), f))
            rs.append(rng.normal(0, r_scale))
    model = intervals.fit_normalised(xs, rs, 0.9)
    return dataclasses.replace(g, intervals={"m": model})


def _decide(g, grid, c):
    pred = Prediction("m", c, 0.42, g.force_n(c), c >= g.threshold_c, {})
    porous = grid.s_a_permeability(g.porous_diameter_mm)
    return assess.finish(pred, g, porous, features=intervals.part_features(grid, g))


def test_decisions_on_hand_made_grids():
    """Trained where plates erred little and corrugated parts a lot, the same C 0.25 is `grasp` on a plate and
    `test` on a corrugated part; a part whose porous area is open is `reject` whatever its C."""
    g = gripper_mod.get("default")
    g = _gripper_with_model(g, [(_plate(), 0.01), (_corrugated(), 0.2)])
    plate = _decide(g, _plate(), 0.25)
    wavy = _decide(g, _corrugated(), 0.25)
    assert plate.details["interval_kind"] == "normalised"
    assert plate.decision == decisions.GRASP and plate.interval[0] >= g.threshold_c
    assert wavy.decision == decisions.TEST and wavy.interval[0] < g.threshold_c < wavy.interval[1]
    assert wavy.interval[1] - wavy.interval[0] > 4 * (plate.interval[1] - plate.interval[0])
    low = _decide(g, _plate(), 0.08)
    assert low.decision == decisions.REJECT and low.interval[1] < g.threshold_c
    gated = _decide(g, _plate(60), 0.30)
    assert gated.decision == decisions.REJECT and gated.c_combined == 0.0
    # the point verdict stays beside the decision; --conservative grasps only on `grasp`
    assert wavy.graspable is True
    cons = assess.finish(Prediction("m", 0.25, 0.42, 1.0, True, {}), g, 0.0, assess.Options(conservative=True),
                         features=intervals.part_features(_corrugated(), g))
    assert cons.graspable is False and cons.decision == decisions.TEST


def test_a_stored_model_without_the_part_features_falls_back_to_its_global_width():
    g = _gripper_with_model(gripper_mod.get("default"), [(_plate(), 0.01), (_corrugated(), 0.2)])
    p = assess.finish(Prediction("m", 0.3, 0.42, 1.0, True, {}), g, 0.0)
    q = g.intervals["m"]["q_c"]
    assert p.details["interval_kind"] == "global" and p.interval == pytest.approx([max(0.0, 0.3 - q), 0.3 + q])


def test_decide_on_the_threshold_edges():
    assert decisions.decide(0.2, [0.15, 0.3], 0.15) == "grasp"  # the lower end reaching it is enough
    assert decisions.decide(0.1, [0.05, 0.149], 0.15) == "reject"
    assert decisions.decide(0.1, [0.05, 0.15], 0.15) == "test"
    assert decisions.decide(0.4, [0.3, 0.5], 0.15, gated=True) == "reject"
    assert decisions.decide(None, None, 0.15) is None
    assert decisions.decide(0.2, None, 0.15) == "grasp" and decisions.decide(0.1, None, 0.15) == "reject"


def test_recommend_follows_the_flagged_method_and_says_why():
    g = gripper_mod.get("default")
    g = dataclasses.replace(g, intervals={
        "a": {"q_c": 0.1, "quality": {"n": 31, "decided": 20, "false_grasps": 0}},
        "b": {"q_c": 0.1, "quality": {"n": 31, "decided": 25, "false_grasps": 2}},
        "c": {"q_c": 0.1, "quality": {"n": 31, "decided": 12, "false_grasps": 0}}})
    preds = {n: assess.finish(Prediction(n, 0.3, 0.42, g.force_n(0.3), True, {}), g, 0.0) for n in "abc"}
    rec = decisions.recommend({"predictions": preds}, g)
    # no flag: the most decided method without a false grasp
    assert rec["method"] == "a" and rec["decision"] == "grasp" and rec["interval"] == pytest.approx([0.2, 0.4])
    assert set(rec) == {"method", "decision", "c_combined", "interval", "force_n", "reason"}
    assert "lower end 0.200" in rec["reason"] and "20/31" in rec["reason"]
    g.intervals["c"]["recommended"] = True
    assert decisions.recommend({"predictions": preds}, g)["method"] == "c"
    # the recommended method did not run (or failed): the best of those that answered
    preds["c"] = Prediction("c", None, 0.42, None, None, error="boom")
    assert decisions.recommend({"predictions": preds}, g)["method"] == "a"
    assert decisions.recommend({"predictions": {"b": preds["b"]}}, g) is None


def test_spy_no_interval_of_a_fold_sees_the_held_out_object(spy_registered, monkeypatch):  # noqa: F811
    """Inside each leave-one-out fold, the out-of-fold residuals and the residual-scale model are made from the
    other objects only; the per-part interval is then applied to the held-out one."""
    from workbench import validate as val

    seen = []
    orig_oof, orig_fit = val._out_of_fold, intervals.fit_normalised

    def oof(method, state, rest, gripper, predict_c, k):
        out = orig_oof(method, state, rest, gripper, predict_c, k)
        seen.append({"rest": sorted(o.name for o in rest), "oof": sorted(o.name for o, _ in out)})
        return out

    scale_sizes = []

    def fit(x, residuals, level=0.9):
        scale_sizes.append(len(x))
        return orig_fit(x, residuals, level)

    monkeypatch.setattr(val, "_out_of_fold", oof)
    monkeypatch.setattr(intervals, "fit_normalised", fit)
    train = synthetic_training(8)
    g = gripper_mod.get("default")
    res = val.validate(g, methods=["spy"], objects=train, interval_folds=3, level=0.9, gate=False)
    assert len(seen) == len(train)
    for name, fold in zip(train.names, seen):
        assert name not in fold["rest"] and name not in fold["oof"]
        assert fold["oof"] == fold["rest"]
    # one scale model per fold on its 7 others, then the one for future parts on all 8 LOO residuals
    assert scale_sizes == [len(train) - 1] * len(train) + [len(train)]
    m = res["methods"]["spy"]
    loo = [r for r in m["per_object"] if r["mode"] == "loo"]
    for r in loo:
        assert r["decision"] == decisions.decide(r["predicted_c"], r["interval"], g.threshold_c)
        assert r["covered"] == (r["interval"][0] <= r["measured_c"] <= r["interval"][1])
    d = m["decisions"]
    assert d["grasp"] + d["test"] + d["reject"] == len(train)
    assert d["false_grasps"] == sum(r["decision"] == "grasp" and r["measured_c"] < g.threshold_c for r in loo)
    assert m["intervals"]["coverage"] == pytest.approx(np.mean([r["covered"] for r in loo]))
    assert m["interval_model"]["kind"] == "normalised" and m["interval_model"]["n"] == len(train)


def test_decision_quality_and_recommendation_on_hand_made_rows():
    from workbench import validate as val

    def row(name, measured, decision):
        return {"name": name, "measured_c": measured, "decision": decision}

    rows = [row("flat", 0.4, "grasp"), row("beads", 0.3, "test"), row("wavy", 0.05, "grasp"),
            row("edge", 0.02, "reject"), row("cyl", 0.2, "reject")]
    q = val.decision_quality(rows, 0.15)
    assert (q["grasp"], q["test"], q["reject"], q["decided"]) == (2, 1, 2, 4)
    assert q["false_grasps"] == 1 and q["false_grasp_objects"] == ["wavy"]
    assert q["graspable_grasp"] == 1 and q["ungraspable_reject"] == 1 and q["false_rejects"] == 1
    ok = {"decisions": {**q, "false_grasps": 0}, "intervals": {"coverage": 0.9}, "loo_rmse_n": 50.0}
    more = {"decisions": {**q, "false_grasps": 0, "decided": 5}, "intervals": {"coverage": 0.8},
            "loo_rmse_n": 80.0}
    unsafe = {"decisions": {**q, "decided": 5}, "intervals": {"coverage": 0.9}, "loo_rmse_n": 10.0}
    assert val.recommend_method({"a": ok, "b": more, "c": unsafe})["method"] == "b"
    assert val.recommend_method({"c": unsafe}) is None


# ----------------------------------------------------------------------------- vacuum for a load


def test_holding_force_and_required_dp_known_answers():
    # vertical: F = m (g + a) S = 2 kg * (9.81 + 5) * 2
    assert forces.holding_force_n(2.0, 5.0, 2.0) == pytest.approx(2 * 14.81 * 2)
    # horizontal: F = m (g + a / mu) S
    assert forces.holding_force_n(2.0, 5.0, 2.0, "horizontal", 0.5) == pytest.approx(2 * (9.81 + 10) * 2)
    g = gripper_mod.get("default")
    # Eq. 1 solved: dp = F / (C 0.1 A_tmax)
    assert forces.required_dp_bar(50.0, 0.25, g.a_tmax_mm2) == pytest.approx(50 / (0.25 * 0.1 * g.a_tmax_mm2))
    assert math.isinf(forces.required_dp_bar(50.0, 0.0, g.a_tmax_mm2))
    f = forces.holding_force_n(2.0)
    ok = forces.load_check(0.3, [0.25, 0.35], g, f)
    assert ok["holds"] and ok["dp_required_bar"] == pytest.approx(f / (0.25 * 0.1 * g.a_tmax_mm2))
    assert ok["dp_required_point_bar"] == pytest.approx(f / (0.3 * 0.1 * g.a_tmax_mm2))
    heavy = forces.load_check(0.3, [0.02, 0.5], g, forces.holding_force_n(3.0))
    assert not heavy["holds"] and heavy["reason"].startswith("refused") and "test it" in heavy["reason"]


def test_load_options_are_checked():
    from workbench.errors import WorkbenchError

    spec, warn = forces.load_spec(1.0)
    assert spec["safety"] == 2.0 and not warn
    _, warn = forces.load_spec(1.0, safety=1.2)
    assert warn and "1.5" in warn[0]
    for bad in ({"mass_kg": -1}, {"mass_kg": 1, "safety": 0.5}, {"mass_kg": 1, "load_case": "horizontal"}):
        with pytest.raises(WorkbenchError):
            forces.load_spec(**bad)


def test_cli_mass_gives_the_dp_and_refuses_above_dp_max(cli, shapes_dir):
    import json

    r = cli("predict", str(shapes_dir / "plate.stl"), "-m", "permeability", "-m", "cushion", "--mass", "2",
            "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)[0]
    assert res["load"]["force_required_n"] == pytest.approx(2 * 9.81 * 2)
    p = res["predictions"]["cushion"]
    assert p["decision"] in decisions.DECISIONS and "load" in p
    assert p["load"]["holds"] == (p["load"]["dp_required_bar"] is not None and p["load"]["dp_required_bar"] <= 0.42)
    r = cli("predict", str(shapes_dir / "plate.stl"), "-m", "cushion", "--mass", "40", "--safety", "1.2")
    assert r.returncode == 0 and "below 1.5" in r.stderr and "refused" in r.stdout
    r = cli("predict", str(shapes_dir / "plate.stl"), "-m", "cushion", "--mass", "1", "--load-case", "horizontal")
    assert r.returncode == 2 and "--friction" in r.stderr and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- learning from pulls


def test_refit_all_refits_each_calibrated_method_and_its_per_part_interval(fresh_home):
    """After a new result (a plate measured), `calibrate --all` refits acs on every result and stores a per-part
    interval from out-of-fold residuals; the gripper then gives predictions that interval."""
    from workbench import calibrate as cal
    from workbench.methods import TrainingSet

    g = gripper_mod.get("default")
    old = synthetic_training(7)
    g.methods = {"acs": cal.calibrate("acs", g, objects=old, fast=True).state}
    more = TrainingSet(list(synthetic_training(9, noise=0.02, seed=3)), old.name)
    results = cal.refit_all(g, objects=more, fast=True, folds=3, methods=["acs"])
    (r,) = results
    assert r.calibration.n_objects == 9 and r.n_before == 7 and r.new_results
    assert r.interval["kind"] == "normalised" and r.interval["n"] == 9 and r.cv_rmse_n > 0
    cal.accept_all(results, g)
    stored = gripper_mod.get("default")
    assert stored.calibration("acs")["n_objects"] == 9 and stored.intervals["acs"]["kind"] == "normalised"
    (m,) = assess.instantiate(["acs"])
    from test_calibrate import plate

    p = assess.predict_one(m, plate(150.0, 150.0), stored)
    assert p.details["interval_kind"] == "normalised" and p.decision in decisions.DECISIONS


def test_suggest_ranks_a_test_part_far_from_the_measured_ones_first():
    from workbench import suggest

    measured = [[0.3, 0.0, 1.0, 0.0, 0.0, 0.0], [0.05, 0.0, 1.0, 0.0, 0.0, 0.0], [0.2, 0.0, 1.0, 0.0, 0.0, 0.1],
                [0.25, 0.0, 1.0, 1.0, 0.0, 0.2], [0.1, 0.0, 1.0, 2.0, 0.1, 0.1], [0.3, 0.0, 1.0, 0.0, 0.0, 0.3]]
    model = intervals.ScaleModel(measured, [0.01, 0.01, 0.02, 0.03, 0.02, 0.01], 3, 0.5)
    wavy = [0.2, 0.0, 1.0, 15.0, 0.0, 5.0]
    c = [suggest.Candidate("settled", 0.3, (0.25, 0.35), "grasp", tuple(measured[0])),
         suggest.Candidate("wavy-a", 0.2, (0.05, 0.35), "test", tuple(wavy)),
         suggest.Candidate("wavy-b", 0.2, (0.06, 0.34), "test", tuple(w + 0.1 for w in wavy)),
         suggest.Candidate("near", 0.16, (0.12, 0.2), "test", tuple(measured[2]))]
    ranked = suggest.rank(c, model.to_dict(), 0.15)
    # each wavy part settles itself and would be the nearest measured part of the other: score 2
    assert [s.name for s in ranked[:2]] == ["wavy-a", "wavy-b"] and ranked[0].score == 2
    assert ranked[0].helps == ("wavy-b",) and "nearest measured part of 1 other" in ranked[0].reason
    assert ranked[-1].name == "settled" and ranked[-1].score == 0 and "already decided grasp" in ranked[-1].reason


def test_cli_validate_shows_decisions_and_saves_the_per_part_intervals(cli, tiny_dataset):  # noqa: F811
    import json

    env = {"WORKBENCH_HOME": str(tiny_dataset)}
    r = cli("validate", "--dataset", "tiny", "--method", "acs", "--fast", "--intervals", "3", "--save-intervals",
            "--json", env=env)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    d = out["methods"]["acs"]["decisions"]
    assert d["grasp"] + d["test"] + d["reject"] == out["n_training"] == 4
    assert set(out["methods"]["acs"]["intervals"]) >= {"coverage", "mean_width_c", "median_width_c",
                                                       "mean_width_like_training_c", "mean_width_unlike_training_c"}
    from workbench import gripper as gm

    iv = gm.get("default").intervals["acs"]  # the test's workspace (fresh_home) holds the saved gripper
    assert iv["quality"]["n"] == 4 and iv["quality"]["false_grasps"] == d["false_grasps"]
    assert iv.get("recommended", False) == (out["recommended"] is not None
                                            and out["recommended"]["method"] == "acs")
    r = cli("validate", "--dataset", "tiny", "--method", "acs", "--fast", "--intervals", "3", env=env)
    assert r.returncode == 0 and "grasp/test/reject" in r.stdout and "false grasp" in r.stdout


def test_a_run_of_one_method_keeps_the_flag_with_a_better_stored_record():
    from workbench.validate import merge_intervals

    def rec(decided, rmse, n=31):
        return {"q_c": 0.2, "quality": {"n": n, "decided": decided, "false_grasps": 0, "loo_rmse_n": rmse}}

    old = {"cushion": {**rec(10, 70.0), "recommended": True}, "acs": rec(2, 88.0)}
    merged = merge_intervals(old, {"acs": rec(4, 85.0)}, {"method": "acs"})
    assert merged["cushion"]["recommended"] and "recommended" not in merged["acs"]
    merged = merge_intervals(old, {"acs": rec(12, 85.0)}, {"method": "acs"})
    assert merged["acs"]["recommended"] and "recommended" not in merged["cushion"]
    merged = merge_intervals(old, {"acs": rec(10, 69.0)}, {"method": "acs"})  # a tie on decided: lower RMSE
    assert merged["acs"]["recommended"]
    merged = merge_intervals(old, {"acs": rec(3, 40.0, n=4)}, {"method": "acs"})  # other objects: no rival
    assert merged["acs"]["recommended"] and "recommended" not in merged["cushion"]
    merged = merge_intervals(old, {"cushion": rec(9, 71.0)}, None)  # validated again with a false grasp somewhere
    assert not any(iv.get("recommended") for iv in merged.values())


def test_the_oracle_of_hand_made_rows():
    def row(c, m, gated=False):
        return {"predicted_c": c, "measured_c": m, "gated": gated}

    rows = [row(0.30, 0.40), row(0.30, 0.20), row(0.18, 0.30), row(0.10, 0.20),  # graspable
            row(0.05, 0.02), row(0.12, 0.05), row(0.20, 0.10), row(0.0, 0.01, gated=True)]  # not
    o = decisions.oracle(rows, 0.15, uncovered=1)
    assert (o["n"], o["n_graspable"], o["n_ungraspable"]) == (8, 4, 4)
    assert o["point"] == {"grasp": 3, "reject": 3}  # C ≥ 0.15 on 3 graspable, C < 0.15 on 3 not (1 gated)
    # 0.30 ± 0.10 and 0.30 ± 0.10 reach 0.20 ≥ 0.15: grasp; 0.18 ± 0.12 straddles; 0.05 ± 0.03 rejects;
    # 0.12 ± 0.07 straddles; the gated one rejects
    assert o["covering"] == {"grasp": 2, "reject": 2, "false_grasps": 0}
    assert o["gain_if_uncovered"] == {"grasp": 1, "reject": 1} and (o["best_grasp"], o["best_reject"]) == (3, 3)
    assert decisions.uncovered_needed(o, 3, 3) == 2 and decisions.uncovered_needed(o, 2, 2) == 0
    assert decisions.uncovered_needed(o, 4, 2) is None  # 0.10 for a graspable part: no interval grasps it
