"""The `cushion` method on hand-made grids with known answers: reach (rolling ball, depth, slip-off), seal (closed
bowl vs open trough), the regression recovering known weights, and the cache."""

from __future__ import annotations

import numpy as np
import pytest

from workbench import cache
from workbench import gripper as gripper_mod
from workbench.grid import from_heights
from workbench.methods import TrainingObject, TrainingSet
from workbench_cushion import reach, table
from workbench_cushion.method import Cushion

D_MM = 2.0
N = 101  # 200 mm square at 2 mm: covers the 150 mm disc


def _xy():
    c = (np.arange(N) - (N - 1) / 2) * D_MM
    return np.meshgrid(c, c)  # x, y in mm, centred on the disc


def _grid(h):
    return from_heights(h, d_grid_mm=D_MM, origin_mm=(-(N - 1) / 2 * D_MM, -(N - 1) / 2 * D_MM))


def _features(h, rho=6.0, depth=30.0, tol=0.5, slope=90.0):
    disc = reach.prepare(_grid(h), 150.0, 95.0, 2 * rho)
    contact = reach.contact_mask(disc, reach.envelope_mm(disc.surface_mm, rho, D_MM), depth, tol, slope)
    return disc, contact, reach.features(disc, contact)


def test_flat_plate_is_all_reachable_and_sealed():
    disc, contact, f = _features(np.full((N, N), 10.0))
    assert (contact == disc.disc).all()
    assert f["seal"] == 1.0 and f["leak_porous"] == 0.0 and f["contact_rim"] == 1.0 and f["contact_porous"] == 1.0
    assert f["pocket"] == 0.0


def test_envelope_is_the_surface_where_a_ball_fits_and_above_it_elsewhere():
    x, y = _xy()
    cap = 100.0 - (x ** 2 + y ** 2) / 400.0  # convex: every ball touches everywhere
    env = reach.envelope_mm(cap, 12.0, D_MM)
    assert np.allclose(env, cap, atol=1e-9)
    rng = np.random.default_rng(0)
    rough = rng.normal(0, 3, (40, 40))
    assert (reach.envelope_mm(rough, 6.0, D_MM) >= rough - 1e-9).all()


def test_a_slot_narrower_than_the_ball_is_not_reached():
    x, _ = _xy()
    h = np.where(np.abs(x) <= 4.0, 0.0, 20.0)  # 5 cells = 10 mm wide, 20 mm deep, across the whole part
    disc, contact_big, f_big = _features(h, rho=12.0)  # 2 rho = 24 mm > 10 mm
    slot = (np.abs(disc.x_mm) <= 4.0) & disc.disc
    assert not contact_big[slot].any() and contact_big[disc.disc & ~slot].all()
    assert f_big["leak_porous"] > 0  # the slot is an open channel through the porous area
    small, contact_small, _ = _features(h, rho=3.0, tol=0.5)  # 2 rho = 6 mm < 10 mm: the floor's middle is reached
    assert contact_small[(small.x_mm == 0.0) & small.disc].all()


def test_deeper_than_the_indentation_depth_is_not_reached():
    x, _ = _xy()
    h = np.where(x < 0, 50.0, 10.0)  # a 40 mm step down across the disc
    disc, contact, f = _features(h, depth=30.0)
    assert not contact[disc.x_mm >= 0].any() and contact[(disc.x_mm < 0) & disc.disc].all()
    _, contact2, _ = _features(h, depth=45.0)
    assert contact2[(disc.x_mm >= 6.0) & disc.disc].all()  # beyond the ball's radius from the wall


def test_steeper_than_the_slip_off_angle_is_not_contact():
    x, _ = _xy()
    ridge = 100.0 - np.abs(x) * np.tan(np.radians(60.0))  # a convex edge with 60 deg flanks
    disc, c_limit, _ = _features(ridge, depth=200.0, slope=50.0)
    _, c_free, _ = _features(ridge, depth=200.0, slope=90.0)
    flank = (np.abs(disc.x_mm) >= 2.0) & disc.disc
    assert not c_limit[flank].any() and c_free[flank].all()
    assert c_limit[(disc.x_mm == 0.0) & disc.disc].all()  # the crest itself is level


