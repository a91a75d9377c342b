"""Issue 15's speed-ups give the same answers: acs's search over distinct table columns against fitting every
entry, and cpd's faster down-sampling against the (i, j)-row grouping it replaced.

(On the paper set's table the search's figures are the same to the bit, measured; on arrays this small numpy's
vector loops may start at another alignment and round the last place apart, so here: the same ranking, and the
figures within float rounding.)"""

import numpy as np

from workbench_acs import fits
from workbench_cpd.clouds import voxel_downsample


def _table_with_repeats(rng, n=12, combos=8, diams=64):
    base = rng.random((n, 20)).astype(np.float32)
    return base[:, rng.integers(0, 20, combos * diams)].reshape(n, combos, diams)  # every column repeats


def test_search_over_distinct_columns_is_the_search_over_every_entry():
    rng = np.random.default_rng(3)
    table = _table_with_repeats(rng)
    C = rng.random(table.shape[0])
    grouping = fits.distinct_columns(table.reshape(table.shape[0], -1))
    assert grouping is not None and len(grouping[0]) <= 20
    found = fits.search(table, C, 100.0)
    for f in fits.FITS:
        every, _ = fits.rmse_c(table.astype(np.float64), C, f)
        np.testing.assert_allclose(found[f]["rmse_n"], every * 100.0, rtol=1e-13, atol=0)
        assert np.array_equal(found[f]["rmse_n"] == found[f]["rmse_n"].min(), every == every.min())
        flat = int(np.argmin(every))  # ties: the first entry, as before
        assert (found[f]["combo"], found[f]["diameter_index"]) == np.unravel_index(flat, every.shape)
    # a subset of the objects may use the grouping of the whole set
    sub = table[2:]
    assert all(np.array_equal(a["rmse_n"], b["rmse_n"]) for a, b in
               zip(fits.search(sub, C[2:], 100.0, distinct=grouping).values(),
                   fits.search(sub, C[2:], 100.0).values()))


def test_distinct_columns_refuses_a_table_without_repeats():
    rng = np.random.default_rng(4)
    assert fits.distinct_columns(rng.random((5, 300)).astype(np.float32)) is None


def test_voxel_downsample_groups_columns_in_row_order():
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(-60, 40, 3000), rng.uniform(-10, 75, 3000), rng.random(3000)])
    ij = np.floor(pts[:, :2] / 5.0 + 0.5).astype(np.int64)
    _, inv, counts = np.unique(ij, axis=0, return_inverse=True, return_counts=True)
    want = np.column_stack([np.bincount(inv.ravel(), weights=pts[:, c]) / counts for c in range(3)])
    assert np.array_equal(voxel_downsample(pts, 5.0), want)


# ------------------------------------------------------------------ the comparison run again (issue 15, item 1)
def _scale_model_data(rng, n):
    x = rng.normal(size=(n, 4)) * rng.uniform(0.01, 100, size=4)
    x[:, 2] = 0.3  # a constant feature (std 0: scaled by 1)
    x[1] = x[0]  # a tie in the distances
    return x, rng.normal(size=n) * 0.05


def test_scale_model_scores_every_object_at_once_as_one_call_each():
    from workbench import intervals

    rng = np.random.default_rng(5)
    for n in (2, 6, 17, 31):
        x, r = _scale_model_data(rng, n)
        for k in intervals.SCALE_K:
            for nov in intervals.SCALE_NOVELTY:
                m = intervals.ScaleModel(x, r, k, nov)
                one_each = np.array([m.sigma(xi, exclude=i)[0] for i, xi in enumerate(m.x)])
                assert np.array_equal(m.sigma_each(exclude_self=True), one_each)
                assert np.array_equal(m.sigma_each(), np.array([m.sigma(xi)[0] for xi in m.x]))
                assert np.array_equal(m.jackknife_scores(), np.array([m.abs_r[i] / one_each[i] for i in range(n)]))
    x, r = _scale_model_data(rng, 8)
    x[3, 0] = np.inf  # rows that would keep different k: one call each, as before
    with np.errstate(invalid="ignore"):
        m = intervals.ScaleModel(x, r)
        assert np.array_equal(m.sigma_each(exclude_self=True),
                              np.array([m.sigma(xi, exclude=i)[0] for i, xi in enumerate(m.x)]), equal_nan=True)


