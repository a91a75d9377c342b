"""From a method's raw answer to a verdict: conformal interval, conservative rule and the permeability gate."""

from __future__ import annotations

import dataclasses

import pytest

from workbench import assess, gripper
from workbench.methods import Prediction


def raw(c, method="m"):
    g = gripper.get("default")
    return Prediction(method, c, 0.42, g.force_n(c), c >= g.threshold_c, {})


def with_interval(q):
    g = gripper.get("default")
    return dataclasses.replace(g, intervals={"m": {"q_c": q, "level": 0.9, "n": 31}})


def test_interval_is_added_and_clipped():
    p = assess.finish(raw(0.2), with_interval(0.08), porous_permeability=0.0)
    assert p.interval == pytest.approx([0.12, 0.28])
    p = assess.finish(raw(0.95), with_interval(0.08), porous_permeability=0.0)
    assert p.interval[1] == 1.0


def test_conservative_verdict_uses_the_lower_bound():
    g = with_interval(0.08)
    assert assess.finish(raw(0.2), g, 0.0, assess.Options(conservative=False)).graspable is True
    p = assess.finish(raw(0.2), g, 0.0, assess.Options(conservative=True))
    assert p.graspable is False and p.details["verdict"] == "conservative"
    assert assess.finish(raw(0.3), g, 0.0, assess.Options(conservative=True)).graspable is True


def test_gate_closes_on_an_open_porous_area_and_can_be_switched_off():
    g = gripper.get("default")
    p = assess.finish(raw(0.35), g, porous_permeability=0.4)
    assert p.c_combined == 0.0 and p.force_n == 0.0 and p.graspable is False
    gate = p.details["gate"]
    assert {k: gate[k] for k in ("passed", "s_a_permeability_porous", "max", "ungated_c_combined")} == {
        "passed": False, "s_a_permeability_porous": 0.4, "max": 0.10, "ungated_c_combined": 0.35}
    assert "40%" in gate["reason"]
    p = assess.finish(raw(0.35), g, porous_permeability=0.4, options=assess.Options(gate=False))
    assert p.c_combined == 0.35 and p.graspable is True and "gate" not in p.details
    p = assess.finish(raw(0.35), g, porous_permeability=0.05)
    assert p.details["gate"]["passed"] is True and p.c_combined == 0.35


def test_gate_leaves_classifiers_and_errors_alone():
    g = gripper.get("default")
    cls = Prediction("perm", None, 0.42, None, True, {})
    assert assess.finish(cls, g, 0.5).graspable is True
    err = Prediction("x", None, 0.42, None, None, error="boom")
    assert assess.finish(err, g, 0.5).error == "boom"


def test_cli_shows_the_gate_in_json(cli, shapes_dir, tmp_path):
    """A throwaway plugin method that always says C = 0.5 is gated on the 60 mm square, not on the plate."""
    import json

    from conftest import install_plugin

    env = install_plugin(tmp_path, "half_wb",
        "from workbench.hookspecs import hookimpl\nfrom workbench.methods import Method\n"
        "class Half(Method):\n    name = 'half'\n    description = 'C = 0.5'\n"
        "    def predict(self, grid, gripper, state=None, dp_bar=None):\n"
        "        return self.answer(0.5, gripper, dp_bar)\n"
        "@hookimpl\ndef workbench_register_methods(register):\n    register(Half)\n")
    out = json.loads(cli("predict", shapes_dir / "square60.stl", shapes_dir / "plate.stl", "-m", "half", "--json",
                         env=env).stdout)
    sq, plate = out[0]["predictions"]["half"], out[1]["predictions"]["half"]
    assert sq["c_combined"] == 0.0 and sq["details"]["gate"]["passed"] is False
    assert plate["c_combined"] == 0.5 and plate["details"]["gate"]["passed"] is True
    out = json.loads(cli("predict", shapes_dir / "square60.stl", "-m", "half", "--json", "--no-gate", env=env).stdout)
    assert out[0]["predictions"]["half"]["c_combined"] == 0.5


