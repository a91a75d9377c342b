"""The history of assessments: recorded by predict (single and batch), place and the TUI, listed and filtered,
reopened, scored against the parts measured since, and the migration of a workspace made by the release before."""

from __future__ import annotations

import json
import sqlite3

import pytest

FAST = ("-m", "acs", "-m", "permeability")


@pytest.fixture
def parts(tmp_path):
    import trimesh

    d = tmp_path / "parts"
    d.mkdir()
    trimesh.creation.box((100, 100, 10)).export(d / "sq100.stl")
    trimesh.creation.box((60, 60, 10)).export(d / "sq60.stl")
    return d


def _history(cli, env, *args):
    r = cli("history", "--json", *args, env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_predict_records_each_part_and_no_record_does_not(parts, cli, fresh_home):
    from workbench import gripper, history
    from workbench.geometry import file_hash

    env = {"WORKBENCH_HOME": str(fresh_home)}
    r = cli("predict", parts / "sq100.stl", *FAST, "--json", env={**env, "WORKBENCH_OPERATOR": "dana"})
    assert r.returncode == 0, r.stderr
    (res,) = json.loads(r.stdout)
    r = cli("predict", parts / "sq60.stl", *FAST, "--no-record", env=env)
    assert r.returncode == 0, r.stderr
    (a,) = _history(cli, env)
    assert a["id"] == res["assessment_id"] and a["source"] == "predict"
    assert a["file_name"] == "sq100.stl" and a["file"] == str((parts / "sq100.stl").resolve())
    assert a["geometry_hash"] == file_hash(parts / "sq100.stl")
    assert a["gripper"] == "default" and a["calibration"] == history.calibration_fingerprint(gripper.get("default"))
    assert a["versions"]["workbench"] and "acs" in a["versions"]["plugins"] and a["operator"] == "dana"
    by = {m["method"]: m for m in a["methods"]}
    acs = res["predictions"]["acs"]
    assert by["acs"]["c_combined"] == pytest.approx(acs["c_combined"])
    assert [by["acs"]["c_low"], by["acs"]["c_high"]] == pytest.approx(acs["interval"])
    assert by["acs"]["decision"] == acs["decision"] and by["acs"]["graspable"] == acs["graspable"]
    assert by["permeability"]["c_combined"] is None and by["permeability"]["graspable"] is True
    assert a["options"] == {"gate": True, "conservative": False, "units": "mm"}
    r = cli("history", "--csv", env=env)
    import csv
    import io

    lines = list(csv.DictReader(io.StringIO(r.stdout)))
    assert [(x["id"], x["method"]) for x in lines] == [(str(a["id"]), "acs"), (str(a["id"]), "permeability")]
    assert float(lines[0]["c_combined"]) == pytest.approx(acs["c_combined"]) and lines[0]["unit"] == "mm"
    # the table names the part, its id and each method's word
    r = cli("history", env=env)
    assert r.returncode == 0 and "sq100.stl" in r.stdout and "acs" in r.stdout and "sq60" not in r.stdout


def test_batch_and_place_record_and_history_filters(parts, cli, fresh_home):
    env = {"WORKBENCH_HOME": str(fresh_home)}
    r = cli("predict", parts, *FAST, "--executor", "serial", env=env)
    assert r.returncode == 0, r.stderr
    r = cli("place", parts / "sq100.stl", "--step", "20", "--mass", "1", "--json", env=env)
    assert r.returncode == 0, r.stderr
    placed = json.loads(r.stdout)
    rows = _history(cli, env)
    assert [(a["source"], a["file_name"]) for a in rows][:2] in (
        [("batch", "sq100.stl"), ("batch", "sq60.stl")], [("batch", "sq60.stl"), ("batch", "sq100.stl")])
    assert rows[2]["source"] == "place" and rows[2]["id"] == placed["assessment_id"]
    (m,) = rows[2]["methods"]
    assert m["method"] == "acs" and m["c_combined"] == pytest.approx(placed["best"]["c_combined"])
    assert rows[2]["summary"]["placement"]["min_dp_bar"] == pytest.approx(placed["min_dp_bar"])
    from workbench import history

    assert [a.source for a in history.assessments("sq100.stl")] == ["batch", "place"]  # fresh_home's store
    h = next(a["geometry_hash"] for a in rows if a["file_name"] == "sq60.stl")
    assert [a.file_name for a in history.assessments(h[:10])] == ["sq60.stl"]  # a content-hash prefix
    assert history.assessments(since="2999-01-01") == []
    assert len(history.assessments(since="1d")) == 3
    r = cli("history", "--since", "yesterday", env=env)
    assert r.returncode == 2 and "--since" in r.stderr and "Traceback" not in r.stderr
    r = cli("history", "--show", str(placed["assessment_id"]), env=env)
    assert r.returncode == 0 and "place" in r.stdout and "calibration" in r.stdout
    r = cli("history", "--show", "999", env=env)
    assert r.returncode == 2 and "no assessment with id 999" in r.stderr


def test_round_trip_assess_history_reopen_even_after_the_part_moved(parts, fresh_home):
    from workbench import assess, geometry, gripper, history

    g = gripper.get("default")
    p = parts / "sq100.stl"
    aid = history.record(assess.assess(geometry.load(p), g, ["acs"]), g, "predict")
    found = history.reopen(aid)
    assert found["path"] == str(p.resolve()) and found["same_file"] and found["units_option"] == "mm"
    p.rename(parts / "moved.stl")
    found = history.reopen(aid)
    assert not found["same_file"] and found["path"].startswith(str(fresh_home))
    again = assess.assess(geometry.load(found["path"]), g, ["acs"])
    (m,) = history.assessments(ids=[aid])[0].methods
    assert again["predictions"]["acs"].c_combined == pytest.approx(m.c_combined)
    # a backup keeps the copy: the restored history still reopens the part
    from workbench import doctor

    doctor.backup(parts.parent / "backup")
    (a,) = history.assessments(ids=[aid])
    assert (parts.parent / "backup" / a.geometry_file).is_file()


async def test_tui_records_a_run_and_history_reopens_it(parts, fresh_home, monkeypatch):
    from textual.widgets import DataTable, Input

    from workbench import assess, history
    from workbench.tui.app import WorkbenchApp
    from workbench.tui.history import HistoryScreen

    real = assess.instantiate
    monkeypatch.setattr(assess, "instantiate", lambda names=None: real(names or ["acs", "permeability"]))

    from test_tui import wait_until as wait_for

    async def wait_until(pilot, cond, what, timeout=60.0):
        await wait_for(pilot, cond, timeout=timeout, what=what)

    app = WorkbenchApp(file=str(parts / "sq100.stl"))
    async with app.run_test(size=(100, 30)) as pilot:
        await wait_until(pilot, lambda: len(history.assessments()) == 1, "the run recorded")
        (a,) = history.assessments()
        assert a.source == "tui" and {m.method for m in a.methods} == {"acs", "permeability"}
        await pilot.press("f7")  # the report of the current assessment, in the workspace
        await wait_until(pilot, lambda: list((fresh_home / "reports").glob("*.html")) if
                         (fresh_home / "reports").exists() else False, "the report")
        await wait_until(pilot, lambda: any("report written to" in str(n.message) for n in app._notifications),
                         "the report's notice")
        # another part, then History: reopening the first brings it back on Assess
        app.screen.query_one("#path", Input).value = str(parts / "sq60.stl")
        app.screen.action_run()
        await wait_until(pilot, lambda: len(history.assessments()) == 2, "the second run recorded")
        await pilot.press("f6")
        await wait_until(pilot, lambda: isinstance(app.screen, HistoryScreen) and app.screen.query("#assessments"),
                         "the history screen")
        table = app.screen.query_one("#assessments", DataTable)
        await wait_until(pilot, lambda: table.row_count == 2, "two rows")
        table.move_cursor(row=1)  # newest first: the first assessment is the second row
        await pilot.press("enter")
        await wait_until(pilot, lambda: not isinstance(app.screen, HistoryScreen), "back on assess")
        await wait_until(pilot, lambda: app.screen.query_one("#path", Input).value == str((parts / "sq100.stl")
                                                                                          .resolve()), "the path")
        await wait_until(pilot, lambda: len(history.assessments()) == 3, "the reopened run recorded")
        assert history.assessments()[-1].file_name == "sq100.stl"


def test_scored_history_on_a_synthetic_set(tmp_path, fresh_home, cli):
    """Four parts assessed with known answers, three measured later: RMSE, false and missed grasps per method,
    and the earlier predictions next to the measured C in `results list`."""
    import trimesh

    from workbench import datasets, gripper, history
    from workbench.methods import Prediction
    from workbench.store import Store

    d = tmp_path / "lab"
    d.mkdir()
    for i, w in enumerate((60, 80, 100, 120)):
        trimesh.creation.box((w, w, 10)).export(d / f"p{i}.stl")
    g = gripper.get("default")  # threshold C 0.15
    said = {  # part: (a's C and decision, b's C and decision)
        "p0": ((0.30, "grasp"), (0.10, "reject")),
        "p1": ((0.20, "grasp"), (0.25, "test")),
        "p2": ((0.05, "reject"), (0.40, "grasp")),
        "p3": ((0.50, "grasp"), (0.50, "grasp")),  # never measured: not scored
    }
    for part, ((ca, da), (cb, db)) in said.items():
        preds = {"a": Prediction("a", ca, 0.42, g.force_n(ca), ca >= 0.15, decision=da),
                 "b": Prediction("b", cb, 0.42, g.force_n(cb), cb >= 0.15, decision=db),
                 "c": Prediction("c", None, 0.42, None, None, error="no training")}
        history.record({"file": str(d / f"{part}.stl"), "predictions": preds}, g, "predict")
    measured = {"p0": 0.10, "p1": 0.30, "p2": 0.20}
    datasets.import_dir(d, name="lab")
    with Store() as st:
        for part, c in measured.items():
            st.set_c_combined(part, "default", c, dataset="lab")
    out = history.scored()
    assert out["n_parts"] == 3 and [p["object"] for p in out["parts"]] == ["p0", "p1", "p2"]
    a, b = out["methods"]["a"], out["methods"]["b"]
    assert "c" not in out["methods"]  # an error is not a prediction
    assert a["n"] == b["n"] == 3
    assert a["rmse"] == pytest.approx(((0.2**2 + 0.1**2 + 0.15**2) / 3) ** 0.5)
    assert b["rmse"] == pytest.approx(((0.0**2 + 0.05**2 + 0.2**2) / 3) ** 0.5)
    assert a["running_rmse"][0] == pytest.approx(0.2) and a["running_rmse"][-1] == pytest.approx(a["rmse"])
    # a: p0 said grasp, measured 0.10 < 0.15 (false grasp); p2 said reject, measured 0.20 (missed grasp)
    assert (a["false_grasps"], a["missed_grasps"]) == (1, 1)
    # b: p0 reject at 0.10 (right), p1 test (neither), p2 grasp at 0.20 (right)
    assert (b["false_grasps"], b["missed_grasps"]) == (0, 0)
    env = {"WORKBENCH_HOME": str(fresh_home)}
    r = cli("history", "--scored", "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["methods"]["a"]["rmse"] == pytest.approx(a["rmse"])
    r = cli("history", "--scored", env=env)
    assert r.returncode == 0 and "false grasps" in r.stdout and f"{a['rmse']:.3f}" in r.stdout
    r = cli("results", "list", "-d", "lab", "--json", env=env)
    rows = {x["object"]: x for x in json.loads(r.stdout)}
    assert rows["p0"]["predicted"]["methods"]["a"]["c_predicted"] == pytest.approx(0.30)
    assert rows["p0"]["predicted"]["methods"]["a"]["error"] == pytest.approx(0.20)
    r = cli("results", "list", "-d", "lab", env=env)
    assert "a 0.300 (+0.200)" in r.stdout


def test_a_workspace_of_the_release_before_migrates_and_keeps_its_data(tmp_path):
    """A database made by the migrations of the current release (up to 2) opens with this one: the assessments
    tables appear, every row stays, and assessments can be recorded."""
    from workbench import store

    released = [(v, sql) for v, sql in store.MIGRATIONS if v <= 2]
    path = tmp_path / "workbench.db"
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE schema_version (version INTEGER PRIMARY KEY, applied TEXT NOT NULL)")
    for v, sql in released:
        con.executescript(sql)
        con.execute("INSERT INTO schema_version VALUES (?, '2026-01-01T00:00:00+00:00')", (v,))
    con.execute("INSERT INTO datasets (name, created) VALUES ('lab', 'x')")
    con.execute("""INSERT INTO objects (dataset_id, name, geometry_hash, geometry_file, created)
                   VALUES (1, 'old part', 'abc', 'geometry/ab/abc.stl', 'x')""")
    con.execute("INSERT INTO results (object_id, gripper, c_direct, updated) VALUES (1, 'default', 0.3, 'x')")
    con.commit()
    con.close()
    with store.Store(path) as st:
        assert st.schema_version() == store.SCHEMA_VERSION >= 3
        (row,) = st.results()
        assert row.object == "old part" and row.c_combined == 0.3
        aid = st.add_assessment({"source": "predict", "file": "/x/p.stl", "file_name": "p.stl",
                                 "geometry_hash": "abc", "gripper": "default", "calibration": "f00",
                                 "versions": "{}"}, [{"method": "acs", "c_combined": 0.25, "decision": "grasp"}])
        a = st.get_assessment(aid)
        assert a.methods[0].c_combined == 0.25 and a.operator
        assert st.measured()[0].geometry_hash == "abc"
    with store.Store(path) as st:  # opening again does not migrate twice
        assert len(st.assessments()) == 1
