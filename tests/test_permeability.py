"""The permeability pre-filter (Eq. 2) at the gripper and porous-area diameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import gripper
from workbench.grid import from_heights
from workbench.plugins import get_manager


def square(side_mm, d=1.0, field_mm=300):
    x = np.arange(-field_mm / 2, field_mm / 2 + d, d)
    X, Y = np.meshgrid(x, x)
    h = np.where((np.abs(X) <= side_mm / 2) & (np.abs(Y) <= side_mm / 2), 10.0, np.nan)
    return from_heights(h, d, (x[0], x[0]))


def method(**kw):
    return get_manager().methods()["permeability"](**kw)


def test_square_60_on_150_gripper():
    g = gripper.get("default")
    p = method().predict(square(60), g)
    assert p.details["s_a_permeability"] == pytest.approx(1 - 3600 / (math.pi * 75**2), abs=0.01)
    assert p.details["s_a_permeability_porous"] == pytest.approx(1 - 3600 / (math.pi * 47.5**2), abs=0.02)  # 61 x 61 edge cells
    assert p.graspable is False and p.c_combined is None and p.force_n is None


def test_part_covering_the_porous_area_passes_even_if_smaller_than_the_gripper():
    g = gripper.get("default")
    p = method().predict(square(100), g)  # 100 mm square covers the 95 mm porous disc entirely
    assert p.details["s_a_permeability_porous"] == 0.0
    assert p.details["s_a_permeability"] > 0.3
    assert p.graspable is True


def test_threshold_is_configurable():
    g = gripper.get("default")
    grid = square(88)  # corners of the 95 mm disc stick out: a few percent open
    open_frac = method().predict(grid, g).details["s_a_permeability_porous"]
    assert 0.02 < open_frac < 0.10
    assert method(max_porous_permeability=0.10).predict(grid, g).graspable is True
    assert method(max_porous_permeability=0.01).predict(grid, g).graspable is False
