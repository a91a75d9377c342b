"""The SQLite store: schema, objects, attempts, bad rows, durability under SIGKILL, the CLI across processes."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from workbench import forces
from workbench.errors import WorkbenchError
from workbench.store import SCHEMA_VERSION, Store

A_TMAX = forces.disc_area_mm2(150.0)


@pytest.fixture
def st(fresh_home, shapes_dir):
    with Store() as s:
        s.add_dataset("lab", "test objects")
        s.add_object("lab", "plate", shapes_dir / "plate.stl", category="flat")
        s.add_object("lab", "square", shapes_dir / "square60.stl", category="flat", split="validation")
        yield s


def test_schema_pragmas_and_reopen(st, fresh_home):
    assert st.path == fresh_home / "workbench.db"
    assert st.schema_version() == SCHEMA_VERSION
    assert st.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert st.conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    with Store() as again:  # migrations run once: reopening changes nothing
        assert again.schema_version() == SCHEMA_VERSION
        assert [o.name for o in again.list_objects("lab")] == ["plate", "square"]


def test_newer_schema_is_refused(tmp_path):
    db = tmp_path / "w.db"
    Store(db).close()
    con = sqlite3.connect(db)
    con.execute("INSERT INTO schema_version VALUES (?, 'future')", (SCHEMA_VERSION + 1,))
    con.commit()
    con.close()
    with pytest.raises(WorkbenchError, match="newer"):
        Store(db)


def test_geometry_copied_under_its_hash(st, shapes_dir):
    from workbench.geometry import file_hash

    obj = st.get_object("plate")
    h = file_hash(shapes_dir / "plate.stl")
    assert obj.geometry_hash == h
    path = st.geometry_path("plate")
    assert path.name == f"{h}.stl" and path.parent.parent.name == "geometry"
    assert path.read_bytes() == (shapes_dir / "plate.stl").read_bytes()
    # the same content again is the same object; other content under the same name needs replace=True
    assert st.add_object("lab", "plate", shapes_dir / "plate.stl", category="flat").id == obj.id
    with pytest.raises(WorkbenchError, match="another geometry"):
        st.add_object("lab", "plate", shapes_dir / "square60.stl")


def test_unreadable_geometry_is_rejected(st, tmp_path):
    bad = tmp_path / "junk.stl"
    bad.write_bytes(b"not a mesh at all")
    with pytest.raises(WorkbenchError, match="junk.stl"):
        st.add_object("lab", "junk", bad)
    assert [o.name for o in st.list_objects("lab")] == ["plate", "square"]


def test_attempts_fit_and_fields(st):
    dp = [0.21, 0.3, 0.42]
    fit = st.add_attempts("plate", "default", [(d, forces.force_n(0.3, d, A_TMAX)) for d in dp], operator="alice")
    assert fit.c_combined == pytest.approx(0.3) and fit.n_attempts == 3
    (row,) = st.results(object="plate")
    assert row.gripper == "default" and row.dataset == "lab" and row.category == "flat"
    assert row.split == "training" and row.source == "attempts"
    assert row.c_combined == pytest.approx(0.3) and row.r2 == pytest.approx(1.0) and row.n_attempts == 3
    att = st.attempts("plate", "default")
    assert [a.dp_bar for a in att] == dp
    assert all(a.operator == "alice" and a.timestamp.startswith("20") for a in att)


def test_operator_defaults_to_login_name(st):
    from workbench.store import default_operator

    st.add_attempts("plate", "default", [(0.3, 100.0)])
    assert st.attempts("plate")[0].operator == default_operator() != ""


def test_direct_value_and_precedence_of_attempts(st):
    st.set_c_combined("square", "default", 0.25, source="paper")
    (row,) = st.results(object="square")
    assert row.c_combined == 0.25 and row.source == "paper" and row.n_attempts == 0 and row.r2 is None
    st.add_attempts("square", "default", [(0.4, forces.force_n(0.1, 0.4, A_TMAX))])
    (row,) = st.results(object="square")
    assert row.c_combined == pytest.approx(0.1) and row.source == "attempts"
    st.delete_attempt(st.attempts("square")[0].id)
    (row,) = st.results(object="square")  # back to the direct value, nothing lost
    assert row.c_combined == 0.25 and row.source == "paper"
    with pytest.raises(WorkbenchError, match=r"\[0, 1\]"):
        st.set_c_combined("square", "default", 1.5)


def test_delete_results(st):
    st.add_attempts("plate", "default", [(0.2, 50.0), (0.4, 100.0)])
    assert st.delete_results("plate", "default") == 2
    assert st.results(object="plate") == [] and st.attempts("plate") == []
    with pytest.raises(WorkbenchError, match="no results"):
        st.delete_results("plate", "default")


BAD_ROWS = [
    ([(0.2, 10.0), (0.0, 10.0)], "row 2: Δp = 0 bar"),
    ([(-0.1, 10.0)], "row 1: Δp = -0.1 bar"),
    ([(0.2, 10.0), (0.3, 10.0), (0.5, 10.0)], "row 3: Δp = 0.5 bar is outside"),
    ([(0.2, -1.0)], "row 1: force = -1 N"),
    ([(0.2, 10.0), (0.3, float("nan"))], "row 2: force = nan N"),
    ([(0.2, 10.0), (float("nan"), 10.0)], "row 2: Δp = nan bar"),
    ([(0.2,)], "row 1: expected"),
]


@pytest.mark.parametrize("rows,message", BAD_ROWS)
def test_bad_row_rejected_and_nothing_stored(st, rows, message):
    st.add_attempts("plate", "default", [(0.42, 200.0)])
    before = (st.attempts("plate"), st.results())
    with pytest.raises(WorkbenchError) as exc:
        st.add_attempts("plate", "default", rows)
    assert message in str(exc.value)
    assert (st.attempts("plate"), st.results()) == before


def test_unknown_object_or_gripper(st):
    with pytest.raises(WorkbenchError, match="unknown object 'plat'.*did you mean 'plate'"):
        st.add_attempts("plat", "default", [(0.2, 10.0)])
    with pytest.raises(WorkbenchError, match="row 1: unknown gripper 'nope'"):
        st.add_attempts("plate", "nope", [(0.2, 10.0)])
    assert st.results() == [] and st.attempts("plate") == []


def test_many_entries_all_or_nothing(st):
    good = {"object": "plate", "gripper": "default", "dp_bar": "0.3", "force_n": "100", "line": 2}
    direct = {"object": "square", "gripper": "default", "c_combined": "0.2", "line": 3}
    bad = {"object": "ghost", "gripper": "default", "dp_bar": "0.3", "force_n": "100", "line": 4}
    with pytest.raises(WorkbenchError, match="row 4: unknown object 'ghost'"):
        st.add_entries([good, direct, bad])
    assert st.results() == []
    both = {"object": "plate", "dp_bar": "0.3", "force_n": "100", "c_combined": "0.2", "line": 5}
    with pytest.raises(WorkbenchError, match="row 5: give dp_bar and force_n, or c_combined, not both"):
        st.add_entries([good, both])
    assert st.results() == []
    out = st.add_entries([good, direct])
    assert out[("square", "default")] == 0.2 and out[("plate", "default")].n_attempts == 1


def test_same_name_in_two_datasets_needs_the_dataset(st, shapes_dir):
    st.add_dataset("other")
    st.add_object("other", "plate", shapes_dir / "square60.stl")
    with pytest.raises(WorkbenchError, match="several datasets"):
        st.get_object("plate")
    assert st.get_object("plate", "other").dataset == "other"
    st.add_attempts("plate", "default", [(0.3, 10.0)], dataset="other")
    assert [r.dataset for r in st.results()] == ["other"]


def test_training_objects_split_and_gripper(st):
    from workbench import gripper as gripper_mod

    st.set_c_combined("plate", "default", 0.4)
    st.set_c_combined("square", "default", 0.1)  # split validation: not for training
    ts = st.training_objects(gripper_mod.get("default"))
    assert ts.names == ["plate"] and ts[0].c_combined == 0.4 and ts[0].category == "flat"
    geom = ts[0].load_geometry()
    assert geom.content_hash == ts[0].geometry_hash and geom.is_mesh
    assert st.training_objects("other-gripper") == []


WRITER = textwrap.dedent("""
    import sys
    from workbench.store import Store
    st = Store()
    n = 0
    while True:
        st.add_attempts("plate", "default", [(0.1 + 0.01 * (k % 30), 50.0 + k) for k in range(5)])
        n += 5
        print(n, flush=True)
