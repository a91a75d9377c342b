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
