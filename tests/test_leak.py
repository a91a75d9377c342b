"""The leak model (orifice flow against the pump curve), the gate with pump data, reached Δp in the store and the
leak calibration from attempts."""

from __future__ import annotations

import dataclasses
import math

import pytest

from workbench import assess, gripper, leak, openings
from workbench.errors import ConfigError

from test_openings import TWENTY_UNDER, Fixed, plate_with_holes

G = gripper.get("default")
PUMP = dataclasses.replace(G, pump_flow_m3_h=4.0, pump_ultimate_vacuum_bar=0.9)


def test_orifice_flow_by_hand():
    # 0.61 * 3.14159e-6 m² * sqrt(2 * 42000 Pa / 1.204 kg/m³) = 5.06e-4 m³/s
    assert leak.orifice_flow_m3_s(math.pi, 0.42, 0.61) == pytest.approx(0.61 * math.pi * 1e-6 * math.sqrt(84000 / 1.204))
    assert leak.orifice_flow_m3_s(math.pi, 0.42, 0.61) * 3600 == pytest.approx(1.82, abs=0.01)


def test_reached_dp_balances_pump_and_leak():
    assert leak.reached_dp_bar(0.0, PUMP) == 0.42  # no holes: the regulator's set Δp
    dp = leak.reached_dp_bar(math.pi, PUMP)  # one 2 mm hole
    assert 0.0 < dp < 0.42
    assert leak.pump_flow_m3_s(dp, PUMP) == pytest.approx(leak.orifice_flow_m3_s(math.pi, dp, 0.61), rel=1e-6)
    # 3.5 cm² of holes: the vacuum is gone (paper 3.1: 0-0.05 bar for its leaking objects)
    assert leak.reached_dp_bar(350.0, PUMP) < 0.001
    areas = [1, 10, 100, 1000]
    dps = [leak.reached_dp_bar(a, PUMP) for a in areas]
    assert dps == sorted(dps, reverse=True)
    assert leak.reached_dp_bar(10.0, PUMP, set_dp_bar=0.01) == 0.01  # a strong enough pump holds a low set Δp


def test_pump_table_is_interpolated():
    table = dataclasses.replace(G, pump_curve=[[0.0, 4.0], [0.45, 2.0], [0.9, 0.0]])
    assert leak.pump_flow_m3_s(0.225, table) == pytest.approx(3.0 / 3600 * (1 - 0.225 / leak.P_ATM_BAR))
    assert leak.has_pump(table) and not leak.has_pump(G)


def test_pump_fields_are_checked():
    with pytest.raises(ConfigError, match="both pump_flow_m3_h"):
        dataclasses.replace(G, pump_flow_m3_h=4.0)
    with pytest.raises(ConfigError, match="pump_ultimate_vacuum_bar"):
        dataclasses.replace(G, pump_flow_m3_h=4.0, pump_ultimate_vacuum_bar=2.0)
    with pytest.raises(ConfigError, match="pump_curve"):
        dataclasses.replace(G, pump_curve=[[0.5, 1.0], [0.1, 2.0]])
    with pytest.raises(ConfigError, match="leak_cd"):
        dataclasses.replace(G, leak_cd=1.5)
    with pytest.raises(ConfigError, match="pump_flow_m3_h must be a positive number"):
        dataclasses.replace(G, pump_flow_m3_h=True, pump_ultimate_vacuum_bar=0.9)  # TOML's true is no flow


def test_with_pump_data_the_holes_lower_the_vacuum_and_the_force():
    grid = plate_with_holes(TWENTY_UNDER)  # 260 mm² of holes under the porous area
    pred = assess.finish(Fixed().predict(grid, PUMP), PUMP, grid.s_a_permeability(95.0), assess.Options(),
                         openings.measure(grid, PUMP))
    gate = pred.details["gate"]
    assert gate["passed"] is True and gate["dp_reached_bar"] == pytest.approx(leak.reached_dp_bar(260.0, PUMP))
    assert pred.c_combined == pytest.approx(0.3 * gate["dp_reached_bar"] / 0.42)
    assert pred.force_n == pytest.approx(PUMP.force_n(0.3, gate["dp_reached_bar"]))
    assert pred.decision == "reject" and pred.graspable is False
    assert gate["leak"].startswith("through 2.6 cm² of holes your pump reaches") and gate["leak"].endswith(" N")


def test_a_small_hole_with_a_pump_costs_vacuum_but_the_part_stays_graspable():
    grid = plate_with_holes([(0.0, 0.0)], hole_diameter_mm=2.0)  # 5 cells: above the 2 mm² floor
    found = openings.measure(grid, PUMP)
    assert found["n_holes"] == 1
    pred = assess.finish(Fixed().predict(grid, PUMP), PUMP, grid.s_a_permeability(95.0), assess.Options(), found)
    assert 0.15 < pred.c_combined < 0.3 and pred.graspable is True
    no_pump = assess.finish(Fixed().predict(grid, G), G, grid.s_a_permeability(95.0), assess.Options(), found)
    assert no_pump.decision == "reject"


