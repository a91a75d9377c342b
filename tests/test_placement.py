"""Placement over a part larger than the gripper, and the least vacuum that holds a mass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import gripper, placement
from workbench.executor import get_executor
from workbench.grid import from_heights
from workbench.methods import Method


class Smoothness(Method):
    """Test method: C = 0.4 x the fraction of the disc's cells that are flat (neighbour steps under 1 mm)."""

    name = "smoothness"
    description = "test"

    def predict(self, grid, gripper, state=None, dp_bar=None):
        h = grid.height_mm
        dx = np.abs(np.diff(h, axis=1, append=np.nan))
        dy = np.abs(np.diff(h, axis=0, append=np.nan))
        flat = np.nan_to_num(np.fmax(dx, dy), nan=0.0) < 1.0
        flat &= ~grid.permeable & grid.inside_mask
        return self.answer(0.4 * flat.sum() / max(grid.inside_mask.sum(), 1), gripper, dp_bar)


def half_and_half(d=2.0):
    """400 x 200 mm: flat for x < 0, corrugated (6 mm, 10 mm period) for x > 0."""
    x = np.arange(-200, 200 + d, d)
    y = np.arange(-100, 100 + d, d)
    X, _ = np.meshgrid(x, y)
    h = np.where(X < 0, 10.0, 10 + 6 * np.abs(np.sin(X * np.pi / 10)))
    return from_heights(h, d, (x[0], y[0]))


def test_flat_half_wins():
    g = gripper.get("default")
    pm = placement.place(half_and_half(), Smoothness(), g, None, step_mm=10)
    best = pm.best()
    assert best["x_mm"] <= -75 + 1e-9  # the whole disc on the flat half
    assert best["c_combined"] == pytest.approx(0.4, abs=0.01)
    assert best["force_n"] == pytest.approx(g.force_n(best["c_combined"]))
    # the corrugated side is worse everywhere
    right = pm.force_n[:, pm.x_mm >= 75]
    assert np.nanmax(right) < 0.5 * best["force_n"]


# a hand-made analytical-contact-score calibration: C = 0.4 S_a_extended
ACS_STATE = {"fit": "linear", "d_grid_mm": 4.0, "z_stat": 0.2, "z_grasp_mm": 3.0, "z_comb_mm": 2.0,
             "diameter_mm": 150.0, "region_diameter_mm": 150.0, "connectivity": 8, "combine": "top",
             "coefficients": [0.4, 0.0]}


def test_parallel_placement_gives_the_same_map_and_acs_places_on_the_flat_half():
    from workbench.plugins import get_manager

    g = gripper.get("default")
    acs = get_manager().methods()["acs"]()  # workers find methods by their registered name
    grid = half_and_half(4.0)
    serial = placement.place(grid, acs, g, ACS_STATE, step_mm=20)
    with get_executor("local", jobs=2) as ex:
        par = placement.place(grid, acs, g, ACS_STATE, step_mm=20, executor=ex)
    assert np.array_equal(serial.c_combined, par.c_combined, equal_nan=True)
    assert serial.best() == par.best()
    assert serial.best()["x_mm"] <= -75 and serial.best()["c_combined"] == pytest.approx(0.4, abs=0.01)


def test_min_dp_for_best_position():
    g = gripper.get("default")
    best = {"c_combined": 0.3, "force_n": g.force_n(0.3), "x_mm": 0, "y_mm": 0}
    dp = placement.min_dp_for(best, g, 5.0, 2.0)
    assert dp == pytest.approx(5 * 9.81 * 2 / (0.3 * 0.1 * math.pi * 75**2))
    assert placement.min_dp_for(best, g, 500.0, 2.0) is None  # more than dp_max can hold
    assert placement.min_dp_for({"c_combined": 0.0}, g, 1.0, 1.0) is None


class Constant(Method):
    """Test method: the same C wherever it is put, holes or not (as a method blind to permeability would be)."""

    name = "constant"
    description = "test"
    c = 0.3

    def predict(self, grid, gripper, state=None, dp_bar=None):
        return self.answer(self.c, gripper, dp_bar)


def plate_with_hole(d=2.0, hole_mm=60.0):
    """300 x 120 mm flat plate with a round through-hole in the middle."""
    x = np.arange(-150, 150 + d, d)
    y = np.arange(-60, 60 + d, d)
    X, Y = np.meshgrid(x, y)
    return from_heights(np.where(np.hypot(X, Y) <= hole_mm / 2, np.nan, 10.0), d, (x[0], y[0]))