def _ridge_press_before(X, C, lam):  # acs-plus's ridge search as it was, one lambda per call
    B, n, k = X.shape
    m = X.mean(axis=1, keepdims=True)
    Xc = X - m
    cm = C.mean()
    Cc = C - cm
    A = np.einsum("bni,bnj->bij", Xc, Xc) + (lam * n + 1e-9) * np.eye(k)
    rhs = np.einsum("bni,n->bi", Xc, Cc)
    beta = np.linalg.solve(A, rhs[..., None])[..., 0]
    Ainv_x = np.linalg.solve(A, np.transpose(Xc, (0, 2, 1)))
    h = 1.0 / n + np.einsum("bni,bin->bn", Xc, Ainv_x)
    fitted = cm + np.einsum("bni,bi->bn", Xc, beta)
    press = (C[None, :] - fitted) / np.maximum(1.0 - h, 1e-6)
    rmse = np.sqrt(((np.clip(fitted, 0, 1) - C[None, :]) ** 2).mean(axis=1))
    intercept = cm - np.einsum("bi,bi->b", m[:, 0, :], beta)
    return np.concatenate([intercept[:, None], beta], axis=1), np.sqrt((press ** 2).mean(axis=1)), rmse


def test_ridge_search_over_several_lambdas_is_one_search_each():
    from workbench_acs_plus import regress

    rng = np.random.default_rng(6)
    X = rng.random((30, 300, 3)).transpose(1, 0, 2)  # (B, n, k), strided as acs-plus hands it over
    C = rng.random(30)
    lams = [0.0, 0.001, 0.01]
    for lam, got in zip(lams, regress.ridge_press_each(X, C, lams)):
        for a, b in zip(got, _ridge_press_before(X, C, lam)):
            assert np.array_equal(a, b)


def test_acs_plus_fold_fits_from_kept_feature_rows_equal_fits_from_the_counts():
    from test_acs_plus import _pit_set
    from workbench import cache, gripper as gripper_mod
    from workbench_acs_plus.method import AcsPlus

    g = gripper_mod.get("default")
    train = _pit_set([10, 20, 30, 40, 50, 60], lambda r: 0.1 + 0.4 * (r / 75.0) ** 2)
    m = AcsPlus(**{**AcsPlus.fast_params(), "d_grid_mm": [2.0]}, workers=1)
    m.fit(train, g)  # keeps every object's row
    folds = [train.without(o) for o in list(train)[:3]]
    kept = [m.fit(t, g) for t in folds]
    cache.clear_memory()
    fresh = [m.fit(t, g) for t in folds]
    for a, b in zip(kept, fresh):
        a.pop("calibrated_at"), b.pop("calibrated_at")
        assert a == b


def test_acs_answers_a_grid_asked_again_as_a_new_grid():
    from test_acs_plus import ACS_STATES, plate
    from workbench import gripper as gripper_mod
    from workbench_acs.method import Acs

    g = gripper_mod.get("default")
    make = lambda: plate(lambda X, Y: np.where(np.hypot(X - 9, Y) < 30, -4.0, 0.02 * X), d=1.0)[0]  # noqa: E731
    grid = make()
    for st in ACS_STATES + ACS_STATES[::-1]:
        st = {**st, "z_stat": 0.5}
        again = Acs().predict(grid, g, st)  # the window and S_a_extended kept with `grid`
        assert again.c_combined == Acs().predict(make(), g, st).c_combined
        assert again.details == Acs().predict(make(), g, st).details