def _bowl_or_trough(closed: bool):
    x, y = _xy()
    r2 = x ** 2 + y ** 2 if closed else x ** 2  # the same circular profile, round or extruded along y
    radius, depth = 40.0, 20.0
    floor = np.sqrt(np.maximum(radius ** 2 - r2, 0.0)) - (radius - depth)  # how far the surface dips
    return 30.0 - np.maximum(floor, 0.0)


def test_closed_bowl_seals_but_the_same_open_trough_leaks():
    disc, contact, bowl = _features(_bowl_or_trough(True), rho=6.0, depth=10.0)
    assert bowl["pocket"] > 0.05 and bowl["leak_porous"] == 0.0 and bowl["seal"] == 1.0
    assert bowl["contact_porous"] < 1.0  # the bowl's floor is deeper than the cushion sinks: not contact
    _, _, trough = _features(_bowl_or_trough(False), rho=6.0, depth=10.0)
    assert trough["pocket"] == 0.0 and trough["leak_porous"] > 0.2 and trough["seal"] < 0.9


def test_permeable_cells_are_never_contact_and_a_hole_breaks_the_seal():
    h = np.full((N, N), 10.0)
    h[45:56, 45:56] = np.nan  # a through-hole under the porous area
    disc, contact, f = _features(h)
    assert not (contact & disc.permeable).any()
    assert f["leak_porous"] > 0 and f["pocket"] == 0.0 and f["seal"] < 1.0


def test_feature_table_matches_the_one_candidate_path():
    h = _bowl_or_trough(True)
    t = reach.feature_table(_grid(h), [3.0, 12.0], [10.0, 30.0], [0.5], [50.0, 90.0], 150.0, 95.0)
    assert t.shape == (2, 2, 1, 2, len(reach.FEATURES))
    _, _, f = _features(h, rho=12.0, depth=10.0, tol=0.5, slope=50.0)
    assert list(t[1, 0, 0, 0]) == pytest.approx([f[k] for k in reach.FEATURES])


# ------------------------------------------------------------------------------------------------ the method
def _training(n, seed=0):
    g = from_heights(np.full((5, 5), 1.0))
    return TrainingSet([TrainingObject(f"o{i}", "synthetic", 0.0, f"hash{seed}-{i}", lambda g=g: g)
                        for i in range(n)], "synthetic")


def test_fit_recovers_known_weights(monkeypatch):
    rng = np.random.default_rng(1)
    n = 20
    space_shape = (2, 1, 1, 2)
    true_cand = (1, 0, 0, 1)
    blocks = rng.uniform(0, 1, (n,) + space_shape + (len(reach.FEATURES),))
    x = blocks[(slice(None),) + true_cand]
    idx = [reach.FEATURES.index(f) for f in ("seal", "leak_porous", "contact_rim")]
    c = 0.05 + 0.3 * x[:, idx[0]] - 0.1 * x[:, idx[1]] + 0.04 * x[:, idx[2]]
    train = _training(n)
    for o, ci in zip(train, c):
        o.c_combined = float(ci)
    by_hash = {o.geometry_hash: blocks[i] for i, o in enumerate(train)}
    monkeypatch.setattr(table, "object_table", lambda obj, space: by_hash[obj.geometry_hash])
    m = Cushion(rho_mm=[6.0, 12.0], depth_mm=[30.0], tol_mm=[1.0], slope_max_deg=[50.0, 90.0], ridge=[0.0],
                average_top=1, clip_to_training=False)
    state = m.fit(train, gripper_mod.get("default"))
    assert state["coefficients"] == pytest.approx([0.05, 0.3, -0.1, 0.04], abs=1e-6)
    assert (state["rho_mm"], state["slope_max_deg"]) == (12.0, 90.0)
    assert state["press_rmse_n"] == pytest.approx(0.0, abs=1e-3)