def test_a_plugin_that_raises_is_that_methods_error_only(cli, shapes_dir, tmp_path):
    import json

    from conftest import install_plugin

    env = install_plugin(tmp_path, "boom_wb",
        "from workbench.hookspecs import hookimpl\nfrom workbench.methods import Method\n"
        "class Boom(Method):\n    name = 'boom'\n    description = 'always fails'\n"
        "    def predict(self, grid, gripper, state=None, dp_bar=None):\n"
        "        raise ZeroDivisionError('division by zero in plugin')\n"
        "@hookimpl\ndef workbench_register_methods(register):\n    register(Boom)\n")
    r = cli("predict", shapes_dir / "plate.stl", "-m", "boom", "-m", "permeability", "--json", env=env)
    assert r.returncode == 0, r.stderr
    preds = json.loads(r.stdout)[0]["predictions"]
    assert "ZeroDivisionError" in preds["boom"]["error"] and preds["boom"]["c_combined"] is None
    assert preds["permeability"]["error"] is None and preds["permeability"]["graspable"] is True
    r = cli("predict", shapes_dir / "plate.stl", "-m", "boom", "-m", "permeability", env={**env, "COLUMNS": "200"})
    assert r.returncode == 0 and "division by zero in plugin" in r.stdout
    # when no method asked answers, the part failed: exit 2, alone and in a batch
    r = cli("predict", shapes_dir / "plate.stl", "-m", "boom", "--json", env=env)
    assert r.returncode == 2 and "no method answered" in r.stderr
    assert "ZeroDivisionError" in json.loads(r.stdout)[0]["predictions"]["boom"]["error"]
    r = cli("predict", shapes_dir / "plate.stl", "-m", "boom", "--jobs", "1", "--json", env=env)
    assert r.returncode == 2


def test_two_threads_wanting_the_same_fit_share_one():
    """The TUI runs every method in its own thread and `ensemble` fits `cpd` too: one fit, not two at once."""
    import threading
    import time

    from test_calibrate import synthetic_training
    from workbench.methods import Method

    calls = []

    class Slow(Method):
        name = "slow-fit"
        needs_training = True

        def fit(self, training, gripper, progress=None):
            calls.append(threading.get_ident())
            time.sleep(0.3)
            return {"mean": 0.2}

    training = synthetic_training()
    g, results = gripper.get("default"), []
    threads = [threading.Thread(target=lambda: results.append(assess.state_for(Slow(), g, lambda _g: training)))
               for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and results == [{"mean": 0.2}] * 3


def test_a_gripper_edited_physically_in_the_same_process_gets_a_new_fit():
    """The fit cache keys on what the gripper is, not its name: 150 mm edited to 120 mm is refitted, and a change
    that is only its description is not."""
    from test_calibrate import synthetic_training
    from workbench.methods import Method

    class Diameter(Method):
        name = "diameter-fit"
        needs_training = True

        def fit(self, training, gripper, progress=None):
            return {"diameter_mm": gripper.diameter_mm}

    training = synthetic_training()
    g150 = gripper.get("default")
    assert g150.diameter_mm == 150.0
    g120 = dataclasses.replace(g150, diameter_mm=120.0, a_tmax_mm2=None)
    assert assess.state_for(Diameter(), g150, lambda _g: training) == {"diameter_mm": 150.0}
    assert assess.state_for(Diameter(), g120, lambda _g: training) == {"diameter_mm": 120.0}
    renamed = dataclasses.replace(g120, description="the same gripper, described")
    assert assess.state_for(Diameter(), renamed, lambda _g: training) == {"diameter_mm": 120.0}


def test_predict_one_asks_a_get_grid_callable_for_every_grid(shapes_dir):
    """The TUI hands `predict_one` one callable; every grid the method and the gate want comes from it."""
    from workbench import geometry
    from workbench.plugins import get_manager

    asked = []
    geom = geometry.load(shapes_dir / "plate.stl")
    shared = assess.grid_getter(geom)

    def get_grid(params):
        asked.append(params)
        return shared(params)

    m = get_manager().methods()["permeability"]()
    p = assess.predict_one(m, geom, gripper.get("default"), get_grid=get_grid)
    from workbench.grid import GridParams

    assert p.error is None and p.graspable is True and asked and set(asked) == {GridParams()}


def test_a_method_that_combines_others_gets_their_answers_of_this_assessment_not_a_second_prediction(shapes_dir):
    """`ensemble` asks its bases through `assess.raw_answer`: within one assessment a base that already answered on
    the same grid with the same state is not asked again, and the combiner gets its raw answer (before the base's
    own interval and gate), not the copy `finish` changed; outside an assessment the base predicts."""
    from workbench import geometry
    from workbench.methods import Method

    calls = []

    class Base(Method):
        name = "counted-base"

        def predict(self, grid, gripper, state, dp_bar=None):
            calls.append(grid)
            return self.answer(0.3, gripper, dp_bar, {})

    class Combines(Method):
        name = "combines"

        def predict(self, grid, gripper, state, dp_bar=None):
            base = assess.raw_answer(Base(), grid, gripper, None)
            return self.answer(base.c_combined / 2, gripper, dp_bar, {"gate_in_base": "gate" in base.details})

    g = gripper.get("default")
    geom = geometry.load(shapes_dir / "plate.stl")
    res = assess.assess(geom, g, [Base(), Combines()])
    assert len(calls) == 1
    assert res["predictions"]["counted-base"].details["gate"]["passed"]
    assert res["predictions"]["combines"].c_combined == pytest.approx(0.15)
    assert res["predictions"]["combines"].details["gate_in_base"] is False
    assess.raw_answer(Base(), calls[0], g, None)
    assert len(calls) == 2
