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