def test_calibrate_cd_recovers_the_coefficient_of_the_attempts():
    truth = dataclasses.replace(PUMP, leak_cd=0.4)
    samples = [(a, leak.reached_dp_bar(a, truth), 0.42) for a in (1.0, 8.0, 20.0, 50.0)]
    assert samples[0][1] == 0.42  # 1 mm² at C_d 0.4: the pump holds the set Δp, so that attempt tells nothing
    fit = leak.calibrate_cd(samples, PUMP)
    assert fit["leak_cd"] == pytest.approx(0.4, rel=1e-4) and fit["n_attempts"] == 3
    with pytest.raises(ValueError, match="no pump data"):
        leak.calibrate_cd(samples, G)
    with pytest.raises(ValueError, match="no attempt"):
        leak.calibrate_cd([(0.0, 0.1)], PUMP)


# -- the store and the CLI ---------------------------------------------------------------------------------------
@pytest.fixture
def holed_part(tmp_path):
    import workbench_shapes.meshes as M

    m = M.difference(M.block(160, 160, 0, 5, cell_mm=20),
                     [M.cylinder_z(2.0, -1.0, 6.0, sections=48, xy_mm=(x, 0.0)) for x in (-20.0, 0.0, 20.0)])
    path = tmp_path / "holed.stl"
    m.export(path)
    return path


def _register(path):
    from workbench.store import Store

    with Store() as st:
        st.add_dataset("shop")
        st.add_object("shop", "holed", path)


def test_reached_dp_is_stored_reported_and_calibrates_the_leak(fresh_home, holed_part, cli):
    import json

    from workbench import calibrate
    from workbench.store import Store

    gripper.save(dataclasses.replace(PUMP, name="pumped", path=""))
    truth = dataclasses.replace(PUMP, name="pumped", leak_cd=0.45)
    area = 3 * 0.5 * 48 * 4.0 * math.sin(2 * math.pi / 48)  # three 4 mm 48-gons
    reached = leak.reached_dp_bar(area, truth)
    _register(holed_part)
    r = cli("results", "add", "holed", "--gripper", "pumped", "--dp", "0.42", "--force", "3", "--reached",
            f"{reached:.6f}")
    assert r.returncode == 0, r.stderr
    assert "far below the set one" in r.stderr
    with Store() as st:
        (a,) = st.attempts("holed", "pumped")
    assert a.dp_reached_bar == pytest.approx(reached, abs=1e-6) and a.dp_bar == 0.42
    result = calibrate.calibrate_leak("pumped")
    assert result.state["leak_cd"] == pytest.approx(0.45, rel=0.03) and result.objects == ["holed"]
    out = json.loads(cli("calibrate", "-m", "leak", "--gripper", "pumped", "--json").stdout)
    assert out["state"]["leak_cd"] == pytest.approx(0.45, rel=0.03) and out["saved"]
    assert gripper.get("pumped").leak_cd == pytest.approx(0.45, rel=0.03)


def test_calibrating_the_leak_without_such_attempts_says_what_to_do(fresh_home, cli):
    gripper.save(dataclasses.replace(PUMP, name="pumped", path=""))
    r = cli("calibrate", "-m", "leak", "--gripper", "pumped")
    assert r.returncode == 2 and "--reached" in r.stderr and "Traceback" not in r.stderr


def test_a_reached_dp_out_of_range_is_refused(fresh_home, holed_part, cli):
    _register(holed_part)
    r = cli("results", "add", "holed", "--dp", "0.42", "--force", "3", "--reached", "0.9")
    assert r.returncode == 2 and "reached Δp = 0.9 bar" in r.stderr


def test_reached_dp_survives_a_csv_export_and_import(fresh_home, holed_part, tmp_path):
    from workbench import datasets
    from workbench.results import read_results_csv
    from workbench.store import Store

    _register(holed_part)
    with Store() as st:
        st.add_attempts("holed", "default", [(0.42, 3.0, 0.02), (0.3, 2.0)])
        path = tmp_path / "out.csv"
        assert datasets.write_results_csv(path, st) == 2
        rows = read_results_csv(path)
        assert [r.get("dp_reached_bar") or None for r in rows] == ["0.02", None]
        st.delete_attempts([a.id for a in st.attempts("holed")])
        st.add_entries(rows)
        assert [a.dp_reached_bar for a in st.attempts("holed")] == [0.02, None]


def test_the_vacuum_a_load_needs_is_held_against_what_the_pump_reaches_through_the_holes():
    from workbench import forces, gripper as gripper_mod

    g = gripper_mod.get("default")
    need = forces.load_check(0.3, [0.25, 0.35], g, 40.0)  # 40 N at C 0.25 on 17671 mm²: 0.0905 bar
    assert need["holds"] and need["dp_max_bar"] == g.dp_max_bar
    # the same part through holes where the pump reaches only 0.05 bar: C was scaled by 0.05/0.42
    f = 0.05 / 0.42
    preds = {"m": {"c_combined": 0.3 * f, "interval": [0.25 * f, 0.35 * f],
                   "details": {"gate": {"passed": True, "dp_reached_bar": 0.05, "dp_factor": f,
                                        "ungated_c_combined": 0.3}}}}
    forces.apply_load(preds, g, {"force_required_n": 40.0})
    load = preds["m"]["load"]
    assert not load["holds"] and load["dp_max_bar"] == pytest.approx(0.05)
    assert load["dp_required_bar"] == pytest.approx(need["dp_required_bar"])  # the part's own C, not the scaled one
    assert "the pump reaches through the holes" in load["reason"]
