"""Gripper configurations and the force model (Eq. 1)."""

from __future__ import annotations

import json
import math

import pytest

from workbench import forces, gripper
from workbench.errors import ConfigError


def test_default_gripper_is_the_papers():
    g = gripper.get("default")
    assert g.diameter_mm == 150 and g.porous_diameter_mm == 95
    assert g.dp_max_bar == 0.42 and g.threshold_c == 0.15
    assert g.a_tmax_mm2 == pytest.approx(math.pi * 150**2 / 4)


def test_force_model_c_015_at_042_bar_is_111_3_n():
    g = gripper.get("default")
    assert g.force_n(0.15, 0.42) == pytest.approx(111.3, abs=0.05)  # paper 3.3
    assert forces.force_n(1.0, 1.0, 100.0) == pytest.approx(10.0)  # 1 bar on 100 mm^2 is 10 N
    assert forces.c_from_force(g.force_n(0.3, 0.2), 0.2, g.a_tmax_mm2) == pytest.approx(0.3)


def test_min_dp_formula():
    # dp = m g S / (C A_tmax): 5 kg, S = 2, C = 0.3 on the default gripper
    a = math.pi * 150**2 / 4
    dp = forces.min_dp_bar(5.0, 2.0, 0.3, a)
    assert dp == pytest.approx(5 * 9.81 * 2 / (0.3 * 0.1 * a))
    assert forces.min_dp_bar(5.0, 2.0, 0.0, a) == math.inf


def test_new_membrane_is_a_new_file(fresh_home):
    g = gripper.get("default")
    stiff = gripper.Gripper.from_dict({**g.to_dict(), "name": "stiff", "membrane": "2 mm PU", "a_tmax_mm2": 15000.0})
    path = gripper.save(stiff)
    assert path.parent == fresh_home / "grippers"
    back = gripper.get("stiff")
    assert back.membrane == "2 mm PU" and back.a_tmax_mm2 == 15000.0
    assert "stiff" in gripper.available() and "default" in gripper.available()


def test_workspace_gripper_overrides_shipped(fresh_home):
    g = gripper.get("default")
    g.methods["dummy"] = {"a": 1.0}
    gripper.save(g)
    assert gripper.get("default").methods["dummy"] == {"a": 1.0}


def test_a_gripper_read_again_is_its_own_object_and_a_saved_or_edited_file_is_read_anew(fresh_home):
    a = gripper.get("default")
    a.methods["scratch"] = {"x": 1.0}  # a caller changing its copy changes no one else's
    assert "scratch" not in gripper.get("default").methods and gripper.get("default") is not a
    a.description = "saved"
    gripper.save(a)
    assert gripper.get("default").methods["scratch"] == {"x": 1.0}
    path = fresh_home / "grippers" / "default.toml"
    text = path.read_text()
    path.write_text(text.replace('description = "saved"', 'description = "SAVED"'))  # in place, same size
    assert gripper.get("default").description == "SAVED"


@pytest.mark.parametrize("bad", [{"diameter_mm": -1}, {"porous_diameter_mm": 200}, {"threshold_c": 2},
                                 {"dp_max_bar": 0}, {"colour": "red"}, {"name": "a b"}])
def test_invalid_gripper_rejected(bad):
    data = {"name": "x", **bad}
    with pytest.raises(ConfigError):
        gripper.Gripper.from_dict(data)


def test_broken_toml_is_a_config_error(fresh_home):
    (fresh_home / "grippers").mkdir(exist_ok=True)
    (fresh_home / "grippers" / "broken.toml").write_text("name = [")
    errors = []
    assert "default" in gripper.available(errors)  # one bad file does not hide the others
    assert "broken.toml" in str(errors[0])
    with pytest.raises(ConfigError) as exc:
        gripper.get("broken")
    assert "broken.toml" in str(exc.value)


def test_an_invalid_gripper_file_says_what_is_wrong_not_unknown(fresh_home, cli):
    (fresh_home / "grippers").mkdir(exist_ok=True)
    (fresh_home / "grippers" / "neg.toml").write_text('name = "neg"\ndiameter_mm = -100\n')
    with pytest.raises(ConfigError) as exc:
        gripper.get("neg")
    assert "neg.toml" in str(exc.value) and "diameter_mm must be a positive number" in str(exc.value)
    r = cli("grippers", "--json", env={"WORKBENCH_HOME": str(fresh_home)})
    assert r.returncode == 0 and "neg" not in [g["name"] for g in json.loads(r.stdout)]
    assert "skipped" in r.stderr and "neg.toml" in r.stderr  # left out, but not silently


def test_a_new_gripper_without_results_is_told_to_register_some():
    from workbench import assess
    from workbench.errors import MethodError
    from workbench.methods import TrainingSet

    small = gripper.Gripper.from_dict({"name": "small", "diameter_mm": 120, "porous_diameter_mm": 80})
    acs = assess.instantiate(["acs"])[0]
    with pytest.raises(MethodError) as exc:
        assess.state_for(acs, small, lambda g: TrainingSet())
    assert "workbench results add OBJECT --gripper small" in str(exc.value)
    assert "dataset build paper-training" in gripper.training_hint("default")  # the paper's values are default's


def test_a_gripper_form_saved_unchanged_is_no_physical_change():
    """Editing only the description must not drop the calibrations: the form's numbers round-trip."""
    from workbench.gripper import physical_changes
    from workbench.tui.datasets import form_values, gripper_from_form

    g = gripper.get("default")
    values = {**form_values(g), "description": "re-worded"}
    assert physical_changes(g, gripper_from_form(values, {})) == []
    assert physical_changes(g, gripper_from_form({**values, "diameter_mm": "120", "a_tmax_mm2": ""}, {})) == [
        "diameter_mm", "a_tmax_mm2"]
    assert physical_changes(g, gripper_from_form({**values, "membrane": "silicone"}, {})) == ["membrane"]
