"""Concurrent writers lose nothing; backups are consistent while others write; doctor finds and repairs."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest
import trimesh

from workbench import doctor
from workbench.errors import WorkbenchError
from workbench.store import Store


@pytest.fixture
def workspace_with_part(fresh_home, tmp_path):
    part = tmp_path / "part.stl"
    trimesh.creation.box((120, 120, 10)).export(part)
    with Store() as st:
        st.add_dataset("lab")
        st.add_object("lab", "part", part, category="plate")
    return fresh_home


TUI_LIKE_WRITER = textwrap.dedent("""
    import sys
    from workbench.store import Store
    n = int(sys.argv[1])
    for i in range(n):
        with Store() as st:   # as the TUI's register screen does: one transaction per save
            st.add_attempts("part", "default", [(0.2, 100.0 + i)], operator="tui")
""")


def test_tui_and_cli_writing_at_once_lose_nothing(workspace_with_part, tmp_path):
    env = dict(os.environ, WORKBENCH_HOME=str(workspace_with_part))
    script = tmp_path / "writer.py"
    script.write_text(TUI_LIKE_WRITER)
    n_tui, n_cli = 40, 12
    tui = subprocess.Popen([sys.executable, str(script), str(n_tui)], env=env)
    # the CLI writers start at once too: they overlap the TUI-like writer and each other, and the test takes the
    # time of the slowest instead of the sum
    clis = [subprocess.Popen([sys.executable, "-m", "workbench", "results", "add", "part", "--dp", "0.3", "--force",
                              str(150 + i), "--operator", "cli"], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for i in range(n_cli)]
    cli_rc = [(p.wait(timeout=300), p.communicate()[1]) for p in clis]
    assert tui.wait(timeout=120) == 0
    assert all(rc == 0 for rc, _ in cli_rc), cli_rc
    with Store() as st:
        rows = st.attempts("part", "default")
    assert sum(r.operator == "tui" for r in rows) == n_tui
    assert sum(r.operator == "cli" for r in rows) == n_cli
    assert sorted(r.force_n for r in rows if r.operator == "cli") == [150.0 + i for i in range(n_cli)]


def _n_attempts(home) -> int:
    """Attempts committed so far, read without the store's migrations (the writer holds its own connection)."""
    try:
        con = sqlite3.connect(f"file:{home / 'workbench.db'}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT COUNT(*) FROM attempts").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def test_backup_while_writing_is_consistent(workspace_with_part, tmp_path):
    env = dict(os.environ, WORKBENCH_HOME=str(workspace_with_part))
    script = tmp_path / "writer.py"
    script.write_text(TUI_LIKE_WRITER)
    writer = subprocess.Popen([sys.executable, str(script), "60"], env=env)
    deadline = time.monotonic() + 120  # the backup is taken while the writer is under way: once it has written
    while _n_attempts(workspace_with_part) < 1 and writer.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    out = tmp_path / "backup"
    rep = doctor.backup(out)
    assert writer.wait(timeout=120) == 0
    con = sqlite3.connect(out / "workbench.db")
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    n_backup = con.execute("SELECT COUNT(*) FROM attempts").fetchone()[0]
    assert n_backup == rep["attempts"] <= 60
    # the copy is a workspace of its own: its geometry is there and it opens with the store
    with Store(out / "workbench.db") as st:
        assert st.geometry_path("part").exists()
    assert json.loads((out / "backup.json").read_text())["objects"] == 1
    with pytest.raises(Exception):
        doctor.backup(out)  # never overwrites an existing backup
    with pytest.raises(WorkbenchError, match="inside the workspace"):
        doctor.backup(workspace_with_part / "backups" / "today")
    assert not (workspace_with_part / "backups").exists()


def test_doctor_finds_and_repairs(workspace_with_part):
    from conftest import run_cli

    from workbench import cache
    from workbench.grid import GridParams

    with Store() as st:
        geom_path = st.geometry_path("part")
    # a damaged cache file and a left-over temporary
    bad = workspace_with_part / "cache" / "grids" / "ab" / "ab-0.npz"
    bad.parent.mkdir(parents=True, exist_ok=True)
    bad.write_bytes(b"not a zip")
    (bad.parent / "x.npz.tmp").write_bytes(b"half")
    rep = doctor.check()
    assert not rep["ok"] and len(rep["problems"]) == 2 and rep["repairable"] == 2
    assert "--repair can try to fix 2 of them" in run_cli("doctor").stdout
    rep = doctor.check(repair=True)
    assert rep["ok"] and not bad.exists()
    assert doctor.check()["problems"] == []
    # a missing geometry file of an imported (not generated) object is reported, not invented
    geom_path.unlink()
    rep = doctor.check(repair=True)
    assert not rep["ok"] and "missing" in rep["problems"][0]
    assert "--repair cannot rebuild it" in rep["problems"][0] and "import its dataset again" in rep["problems"][0]
    # and a plain check does not send the operator to --repair for it
    out = run_cli("doctor")
    assert out.returncode == 1 and "--repair can try" not in out.stdout and "remain that --repair cannot fix" in out.stdout


def test_doctor_rebuilds_generated_geometry(fresh_home):
    from workbench import datasets

    # a dataset of two generated objects (the paper's 31 take most of a minute to build, for one file)
    (fresh_home / "datasets").mkdir()
    (fresh_home / "datasets" / "mine.toml").write_text(
        'name = "mine"\n[[objects]]\nname = "Edge 90° convex"\nshape = "edge"\n'
        '[[objects]]\nname = "block"\nshape = "cuboid"\nparams = { side_mm = 40.0 }\n')
    datasets.build_dataset("mine")
    with Store() as st:
        obj = st.get_object("Edge 90° convex")
    path = obj.geometry
    os.unlink(path)
    rep = doctor.check(repair=True)
    assert rep["ok"] and os.path.exists(path)
    assert any("rebuilt" in r for r in rep["repaired"])


def test_workspace_of_an_older_schema_migrates(fresh_home, tmp_path):
    """A database made by schema 1 (before the indexes of migration 2) opens, migrates, and keeps its data."""
    from workbench import store

    db = fresh_home / store.DB_NAME
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE schema_version (version INTEGER PRIMARY KEY, applied TEXT NOT NULL)")
    for stmt in (s.strip() for s in store.MIGRATIONS[0][1].split(";")):
        if stmt:
            con.execute(stmt)
    con.execute("INSERT INTO schema_version VALUES (1, '2025-01-01T00:00:00+00:00')")
    con.execute("INSERT INTO datasets (name, created) VALUES ('old', '2025-01-01')")
    con.execute("""INSERT INTO objects (dataset_id, name, geometry_hash, geometry_file, created)
                   VALUES (1, 'legacy', 'abc', 'geometry/ab/abc.stl', '2025-01-01')""")
    con.execute("INSERT INTO results (object_id, gripper, c_direct, direct_source, updated) VALUES (1, 'default', 0.3, 'paper', '2025')")
    con.commit()
    con.close()
    with Store() as st:
        assert st.schema_version() == store.SCHEMA_VERSION >= 2
        assert st.results(object="legacy")[0].c_combined == 0.3
        idx = {r[1] for r in st.conn.execute("PRAGMA index_list(results)").fetchall()}
        assert "results_gripper" in idx