""")


def test_killed_writer_leaves_consistent_db(st, fresh_home):
    env = dict(os.environ, WORKBENCH_HOME=str(fresh_home))
    proc = subprocess.Popen([sys.executable, "-c", WRITER], env=env, stdout=subprocess.PIPE, text=True)
    acknowledged = 0
    deadline = time.time() + 60
    while acknowledged < 100 and time.time() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        acknowledged = int(line)
    os.kill(proc.pid, signal.SIGKILL)  # in the middle of the next write
    proc.wait()
    assert acknowledged >= 100, "the writer did not get going"
    with Store() as after:
        assert after.conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        att = after.attempts("plate", "default")
        assert len(att) >= acknowledged  # nothing committed is lost
        assert len(att) % 5 == 0  # no call half-stored
        (row,) = after.results(object="plate")
        assert row.n_attempts == len(att)  # the fit matches the attempts it was made from
        from workbench.results import fit_c_combined

        ref = fit_c_combined([a.dp_bar for a in att], [a.force_n for a in att], A_TMAX)
        assert row.c_combined == pytest.approx(ref.c_combined)
        assert [o.name for o in after.list_objects("lab")] == ["plate", "square"]


def test_cli_result_visible_to_next_process(cli, fresh_home, shapes_dir, tmp_path):
    from workbench import datasets

    env = {"WORKBENCH_HOME": str(fresh_home)}
    datasets.import_dir(shapes_dir, name="lab")  # (`dataset import` itself is tested in test_datasets)
    r = cli("results", "add", "plate", "--gripper", "default", "--dp", "0.21", "--force", "150", "--dp", "0.42",
            "--force", "300", "--operator", "carol", env=env)
    assert r.returncode == 0, r.stderr
    r = cli("results", "list", "--object", "plate", "--json", env=env)
    assert r.returncode == 0, r.stderr
    (row,) = json.loads(r.stdout)
    x = [0.21 * 0.1 * A_TMAX, 0.42 * 0.1 * A_TMAX]
    assert row["c_combined"] == pytest.approx((x[0] * 150 + x[1] * 300) / (x[0] ** 2 + x[1] ** 2))
    assert row["n_attempts"] == 2 and row["gripper"] == "default" and row["object"] == "plate"
    assert not math.isnan(row["r2"])
    # a bad row from the CLI: one line on stderr, exit 2, nothing stored
    r = cli("results", "add", "plate", "--dp", "0.3", "--force", "10", "--dp", "0.9", "--force", "10", env=env)
    assert r.returncode == 2 and "row 2" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    # a CSV file, its line numbers in the message
    csv = tmp_path / "a.csv"
    csv.write_text("dp_bar,force_n\n0.3,100\n0.3,-5\n")
    r = cli("results", "add", "plate", "--csv", csv, env=env)
    assert r.returncode == 2 and "row 3" in r.stderr
    csv.write_text("dp_bar,force_n,operator\n0.3,100,dave\n")
    assert cli("results", "add", "plate", "--csv", csv, env=env).returncode == 0
    with Store() as st:
        (row,) = st.results(object="plate")
        assert row.n_attempts == 3
        assert [a.operator for a in st.attempts("plate")] == ["carol", "carol", "dave"]


def test_nested_transaction_is_one_and_removes_its_new_geometry(st, tmp_path):
    import trimesh

    part = tmp_path / "new.stl"
    trimesh.creation.box((30, 30, 30)).export(part)
    with pytest.raises(RuntimeError), st.transaction():
        st.add_dataset("other")
        obj = st.add_object("other", "cube", part)
        assert (st.root / obj.geometry_file).is_file()
        raise RuntimeError("a later step fails")
    assert [d.name for d in st.list_datasets()] == ["lab"]
    assert not (st.root / obj.geometry_file).exists()  # written inside the transaction: removed with it
    assert st.geometry_path("plate").is_file()  # files of committed objects stay


def test_skip_stored_identity_rule(st):
    ts = "2026-01-01T00:00:00+00:00"
    row = {"object": "plate", "dp_bar": "0.3", "force_n": "100", "operator": "ann", "timestamp": ts}
    stats = {}
    st.add_entries([row, dict(row)], skip_stored=True, stats=stats)  # equal rows of one file: two attempts
    assert (stats["added"], stats["skipped"]) == (2, 0)
    st.add_entries([row, dict(row), dict(row)], skip_stored=True, stats=stats)  # one to one: a third copy is new
    assert (stats["added"], stats["skipped"]) == (1, 2)
    st.add_entries([dict(row, timestamp="2026-01-02T00:00:00+00:00")], skip_stored=True, stats=stats)
    assert stats["added"] == 1  # another time: another measurement
    st.add_entries([dict(row, operator="bob")], skip_stored=True, stats=stats)
    assert stats["added"] == 1  # another operator
    st.add_entries([{"object": "plate", "dp_bar": "0.3", "force_n": "100"}], skip_stored=True, stats=stats)
    assert stats["skipped"] == 1  # no time or operator given: matches on Δp and force
    assert len(st.attempts("plate")) == 5
    st.add_entries([{"object": "plate", "dp_bar": "0.3", "force_n": "100"}])  # `results add`: always stored
    assert len(st.attempts("plate")) == 6


def test_delete_attempts_all_or_nothing(st):
    st.add_attempts("plate", "default", [(0.3, 100.0), (0.4, 130.0)])
    st.add_attempts("square", "default", [(0.3, 10.0)])
    a, _ = (x.id for x in st.attempts("plate"))
    (s,) = (x.id for x in st.attempts("square"))
    with pytest.raises(WorkbenchError, match="no attempt with id 999"):
        st.delete_attempts([a, 999])
    with pytest.raises(WorkbenchError, match=f"attempt {s} belongs to lab/square, not lab/plate"):
        st.delete_attempts([a, s], object_id=st.get_object("plate").id)
    assert len(st.attempts("plate")) == 2 and len(st.attempts("square")) == 1
    assert st.delete_attempts([a, s]) == 2
    assert st.results(object="plate")[0].n_attempts == 1 and st.results(object="square") == []


def test_deleting_an_attempt_needs_no_gripper_file(st):
    """Each fit keeps the A_tmax it was made with: with the gripper's file gone (or edited since), deleting an
    attempt refits the rest with the A_tmax of the stored fit."""
    import dataclasses

    from workbench import gripper as gripper_mod

    small = dataclasses.replace(gripper_mod.get("default"), name="small", diameter_mm=100.0, a_tmax_mm2=None,
                                porous_diameter_mm=60.0, methods={}, intervals={})
    path = gripper_mod.save(small)
    a_small = forces.disc_area_mm2(100.0)
    st.add_attempts("plate", "small", [(d, forces.force_n(0.3, d, a_small) * k) for d, k in
                                       ((0.2, 1.0), (0.3, 1.0), (0.42, 1.0), (0.42, 2.0))])
    path.unlink()
    with pytest.raises(WorkbenchError):
        gripper_mod.get("small")
    last = st.attempts("plate", "small")[-1].id
    assert st.delete_attempts([last]) == 1
    (row,) = st.results(object="plate", gripper="small")
    assert row.n_attempts == 3 and row.c_combined == pytest.approx(0.3)
    st.delete_attempts([a.id for a in st.attempts("plate", "small")])
    assert st.results(object="plate", gripper="small") == []


def test_the_a_tmax_migration_keeps_older_fits(tmp_path):
    """A database from before the A_tmax column opens and gains it (its older fits keep NULL: gripper looked up)."""
    from workbench import store as store_mod

    db = tmp_path / "old.db"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE schema_version (version INTEGER PRIMARY KEY, applied TEXT NOT NULL)")
    for version, sql in store_mod.MIGRATIONS:
        if version < 5:
            con.executescript(sql)
            con.execute("INSERT INTO schema_version VALUES (?, 'then')", (version,))
    con.commit()
    con.close()
    with Store(db) as s:
        assert s.schema_version() == SCHEMA_VERSION
        assert "a_tmax_mm2" in [r[1] for r in s.conn.execute("PRAGMA table_info(results)")]