def test_porous_permeability_at_each_centre_is_the_cuts():
    rng = np.random.default_rng(3)
    h = np.where(rng.random((70, 90)) < 0.3, np.nan, 5.0)
    grid = from_heights(h, 1.5, (-40.25, 10.0))
    centres = np.column_stack([rng.uniform(-80, 130, 300), rng.uniform(-30, 150, 300)])
    centres[:4] = [(-40.25, 10.0), (0.0, 50.0), (500.0, 500.0), (-300.0, 20.0)]  # on a cell, far beyond
    got = placement.porous_permeability(grid, 95.0, centres)
    want = [grid.s_a_permeability(95.0, (float(x), float(y))) for x, y in centres]
    assert np.array_equal(got, want)


def test_each_position_passes_the_permeability_gate_as_predict_does():
    """A method that ignores the hole once put the porous area half over it (C 0.3); the core's gate now closes
    every position where the porous area is more than gate_max open, exactly as `predict` gates a part."""
    from workbench.assess import Options

    g = gripper.get("default")
    grid = plate_with_hole()
    pm = placement.place(grid, Constant(), g, None, step_mm=10)
    X, Y = np.meshgrid(pm.x_mm, pm.y_mm)
    done = np.isfinite(pm.c_combined)
    s = np.array([grid.s_a_permeability(g.porous_diameter_mm, (x, y)) for x, y in zip(X[done], Y[done])])
    # the 60 mm hole is a hole of the part: the gate's second rule closes every position with two of its cells
    # under the porous area (no pump data), the first one where the margin is over 10 % open
    cx, cy = grid.cell_centres_mm()
    in_hole = grid.permeable & (np.hypot(cx, cy) <= 30)
    n_hole = np.array([(in_hole & (np.hypot(cx - x, cy - y) <= g.porous_diameter_mm / 2)).sum()
                       for x, y in zip(X[done], Y[done])])
    n_disc = np.array([grid.count_in_disc(g.porous_diameter_mm, (x, y))[0] for x, y in zip(X[done], Y[done])])
    closed = (s - n_hole / n_disc > g.gate_max_porous_permeability) | (n_hole >= 2)
    assert closed.any() and (~closed).any() and (closed & (s <= g.gate_max_porous_permeability)).any()
    assert np.array_equal(pm.gated[done], closed)
    assert np.array_equal(pm.c_combined[done], np.where(closed, 0.0, 0.3))
    assert np.array_equal(pm.force_n[done], np.where(closed, 0.0, g.force_n(0.3)))
    assert np.array_equal(pm.graspable[done], ~closed & (0.3 >= g.threshold_c))
    best = pm.best()
    assert best["c_combined"] == 0.3 and not best["gated"]
    assert grid.s_a_permeability(g.porous_diameter_mm, (best["x_mm"], best["y_mm"])) <= g.gate_max_porous_permeability
    assert not (in_hole & (np.hypot(cx - best["x_mm"], cy - best["y_mm"]) <= g.porous_diameter_mm / 2)).any()
    # --no-gate: the method's own answer everywhere, as predict --no-gate
    open_ = placement.place(grid, Constant(), g, None, step_mm=10, options=Options(gate=False))
    assert np.all(open_.c_combined[done] == 0.3) and not open_.gated.any() and open_.s_a_porous is None


def test_a_gated_position_does_not_ask_the_method():
    """Its answer is C = 0 whatever the method says; for cpd each position asked costs registrations."""
    asked = []

    class Counting(Constant):
        def predict_positions(self, grid, gripper, state, centres_mm, dp_bar=None):
            asked.extend(map(tuple, np.asarray(centres_mm)))
            return super().predict_positions(grid, gripper, state, centres_mm, dp_bar)

    g = gripper.get("default")
    pm = placement.place(plate_with_hole(), Counting(), g, None, step_mm=10)
    X, Y = np.meshgrid(pm.x_mm, pm.y_mm)
    assert pm.gated.any() and len(asked) == int((np.isfinite(pm.c_combined) & ~pm.gated).sum())
    assert not any(pm.gated[np.isclose(Y, y) & np.isclose(X, x)].any() for x, y in asked)


def test_a_tiny_part_is_not_graspable_anywhere():
    """A 6 mm square under a 95 mm porous area is ~99 % open: C 0, not the method's intercept."""
    g = gripper.get("default")
    m = Constant()
    m.c = 0.064
    pm = placement.place(from_heights(np.full((7, 7), 5.0)), m, g, None, step_mm=5)
    best = pm.best()
    assert best["c_combined"] == 0.0 and best["force_n"] == 0.0 and not best["graspable"] and best["gated"]
    assert placement.min_dp_for(best, g, 0.1, 2.0) is None


def test_gate_judged_on_another_grid_and_in_workers_is_the_same():
    from workbench.plugins import get_manager

    g = gripper.get("default")
    acs = get_manager().methods()["acs"]()
    grid = plate_with_hole(4.0)
    serial = placement.place(grid, acs, g, ACS_STATE, step_mm=20, gate_grid=plate_with_hole(2.0))
    with get_executor("local", jobs=2) as ex:
        par = placement.place(grid, acs, g, ACS_STATE, step_mm=20, executor=ex, gate_grid=plate_with_hole(2.0))
    assert serial.gated.any() and np.array_equal(serial.gated, par.gated)
    assert np.array_equal(serial.c_combined, par.c_combined, equal_nan=True)
    assert np.all(serial.c_combined[serial.gated] == 0)


