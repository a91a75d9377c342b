"""Eq. 1 fit of C_combined, the results CSV reader, and the results commands (delete, re-import, filters)."""

from __future__ import annotations

import json
import os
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


# -- the results commands: delete, re-import, filters --------------------------------------------------------


@pytest.fixture
def two_objects(fresh_home, shapes_dir, tmp_path, cli):
    """A workspace with dataset `lab`: `box` (2 attempts) and `sphere` (3 attempts, two with equal values)."""
    d = tmp_path / "lab"
    d.mkdir()
    (d / "box.stl").write_bytes((shapes_dir / "plate.stl").read_bytes())
    (d / "sphere.stl").write_bytes((shapes_dir / "square60.stl").read_bytes())
    (d / "results.csv").write_text("object,dp_bar,force_n,operator\nbox,0.21,140,erin\nbox,0.42,280,erin\n"
                                   "sphere,0.21,50,erin\nsphere,0.3,70,erin\nsphere,0.3,70,erin\n")
    env = {"WORKBENCH_HOME": str(fresh_home)}
    r = cli("dataset", "import", d, env=env)
    assert r.returncode == 0, r.stderr
    return d, env


def _attempts(cli, env, obj, *extra):
    r = cli("results", "attempts", obj, "--json", *extra, env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _n_attempts(cli, env):
    r = cli("results", "list", "--json", env=env)
    assert r.returncode == 0, r.stderr
    return {(x["dataset"], x["object"]): x["n_attempts"] for x in json.loads(r.stdout)}


def test_results_alone_lists_them(two_objects, cli):
    _, env = two_objects
    alone, listed = cli("results", env=env), cli("results", "list", env=env)
    assert alone.returncode == 0 and alone.stdout == listed.stdout and "sphere" in alone.stdout


def test_delete_attempt_of_another_object_is_refused(two_objects, cli):
    _, env = two_objects
    sphere_id = _attempts(cli, env, "sphere")[0]["id"]
    r = cli("results", "delete", "box", "--attempt", sphere_id, "-y", env=env)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert f"attempt {sphere_id} belongs to lab/sphere, not lab/box" in r.stderr
    assert _n_attempts(cli, env) == {("lab", "box"): 2, ("lab", "sphere"): 3}


def test_delete_attempts_is_all_or_nothing(two_objects, cli):
    _, env = two_objects
    ids = [a["id"] for a in _attempts(cli, env, "sphere")]
    r = cli("results", "delete", "sphere", "--attempt", ids[0], "--attempt", 999, "-y", env=env)
    assert r.returncode == 2 and "no attempt with id 999" in r.stderr
    assert [a["id"] for a in _attempts(cli, env, "sphere")] == ids  # the valid one was not deleted either
    r = cli("results", "delete", "sphere", "--attempt", ids[0], "--attempt", ids[1], "-y", env=env)
    assert r.returncode == 0, r.stderr
    assert [a["id"] for a in _attempts(cli, env, "sphere")] == ids[2:]
    assert _n_attempts(cli, env)[("lab", "sphere")] == 1  # refitted


def test_delete_attempt_asks_unless_yes(two_objects, cli):
    _, env = two_objects
    aid = _attempts(cli, env, "box")[0]["id"]
    r = cli("results", "delete", "box", "--attempt", aid, env=env, input="")  # no terminal to ask on
    assert r.returncode == 2 and "give --yes" in r.stderr
    assert len(_attempts(cli, env, "box")) == 2
    r = cli("results", "delete", "--attempt", aid, "--yes", env=env)  # OBJECT stays optional
    assert r.returncode == 0 and "lab/box" in r.stdout
    assert len(_attempts(cli, env, "box")) == 1


def test_repeated_imports_do_not_duplicate_attempts(two_objects, cli, tmp_path):
    d, env = two_objects
    before = _n_attempts(cli, env)
    r = cli("dataset", "import", d, env=env)  # the same folder again
    assert r.returncode == 0, r.stderr
    assert "skipped 5 already stored" in r.stdout
    assert _n_attempts(cli, env) == before  # the equal sphere rows are two measurements: both kept, once
    out = tmp_path / "r.csv"
    assert cli("results", "export", "-d", "lab", "--out", out, env=env).returncode == 0
    r = cli("results", "import", out, env=env)
    assert r.returncode == 0, r.stderr
    assert "skipped 5 already stored" in r.stdout
    assert _n_attempts(cli, env) == before
    # a new measurement at the same setting with another time is a new attempt
    text = out.read_text().splitlines()
    row = text[1].split(",")
    row[text[0].split(",").index("timestamp")] = "2030-01-01T00:00:00+00:00"
    out.write_text(text[0] + "\n" + ",".join(row) + "\n")
    r = cli("results", "import", out, env=env)
    assert r.returncode == 0, r.stderr
    assert sum(_n_attempts(cli, env).values()) == sum(before.values()) + 1


def test_export_of_everything_reimports(two_objects, cli, tmp_path):
    d, env = two_objects
    r = cli("dataset", "import", d, "--name", "copy", env=env)  # the same names in a second dataset
    assert r.returncode == 0, r.stderr
    before = _n_attempts(cli, env)
    out = tmp_path / "all.csv"
    assert cli("results", "export", "--out", out, env=env).returncode == 0
    header = out.read_text().splitlines()[0].split(",")
    assert "dataset" in header
    r = cli("results", "import", out, env=env)
    assert r.returncode == 0, r.stderr
    assert _n_attempts(cli, env) == before


def test_unknown_filters_are_errors(two_objects, cli):
    _, env = two_objects
    for args, message in ((("-d", "nosuch"), "unknown dataset 'nosuch'"), (("-g", "nosuch"), "unknown gripper"),
                          (("--object", "boxx"), "unknown object 'boxx'")):
        r = cli("results", "list", *args, env=env)
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, args
    r = cli("results", "list", "-g", "default", "-d", "lab", "--json", env=env)
    assert r.returncode == 0 and len(json.loads(r.stdout)) == 2


def test_a_table_in_a_pipe_is_not_cut_to_80_columns(two_objects, cli):
    _, env = two_objects
    env = {k: v for k, v in {**os.environ, **env}.items() if k != "COLUMNS"}
    for args in (("results", "list"), ("results", "attempts", "sphere")):
        r = cli(*args, env=env)
        assert r.returncode == 0, r.stderr
        assert "…" not in r.stdout, r.stdout
