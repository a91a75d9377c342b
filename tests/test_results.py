"""Eq. 1 fit of C_combined and the results CSV reader."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import forces
from workbench.errors import WorkbenchError
from workbench.results import fit_c_combined, read_results_csv

A_TMAX = forces.disc_area_mm2(150.0)


def paper_protocol(c_true: float, noise: float, seed: int):
    """3 attempts at each of 5 compressor settings between 50 and 100 % (paper, 2.4): dp from 0.21 to 0.42 bar."""
    rng = np.random.default_rng(seed)
    dp = np.repeat(np.linspace(0.21, 0.42, 5), 3)
    f = c_true * dp * 0.1 * A_TMAX * (1 + noise * rng.standard_normal(dp.size))
    return dp, f


@pytest.mark.parametrize("seed", range(5))
def test_recovers_c_from_noisy_attempts(seed):
    dp, f = paper_protocol(0.3, 0.03, seed)
    fit = fit_c_combined(dp, f, A_TMAX)
    assert fit.n_attempts == 15
    assert abs(fit.c_combined - 0.3) / 0.3 < 0.02
    assert fit.r2 > 0.99
    # the slope's standard error is about noise * C / sqrt(n) for proportional noise
    assert 0.3 * 0.03 / math.sqrt(15) / 3 < fit.se < 0.3 * 0.03 / math.sqrt(15) * 3


def test_hand_computed_example():
    # x = dp * 0.1 * A = 10, 20 N; slope = (10*10 + 20*30) / (100 + 400) = 1.4
    # residuals -4, 2 -> SS_res 20; uncentred SS_tot 1000 -> R^2 0.98; SE sqrt(20 / 1 / 500) = 0.2
    fit = fit_c_combined([0.1, 0.2], [10.0, 30.0], 1000.0)
    assert fit.c_combined == pytest.approx(1.4)
    assert fit.r2 == pytest.approx(0.98)
    assert fit.se == pytest.approx(0.2)
    assert fit.n_attempts == 2


def test_exact_data_and_single_attempt():
    fit = fit_c_combined([0.2, 0.3, 0.4], [forces.force_n(0.25, d, A_TMAX) for d in (0.2, 0.3, 0.4)], A_TMAX)
    assert fit.c_combined == pytest.approx(0.25)
    assert fit.r2 == pytest.approx(1.0)
    assert fit.se == pytest.approx(0.0, abs=1e-12)
    one = fit_c_combined([0.42], [forces.force_n(0.1, 0.42, A_TMAX)], A_TMAX)
    assert one.c_combined == pytest.approx(0.1)
    assert one.r2 is None and one.se is None


def test_units_match_eq1():
    # 1 bar = 0.1 N/mm^2: F = 0.398 * 0.42 bar * A_tmax(150 mm) = 295.4 N
    f = forces.force_n(0.398, 0.42, A_TMAX)
    assert f == pytest.approx(295.4, abs=0.1)
    assert fit_c_combined([0.42], [f], A_TMAX).c_combined == pytest.approx(0.398)


@pytest.mark.parametrize("dp,f", [([], []), ([0.2], [1, 2]), ([0.0], [1.0]), ([0.2], [float("nan")])])
def test_fit_rejects_bad_input(dp, f):
    with pytest.raises(WorkbenchError):
        fit_c_combined(dp, f, A_TMAX)


def test_read_csv_aliases_comments_and_line_numbers(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("# measured 2026-12-01\nObject,DP,Force,operator\n\nplate,0.21,150,alice\nplate,0.42,290,\n")
    rows = read_results_csv(p)
    assert [r["line"] for r in rows] == [4, 5]
    assert rows[0] == {"object": "plate", "dp_bar": "0.21", "force_n": "150", "operator": "alice", "line": 4}


def test_read_csv_rejects_unknown_columns_and_missing_values(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("object,pressure,force\n")
    with pytest.raises(WorkbenchError, match="unknown column"):
        read_results_csv(p)
    p.write_text("object,operator\nplate,bob\n")
    with pytest.raises(WorkbenchError, match="dp_bar and force_n, or c_combined"):
        read_results_csv(p)
