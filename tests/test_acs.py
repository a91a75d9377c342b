"""The analytical contact score on hand-made grids with known answers (paper 3.1.3, steps IV-VII)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import assess, gripper as gripper_mod
from workbench.grid import from_heights
from workbench_acs import contact
from workbench_acs.method import Acs

N = 161  # cells of 1 mm: 160 mm square, the disc of 150 mm fits inside
ORIGIN = (-80.0, -80.0)


def grid_of(h, d=1.0, origin=ORIGIN):
    return from_heights(np.asarray(h, float), d, origin_mm=origin)


def s_a(h, z_grasp=5.0, z_comb=2.0, diameter=150.0, **kw):
    prep = contact.prepare(grid_of(h), np.array([diameter]), 150.0)
    return float(contact.s_a_extended_table(prep, [z_grasp], [z_comb], **kw)[0, 0, 0])


def xy():
    c = np.arange(N) + ORIGIN[0]
    return np.meshgrid(c, c)


def test_flat_grid_is_all_contact():
    assert s_a(np.zeros((N, N))) == 1.0
    assert s_a(np.full((N, N), 37.5), diameter=50.0) == 1.0


def test_total_counts_every_lattice_cell_in_the_disc():
    prep = contact.prepare(grid_of(np.zeros((N, N))), contact.diameters_mm(50, 150, 0.1))
    x, y = xy()
    r = np.hypot(x, y)
    for k in (0, 500, 1000):
        d = prep.diameters_mm[k]
        assert prep.total_by_diameter[k] == int((r <= d / 2 + 1e-9).sum())
    # a part smaller than the disc: cells beyond it still count in n_total (they are permeable, never contact)
    small = grid_of(np.zeros((61, 61)), origin=(-30.0, -30.0))
    prep = contact.prepare(small, np.array([150.0]))
    assert prep.total_by_diameter[0] == int((r <= 75 + 1e-9).sum())
    expected = 61 * 61 / prep.total_by_diameter[0]
    s = contact.s_a_extended_table(prep, [5.0], [2.0])[0, 0, 0]
    assert s == pytest.approx(expected)


def test_roughness_is_the_sum_of_eight_differences_scaled_at_borders():
    h = np.zeros((5, 5))
    h[2, 2] = 1.0
    r = contact.roughness_mm(h)
    assert r[2, 2] == pytest.approx(8.0)  # 8 neighbours, each 1 mm lower
    assert r[1, 1] == pytest.approx(1.0)  # one neighbour differs by 1 mm
    # a corner cell has 3 neighbours: the sum is scaled by 8/3
    h = np.zeros((3, 3))
    h[0, 1] = 3.0
    assert contact.roughness_mm(h)[0, 0] == pytest.approx(3.0 * 8 / 3)
    # a permeable cell has no height: infinite roughness; its neighbours skip it
    h = np.zeros((3, 3))
    h[1, 1] = np.nan
    r = contact.roughness_mm(h)
    assert math.isinf(r[1, 1]) and r[0, 0] == 0.0


def test_a_step_higher_than_z_grasp_splits_contact():
    x, _ = xy()
    h = np.where(x >= 0, 20.0, 0.0)  # the right half is 20 mm higher
    s = s_a(h, z_grasp=5.0, z_comb=2.0)
    # contact: the higher half without its edge column (each side of the step is too rough)
    r = np.hypot(*xy())
    inside = r <= 75 + 1e-9
    expected = (inside & (x >= 1)).sum() / inside.sum()
    assert s == pytest.approx(expected)
    assert 0.45 < s < 0.5
    # a step lower than Z_grasp does not split: everything is one graspable segment
    assert s_a(np.where(x >= 0, 0.5, 0.0), z_grasp=5.0, z_comb=0.0) == 1.0


def test_two_plateaus_within_z_comb_combine_further_apart_they_do_not():
    x, _ = xy()
    h = np.where(x >= 0, 3.0, 0.0)
    h[:, 78:83] = -30.0  # a 5 mm deep groove: its walls separate the two plateaus
    inside = np.hypot(*xy()) <= 75 + 1e-9
    groove_zone = np.abs(x) <= 3  # the groove (|x| <= 2, its floor far below) and the rough cells at its rims
    higher = (inside & (x > 3)).sum() / inside.sum()
    both = (inside & ~groove_zone).sum() / inside.sum()
    assert s_a(h, z_grasp=5.0, z_comb=5.0) == pytest.approx(both)  # 3 mm apart, within 5 mm: combined
    assert s_a(h, z_grasp=5.0, z_comb=2.0) == pytest.approx(higher)  # 3 mm apart, beyond 2 mm: only the top


def test_chain_and_top_combination_differ_on_a_staircase():
    x, _ = xy()
    h = np.zeros((N, N))
    h[x < -25] = 0.0
    h[(x > -20) & (x < 20)] = 2.0
    h[x > 25] = 4.0
    h[(np.abs(x + 22.5) <= 2.5) | (np.abs(x - 22.5) <= 2.5)] = -40.0  # grooves between the steps
    top = s_a(h, z_grasp=5.0, z_comb=2.5, combine="top")  # only the 4 mm and 2 mm plateaus
    chain = s_a(h, z_grasp=5.0, z_comb=2.5, combine="chain")  # 4 -> 2 -> 0, each gap 2 mm
    alone = s_a(h, z_grasp=5.0, z_comb=1.0)
    assert alone < top < chain


def test_a_hole_is_never_contact():
    x, y = xy()
    h = np.zeros((N, N))
    hole = np.hypot(x, y) <= 10
    h[hole] = np.nan
    inside = np.hypot(x, y) <= 75 + 1e-9
    s = s_a(h, z_grasp=5.0)
    assert s == pytest.approx((inside & ~hole).sum() / inside.sum())  # the rim of the hole is still graspable
    assert s < 1.0
    everything_open = np.full((N, N), np.nan)
    assert s_a(everything_open) == 0.0


def test_4_and_8_connectivity():
    # two plateaus touching only at a corner: 8-connected they are one segment, 4-connected two
    h = np.full((N, N), np.nan)  # around them: air
    h[40:80, 40:80] = 0.0
    h[80:120, 80:120] = 0.0
    prep = contact.prepare(grid_of(h), np.array([150.0]), 150.0)
    _, max8 = contact.segments(prep, z_grasp_mm=5.0, connectivity=8)
    _, max4 = contact.segments(prep, z_grasp_mm=5.0, connectivity=4)
    assert (len(max8), len(max4)) == (1, 2)


def test_sweep_equals_one_diameter_at_a_time():
    rng = np.random.default_rng(1)
    x, y = xy()
    h = 10 * np.sin(x / 9.0) * np.cos(y / 13.0) + rng.normal(0, 0.3, x.shape)
    h[rng.random(h.shape) < 0.01] = np.nan
    ds = contact.diameters_mm(50, 150, 0.1)
    prep = contact.prepare(grid_of(h), ds)
    table = contact.s_a_extended_table(prep, [3.0, 6.0], [0.0, 4.0])
    for k in (0, 333, 1000):
        for i, zg in enumerate((3.0, 6.0)):
            for j, zc in enumerate((0.0, 4.0)):
                one = contact.contact_mask(grid_of(h), zg, zc, ds[k], region_diameter_mm=150.0)
                assert table[i, j, k] == pytest.approx(one["s_a_extended"])


def test_predict_uses_the_calibrated_state():
    g = gripper_mod.get("default")
    state = {"fit": "linear", "d_grid_mm": 1.0, "z_stat": 0.2, "z_grasp_mm": 5.0, "z_comb_mm": 2.0,
             "diameter_mm": 150.0, "coefficients": [0.5, -0.1], "region_diameter_mm": 150.0}
    m = Acs()
    assert m.grid_params(g, state).d_grid_mm == 1.0
    p = m.predict(grid_of(np.zeros((N, N))), g, state)
    assert p.details["s_a_extended"] == 1.0
    assert p.c_combined == pytest.approx(0.4)
    assert p.force_n == pytest.approx(g.force_n(0.4))
    assert p.graspable is True
    # a disc with 30 % permeable cells: S = 0.7 -> C = 0.25
    x, y = xy()
    h = np.zeros((N, N))
    p = m.predict(grid_of(np.where(np.hypot(x, y) <= 75 * math.sqrt(0.3), np.nan, h)), g, state)
    assert p.details["s_a_extended"] == pytest.approx(0.7, abs=0.01)
    with pytest.raises(Exception):
        m.predict(grid_of(h), g, None)


def test_registered_as_a_method():
    (m,) = assess.instantiate(["acs"])
    assert isinstance(m, Acs) and m.stores_state and m.needs_training


def test_segmenting_the_whole_part_lets_a_higher_rim_outside_the_disc_take_the_contact():
    # a 200 mm part: a flat floor with a 30 mm high rim beyond r = 80 mm, outside the 150 mm disc
    n = 201
    c = np.arange(n) - 100.0
    x, y = np.meshgrid(c, c)
    h = np.where(np.hypot(x, y) > 80, 30.0, 0.0)
    g = from_heights(h, 1.0, origin_mm=(-100.0, -100.0))
    disc = contact.prepare(g, np.array([150.0]), 150.0, "disc")
    part = contact.prepare(g, np.array([150.0]), 150.0, "part")
    assert contact.s_a_extended_table(disc, [5.0], [2.0])[0, 0, 0] == 1.0  # the floor is all the disc sees
    assert contact.s_a_extended_table(part, [5.0], [2.0])[0, 0, 0] == 0.0  # the rim is higher: no contact inside
    assert contact.s_a_extended_table(part, [5.0], [40.0])[0, 0, 0] == 1.0  # within Z_comb: combined again


def test_a_script_fitting_in_parallel_needs_no_main_guard(tmp_path, fresh_home):
    """The table's missing slices go to the core executor's workers; a plain script (no `if __name__ ==
    "__main__"`) works, as it did when acs forked its own pool, and the slices match a serial fit's."""
    import os
    import subprocess
    import sys
    import textwrap

    tests = os.path.dirname(os.path.abspath(__file__))
    script = tmp_path / "fit.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {tests!r})
        import numpy as np
        from test_calibrate import synthetic_training
        from workbench_acs import table
        space = table.SearchSpace((1.0,), (0.2,), (3.0, 5.0), (0.0, 2.0))
        train = synthetic_training(6)
        parallel = table.training_table(train, space, workers=2)
        table.clear_memo()
        for path in __import__("pathlib").Path({str(fresh_home)!r}, "cache", "acs").rglob("*.npz"):
            path.unlink()
        serial = table.training_table(train, space, workers=1)
        print(parallel.shape, bool(np.array_equal(parallel, serial)))
    """))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "WORKBENCH_HOME": str(fresh_home)})
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[-1] == "True"
