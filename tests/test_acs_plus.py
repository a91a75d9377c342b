"""acs extensions (paper 4.3-4.5) and the fast placement of acs, on hand-made grids with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from workbench import gripper as gripper_mod
from workbench.grid import from_heights
from workbench.methods import Method, TrainingSet
from workbench_acs import contact
from workbench_acs.method import Acs
from workbench_acs_plus import features
from workbench_acs_plus.method import AcsGraded, AcsPlus, AcsPockets, AcsWeighted


def plate(fn, d=1.0, half_mm=100.0):
    """A grid over [-half, half]^2 with heights fn(X, Y) (NaN: permeable)."""
    x = np.arange(-half_mm, half_mm + d / 2, d)
    X, Y = np.meshgrid(x, x)
    return from_heights(fn(X, Y), d, (x[0], x[0])), X, Y


def state(**kw):
    s = {"d_grid_mm": 1.0, "z_stat": 0.5, "z_grasp_mm": 5.0, "width_mm": 0.0, "z_comb_mm": 2.0,
         "diameter_mm": 150.0, "region_diameter_mm": 150.0, "porous_diameter_mm": 95.0}
    s.update(kw)
    return s


def disc_cells(X, Y, r_mm):
    return np.hypot(X, Y) <= r_mm + 1e-9


# ------------------------------------------------------------------------------------------------- pockets (4.3)
def test_a_bowl_whose_rim_seals_is_a_pocket_and_an_open_trough_is_not():
    pit = lambda X, Y: np.where(np.hypot(X, Y) < 30, -10.0, 10.0)  # 20 mm deep pit, 60 mm across, flat rim
    trough = lambda X, Y: np.where(np.abs(X) < 20, -10.0, 10.0)  # 40 mm wide, runs out of the disc at both ends
    m = AcsPockets()
    g, X, Y = plate(pit)
    f = m.feature_vector(g, state())
    n_total = disc_cells(X, Y, 75).sum()
    # the pit's cells, plus the rim cells beside the step (too rough to grasp), are enclosed by the contact ring
    assert disc_cells(X, Y, 30).sum() / n_total <= f["pocket"] <= disc_cells(X, Y, 32).sum() / n_total
    assert f["s"] + f["pocket"] == pytest.approx(1.0)  # everything in the disc is contact or pocket
    # the pocket lies wholly under the porous area (95 mm)
    assert f["pocket_rim"] == 0.0
    assert f["pocket_porous"] == pytest.approx(f["pocket"] * n_total / disc_cells(X, Y, 47.5).sum())
    g, X, Y = plate(trough)
    f = m.feature_vector(g, state())
    assert f["pocket"] == 0.0 and 0.5 < f["s"] < 0.8


def test_a_hole_through_the_part_leaks_and_is_no_pocket():
    holed = lambda X, Y: np.where(np.hypot(X, Y) < 20, np.nan, 10.0)  # permeable: air passes
    g, X, Y = plate(holed)
    assert AcsPockets().feature_vector(g, state())["pocket"] == 0.0
    sealed_pit_with_vent = lambda X, Y: np.where(np.hypot(X, Y) < 5, np.nan, np.where(np.hypot(X, Y) < 20, 0.0, 10.0))
    g, _, _ = plate(sealed_pit_with_vent)
    assert AcsPockets().feature_vector(g, state())["pocket"] == 0.0


def test_pockets_are_holes_of_the_contact_mask_four_connected():
    c = np.zeros((7, 7), bool)
    c[1:6, 1] = c[1:6, 5] = c[1, 1:6] = c[5, 1:6] = True  # a closed ring
    disc = np.ones_like(c)
    perm = np.zeros_like(c)
    assert features.pockets(c, perm, disc).sum() == 9
    c[1, 3] = False  # a gap in the ring: the air gets out
    assert features.pockets(c, perm, disc).sum() == 0
    c[1, 3] = True
    c[5, 5] = False  # a missing corner: its diagonal neighbours still seal (8-connected membrane)
    assert features.pockets(c, perm, disc).sum() == 9


# ------------------------------------------------------------------------------------------------- zones (4.4)
def test_rim_and_porous_weighting_counts_cells_in_their_zones():
    m = AcsWeighted()
    centre_high = lambda X, Y: np.where(np.hypot(X, Y) <= 40, 30.0, 0.0)  # a plateau inside the porous area
    g, X, Y = plate(centre_high)
    f = m.feature_vector(g, state())
    contact_cells = ndimage.binary_erosion(disc_cells(X, Y, 40), np.ones((3, 3)))  # the step's cells are rough
    assert f["s_porous"] == pytest.approx(contact_cells.sum() / disc_cells(X, Y, 47.5).sum())
    assert f["s_rim"] == 0.0
    ring_high = lambda X, Y: np.where(np.hypot(X, Y) >= 55, 30.0, 0.0)  # only the rim is high
    g, X, Y = plate(ring_high)
    f = m.feature_vector(g, state())
    ring = ndimage.binary_erosion(np.hypot(X, Y) >= 55, np.ones((3, 3)), border_value=1)
    rim = disc_cells(X, Y, 75) & ~disc_cells(X, Y, 47.5)
    assert f["s_porous"] == 0.0
    assert f["s_rim"] == pytest.approx((ring & rim).sum() / rim.sum())


# ------------------------------------------------------------------------------------------------- graded (4.5)
def test_graded_graspability_is_monotone_and_tends_to_the_binary_rule():
    r = np.linspace(0, 20, 401)
    for w in (0.5, 1.0, 4.0):
        g = features.graded_graspability(r, 5.0, w)
        assert np.all(np.diff(g) <= 0) and np.any(np.diff(g) < 0)
        lo, hi = features.graded_graspability(np.array([5.0 - 3 * w, 5.0 + 3 * w]), 5.0, w)
        assert lo > 0.99 and hi < 0.01
        assert features.graded_graspability(np.array([5.0]), 5.0, w)[0] == pytest.approx(0.5)
    binary = (r <= 5.0).astype(float)
    off = np.abs(r - 5.0) > 1e-9
    assert np.array_equal(features.graded_graspability(r, 5.0, 0.0), binary)
    assert np.allclose(features.graded_graspability(r, 5.0, 1e-6)[off], binary[off])
    assert features.graded_graspability(np.array([np.inf]), 5.0, 1.0)[0] == 0.0  # permeable: never
    # on a rough grid the graded count tends to acs's contact count
    rng = np.random.default_rng(3)
    g = from_heights(np.cumsum(rng.normal(0, 0.6, (160, 160)), axis=1), 1.0, (-80, -80))
    prep = contact.prepare(g, np.array([150.0]), 150.0)
    binary_counts = features.counts_table(prep, 5.0, 0.0, [2.0], 95.0)
    tiny = features.counts_table(prep, 5.0, 1e-7, [2.0], 95.0)
    s_acs = contact.s_a_extended_table(prep, [5.0], [2.0])[0, 0, 0]
    assert binary_counts["contact"][0, 0] / binary_counts["total"][0] == pytest.approx(s_acs)
    assert tiny["graded"][0, 0] == pytest.approx(binary_counts["contact"][0, 0], abs=2)
    wide = features.counts_table(prep, 5.0, 2.0, [2.0], 95.0)
    assert wide["graded"][0, 0] != binary_counts["contact"][0, 0]


# ------------------------------------------------------------------------------------------------- fit
class _Obj:
    def __init__(self, name, grid, c):
        self.name, self.category, self.c_combined, self.grid_ = name, "pit", c, grid
        self.geometry_hash = f"test-acs-plus-{name}-{c:.4f}"

    def grid(self, params):
        return self.grid_


def _pit_set(radii, c_of):
    objs = []
    for r in radii:
        g, X, Y = plate(lambda X, Y, r=r: np.where(np.hypot(X, Y) < r, -10.0, 10.0), d=2.0)
        objs.append(_Obj(f"pit{r}", g, c_of(r)))
    return TrainingSet(objs, "pits")


def test_fit_learns_a_pocket_effect_and_predicts_a_held_out_part():
    # C rises with the sealed pit's area (the orb effect): 0.1 + 0.4 x (pit area / disc area)
    c_of = lambda r: 0.1 + 0.4 * (r / 75.0) ** 2
    space = {"d_grid_mm": [2.0], "z_stat": [0.5], "z_grasp_mm": [5.0], "z_comb_mm": [2.0], "ridge": [0.0],
             "diameter_min_mm": 150.0}
    train = _pit_set([10, 20, 30, 40, 50, 60], c_of)
    g = gripper_mod.get("default")
    m = AcsPockets(**space, features=["pocket"], workers=1)
    st = m.fit(train, g)
    assert st["coefficients"][1] == pytest.approx(0.4, rel=0.15) and st["press_rmse_n"] < 15
    held, X, Y = plate(lambda X, Y: np.where(np.hypot(X, Y) < 45, -10.0, 10.0), d=2.0)
    assert m.predict(held, g, st).c_combined == pytest.approx(c_of(45), abs=0.02)
    import tomli_w

    tomli_w.dumps({k: v for k, v in st.items() if k != "report"})  # the stored state is TOML-able


def test_every_acs_plus_method_fits_and_predicts():
    g = gripper_mod.get("default")
    train = _pit_set([10, 25, 40, 55, 65], lambda r: 0.3 - 0.2 * (r / 75.0))
    for cls in (AcsPockets, AcsWeighted, AcsGraded, AcsPlus):
        m = cls(**{**cls.fast_params(), "d_grid_mm": [2.0]}, workers=1)
        st = m.fit(train, g)
        p = m.predict(train[0].grid(None), g, st)
        assert p.error is None and 0.0 <= p.c_combined <= 1.0 and set(st["features"]) == set(cls.FEATURES)


# ------------------------------------------------------------------------------------------------- placement
ACS_STATES = [
    {"fit": "linear", "d_grid_mm": 1.0, "z_stat": 0.2, "z_grasp_mm": 3.0, "z_comb_mm": 2.0, "diameter_mm": 131.7,
     "region_diameter_mm": 150.0, "connectivity": 8, "combine": "top", "coefficients": [0.9, 0.01]},
    {"fit": "linear", "d_grid_mm": 1.0, "z_stat": 0.2, "z_grasp_mm": 5.0, "z_comb_mm": 8.0, "diameter_mm": 150.0,
     "region_diameter_mm": 120.0, "connectivity": 4, "combine": "chain", "segment_region": "part",
     "coefficients": [0.9, 0.01]},
]


@pytest.mark.parametrize("st", ACS_STATES)
def test_acs_placement_override_equals_the_default(st):
    rng = np.random.default_rng(1)
    n = 260
    h = np.cumsum(rng.normal(0, 1.0, (n, n)), axis=1) * 0.3 + 5 * np.sin(np.arange(n) / 7)[:, None]
    h[rng.random((n, n)) < 0.02] = np.nan
    grid = from_heights(h, 1.0, (-130.3, -110.0))
    g = gripper_mod.get("default")
    # lattice and off-lattice centres, inside, at the border and beyond the grid's padding
    centres = np.vstack([rng.uniform(-140, 140, (30, 2)), np.round(rng.uniform(-140, 140, (10, 2))),
                         [[-130.3, -110.0], [400.0, 0.0]]])
    m = Acs()
    fast = m.predict_positions(grid, g, st, centres)
    slow = Method.predict_positions(m, grid, g, st, centres)
    for (x, y), a, b in zip(centres, fast, slow):
        assert a.error is None and a.c_combined == b.c_combined and a.details == b.details
        assert a.c_combined == m.predict(grid.cut(g.diameter_mm, (x, y)), g, st).c_combined


def test_acs_plus_placement_override_equals_the_default():
    rng = np.random.default_rng(2)
    h = np.cumsum(rng.normal(0, 0.8, (120, 120)), axis=0) * 0.5
    h[40:60, 40:60] -= 15  # a pit: pockets at some positions
    grid = from_heights(h, 2.0, (-120.0, -120.0))
    g = gripper_mod.get("default")
    st = state(d_grid_mm=2.0, width_mm=1.0, diameter_mm=140.0, features=["s_porous", "s_rim", "pocket"],
               coefficients=[0.05, 0.2, 0.3, 0.4])
    st["members"] = [{"z_grasp_mm": 5.0, "width_mm": 1.0, "z_comb_mm": 2.0, "diameter_mm": 140.0,
                      "coefficients": [0.05, 0.2, 0.3, 0.4]},
                     {"z_grasp_mm": 3.0, "width_mm": 0.0, "z_comb_mm": 5.0, "diameter_mm": 110.0,
                      "coefficients": [0.1, 0.1, 0.2, 0.6]}]
    centres = np.vstack([np.round(rng.uniform(-120, 120, (12, 2))), [[-20.0, -20.0], [900.0, 0.0]]])
    m = AcsPlus()
    fast = m.predict_positions(grid, g, st, centres)
    slow = Method.predict_positions(m, grid, g, st, centres)
    assert any(p.details["pocket"] > 0 for p in fast)
    assert all(p.details["n_members"] == 2 and p.c_combined == pytest.approx(np.mean(p.details["c_members"]))
               for p in fast)
    for a, b in zip(fast, slow):
        assert a.error is None and a.c_combined == b.c_combined and a.details == b.details