def test_fit_and_predict_on_grids_and_the_cache(fresh_home):
    x, y = _xy()
    shapes = [np.full((N, N), 10.0), _bowl_or_trough(True), _bowl_or_trough(False),
              np.where(np.abs(x) <= 30, 10.0, np.nan), 100.0 - np.abs(x), 60 - (x ** 2 + y ** 2) / 300.0]
    grids = [_grid(h) for h in shapes]
    train = TrainingSet([TrainingObject(f"s{i}", "synthetic", c, f"cushion-test-{i}", lambda: None)
                         for i, c in enumerate([0.40, 0.30, 0.05, 0.08, 0.10, 0.20])], "synthetic")
    for o, g in zip(train, grids):
        o.grid = lambda params, g=g: g  # hand-made grids, whatever params are asked for
    g = gripper_mod.get("default")
    m = Cushion(**Cushion.fast_params())
    state = m.fit(train, g)
    assert len(state["members"]) == min(10, 8) and state["c_range"] == [0.05, 0.40]
    p = m.predict(grids[0], g, state)
    assert 0.05 <= p.c_combined <= 0.40 and p.details["seal"] == 1.0
    cache.clear_memory(table.CACHE)  # from the disk cache now
    assert m.fit(train, g)["coefficients"] == state["coefficients"]
    empty = m.predict(from_heights(np.full((20, 20), np.nan), d_grid_mm=2.0), g, state)
    assert empty.c_combined == 0.0 and empty.graspable is False


def test_a_part_read_again_gets_its_envelopes_from_the_cache_and_the_same_answer(fresh_home, monkeypatch):
    """A new app or command reads the part again (a new grid object): its ball closings come from the workspace's
    cache, the answer to the bit the same; a grid that is not a whole part's (a cut) is closed anew."""
    import trimesh

    from workbench import assess
    from workbench.geometry import Geometry
    from workbench.grid import GridParams

    box = trimesh.creation.box((140.0, 120.0, 20.0))
    geom = Geometry(np.asarray(box.vertices, float), np.asarray(box.faces), source="box")
    g = gripper_mod.get("default")
    m = Cushion()
    state = assess.state_for(m, g)
    closings = []
    real = reach.envelope_mm
    monkeypatch.setattr(reach, "envelope_mm", lambda *a: closings.append(1) or real(*a))
    params = m.grid_params(g, state)
    first = m.predict(cache.grid_for(geom, params), g, state)
    n = len(closings)
    assert n >= 1
    cache.clear_memory("cushion-envelope")
    again = m.predict(cache.grid_for(geom, params), g, state)  # another grid object, read from the disk cache
    assert len(closings) == n and again.c_combined == first.c_combined
    cut = cache.grid_for(geom, params).cut(150.0, np.zeros(2))
    m.predict(cut, g, state)
    assert len(closings) > n


def test_the_seal_gap_option_keeps_a_shallow_channel_open():
    x, _ = _xy()
    h = np.where(np.abs(x) <= 2.0, 8.5, 10.0)  # 6 mm wide, 1.5 mm deep groove across the part
    disc = reach.prepare(_grid(h), 150.0, 95.0, 24.0)
    env = reach.envelope_mm(disc.surface_mm, 12.0, D_MM)  # the ball sags ~0.4 mm into it: a ~1.1 mm gap
    loose = reach.candidate_features(disc, env, 30.0, 2.0, 90.0)  # default "tol": the 2 mm contact seals it
    strict = reach.candidate_features(disc, env, 30.0, 2.0, 90.0, seal_gap_mm=0.5)
    assert loose["leak_porous"] == 0.0 and loose["seal"] == 1.0
    assert strict["leak_porous"] > 0.0 and strict["contact_rim"] == loose["contact_rim"] == 1.0