@pytest.mark.parametrize("dp", [0.9, 0.0, -0.1])
def test_dp_outside_the_grippers_range_is_refused(dp):
    from workbench.errors import WorkbenchError

    g = gripper.get("default")
    with pytest.raises(WorkbenchError, match=r"outside \(0, "):
        placement.place(half_and_half(), Smoothness(), g, None, step_mm=50, dp_bar=dp)
    assert placement.place(half_and_half(), Smoothness(), g, None, step_mm=50, dp_bar=0.2).dp_bar == 0.2


def test_cli_place_refuses_dp_as_predict_does(cli, shapes_dir):
    place = cli("place", shapes_dir / "plate.stl", "--dp", "0.9")
    predict = cli("predict", shapes_dir / "plate.stl", "--dp", "0.9")
    assert place.returncode == predict.returncode == 2
    assert place.stderr == predict.stderr
    assert place.stderr.startswith("workbench: error: --dp 0.9 is outside (0, ") and place.stderr.count("\n") == 1


def test_cli_place_gates_by_default(cli, shapes_dir):
    """A 60 mm square leaves about half the 95 mm porous area open wherever the gripper sits."""
    import json

    on = cli("place", shapes_dir / "square60.stl", "--step", "10", "--json")
    off = cli("place", shapes_dir / "square60.stl", "--step", "10", "--json", "--no-gate")
    assert on.returncode == off.returncode == 0, on.stderr + off.stderr
    on, off = json.loads(on.stdout), json.loads(off.stdout)
    assert on["gate"] and on["n_gated"] == on["n_evaluated"] > 0
    assert on["best"]["c_combined"] == 0 and not on["best"]["graspable"] and on["best"]["gated"]
    assert not off["gate"] and off["n_gated"] == 0 and off["best"]["c_combined"] > 0


def test_cli_place_in_a_pipe_prints_the_numbers_not_the_picture(cli, shapes_dir):
    r = cli("place", shapes_dir / "plate.stl", "--step", "20")
    assert r.returncode == 0, r.stderr
    assert "▀" not in r.stdout and "best position" in r.stdout


# ----------------------------------------------------------------------------- the load at the best position
def test_at_position_judges_one_centre_as_the_map_did():
    g = gripper.get("default")
    grid = half_and_half()
    m = Smoothness()
    pm = placement.place(grid, m, g, None, step_mm=20.0)
    best = pm.best()
    p = placement.at_position(grid, m, g, None, best["x_mm"], best["y_mm"])
    assert p.c_combined == pytest.approx(best["c_combined"]) and p.graspable == best["graspable"]
    holed = plate_with_hole()
    p = placement.at_position(holed, Constant(), g, None, 0.0, 0.0)  # over the hole: the gate closes
    assert p.c_combined == 0 and not p.graspable and p.decision == "reject"


def test_cli_place_mass_gives_the_dp_at_the_best_position_and_refuses_above_dp_max(cli, shapes_dir):
    import json

    g = gripper.get("default")
    r = cli("place", shapes_dir / "plate.stl", "--step", "20", "--mass", "2", "--accel", "5", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    best, load = out["best"], out["load"]
    force = 2 * (9.81 + 5) * 2  # F = m (g + a) S, S = 2 by default
    assert load["force_required_n"] == pytest.approx(force) and best["load"]["holds"]
    low, c = best["interval"][0], best["c_combined"]
    assert low < c and best["decision"] in ("grasp", "test", "reject")
    assert best["load"]["dp_required_bar"] == pytest.approx(force / (low * 0.1 * g.a_tmax_mm2))
    assert best["load"]["dp_required_point_bar"] == pytest.approx(force / (c * 0.1 * g.a_tmax_mm2))
    assert out["min_dp_bar"] == pytest.approx(best["load"]["dp_required_point_bar"])
    heavy = json.loads(cli("place", shapes_dir / "plate.stl", "--step", "20", "--mass", "60", "--json").stdout)
    assert not heavy["best"]["load"]["holds"] and heavy["best"]["load"]["reason"].startswith("refused")
    table = cli("place", shapes_dir / "plate.stl", "--step", "20", "--mass", "60", "--safety", "1.2",
                "--load-case", "horizontal", "--friction", "0.5")
    assert table.returncode == 0 and "holding force" in table.stdout and "best position: refused" in table.stdout
    assert "safety factor 1.2 is below 1.5" in table.stderr
    bad = cli("place", shapes_dir / "plate.stl", "--mass", "2", "--load-case", "horizontal")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--friction" in bad.stderr
