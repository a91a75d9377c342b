"""Hardening: a training set is complete or not used (killed and concurrent builds)."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from click.testing import CliRunner



def _manifest(name: str, n: int) -> str:
    objs = "".join(textwrap.dedent(f"""
        [[objects]]
        name = "plate {i}"
        category = "flat"
        c_combined = {0.1 + 0.01 * i:.2f}
        shape = "plate"
        params = {{ width_mm = {120 + 5 * i}.0, depth_mm = 120.0, thickness_mm = 10.0 }}
        """) for i in range(n))
    return f'name = "{name}"\ndescription = "test plates"\ngripper = "default"\nsplit = "training"\n{objs}'


def _write_manifest(home, name: str, n: int) -> None:
    (home / "datasets").mkdir(exist_ok=True)
    (home / "datasets" / f"{name}.toml").write_text(_manifest(name, n))


class _Result:
    def __init__(self, code, out, err):
        self.exit_code, self.stdout, self.stderr, self.output = code, out, err, out + err


def _invoke(*args, input=None):
    """The real `main` (its one-line errors and exit codes) in this process: output and exit status."""
    from workbench.cli import main

    with CliRunner().isolation(input=input) as (out, err, _):
        try:
            main(list(args))
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        return _Result(code, out.getvalue().decode(), err.getvalue().decode())


def _n_objects(db) -> int:
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as c:
            return c.execute("SELECT COUNT(*) FROM objects").fetchone()[0]
    except sqlite3.Error:
        return 0


def test_a_killed_build_is_never_used_and_doctor_finishes_it(fresh_home, shapes_dir):
    from workbench import doctor, gripper, training
    from workbench.errors import WorkbenchError

    n = 8
    _write_manifest(fresh_home, "mine", n)
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "dataset", "build", "mine"],
                            env={**os.environ, "WORKBENCH_HOME": str(fresh_home)}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while _n_objects(fresh_home / "workbench.db") < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    have = _n_objects(fresh_home / "workbench.db")
    assert 2 <= have < n, "the build was not killed part-way"
    g = gripper.get("default")
    with pytest.raises(WorkbenchError, match=f"only partly built \\({have} of {n} objects\\)"):
        training.training_set(g)
    # a prediction refuses rather than answering from the partial set
    res = _invoke("predict", str(shapes_dir / "plate.stl"), "-m", "cpd", "--json")  # JSON: no table width folds it
    assert res.exit_code == 2 and "partly built" in res.output
    listed = {r["name"]: r for r in json.loads(_invoke("dataset", "list", "--json").output)}
    assert listed["mine"]["partial"] and not listed["mine"]["built"] and listed["mine"]["expected_objects"] == n
    rep = doctor.check()
    assert not rep["ok"] and any("only partly built" in p for p in rep["problems"])
    rep = doctor.check(repair=True)
    assert rep["ok"], rep
    assert len(training.training_set(g)) == n


def test_first_use_finishes_a_partial_paper_training(fresh_home, monkeypatch):
    from workbench import datasets, gripper, training

    _write_manifest(fresh_home, "paper-training", 4)
    real = datasets.generate
    calls = []

    def dies_on_the_third(shape, params):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt  # as a Ctrl-C part-way through the first use
        return real(shape, params)

    monkeypatch.setattr(datasets, "generate", dies_on_the_third)
    with pytest.raises(KeyboardInterrupt):
        training.training_set(gripper.get("default"))
    monkeypatch.setattr(datasets, "generate", real)
    ts = training.training_set(gripper.get("default"))
    assert sorted(ts.names) == [f"plate {i}" for i in range(4)]


def test_concurrent_first_uses_wait_for_one_build(fresh_home):
    _write_manifest(fresh_home, "paper-training", 5)
    code = ("import json; from workbench import gripper, training; "
            "ts = training.training_set(gripper.get('default')); "
            "print(json.dumps([sorted(ts.names), ts.fingerprint()]))")
    env = {**os.environ, "WORKBENCH_HOME": str(fresh_home)}
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(3)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    answers = [json.loads(o[0]) for o in outs]
    assert all(a == answers[0] for a in answers)
    assert answers[0][0] == [f"plate {i}" for i in range(5)]
    assert _n_objects(fresh_home / "workbench.db") == 5


# -- validation at the boundary ------------------------------------------------------------------------------
@pytest.fixture
def one_object(fresh_home, shapes_dir):
    from workbench.store import Store

    with Store() as st:
        st.add_dataset("mine")
        st.add_object("mine", "plate", shapes_dir / "plate.stl")
    return fresh_home


@pytest.mark.parametrize("args,message", [
    (["--dp", "0.4", "--force", "1e308"], "is not physical for gripper 'default'"),
    (["--dp", "0.4", "--force", "1e300"], "below 10 x Δp_max·A_tmax"),
    (["--dp", "1e-200", "--force", "10"], "Δp = 1e-200 bar is outside"),
    (["--dp", "0.4", "--force", "inf"], "must be a finite number"),
    (["--dp", "0.4", "--force", "10", "--gripper", ""], "gripper name cannot be empty"),
    (["--c", "0.2", "--gripper", ""], "gripper name cannot be empty"),
])
def test_bad_attempts_are_refused_in_one_line(one_object, args, message):
    res = _invoke("results", "add", "plate", *args)
    assert res.exit_code == 2 and message in res.output and res.output.count("\n") == 1, res.output
    from workbench.store import Store

    with Store() as st:
        assert st.results() == []


def test_an_attempt_id_out_of_range_is_an_error(one_object):
    res = _invoke("results", "delete", "--attempt", str(2**63), "--yes")
    assert res.exit_code == 2 and "out of range" in res.output


@pytest.mark.parametrize("body,message", [
    ("diameter_mm = true", "diameter_mm must be a positive number, not True"),
    ("methods = 5", "methods must be a table"),
    ("[intervals.acs]\nq_c = -5.0", "intervals.acs.q_c must be a half-width >= 0"),
    ("threshold_c = false", "threshold_c must be a number in [0, 1]"),
])
def test_gripper_fields_are_typed_and_ranged(fresh_home, body, message):
    (fresh_home / "grippers").mkdir()
    (fresh_home / "grippers" / "bad.toml").write_text(f'name = "bad"\n{body}\n')
    res = _invoke("predict", "--gripper", "bad", "x.stl")
    assert res.exit_code == 2 and message in res.output, res.output
    assert _invoke("grippers").exit_code == 0  # the list still works, naming the broken file


def test_a_broken_workspace_default_is_reported_not_replaced(fresh_home):
    (fresh_home / "grippers").mkdir()
    (fresh_home / "grippers" / "default.toml").write_text("name = 'default'\ndiameter_mm = [")
    from workbench import gripper
    from workbench.errors import ConfigError

    with pytest.raises(ConfigError, match="default.toml: cannot read gripper configuration"):
        gripper.get("default")


def test_a_deeply_nested_gripper_toml_is_one_error(fresh_home):
    (fresh_home / "grippers").mkdir()
    (fresh_home / "grippers" / "deep.toml").write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    res = _invoke("grippers")
    assert res.exit_code == 0 and "deep.toml" in res.output
    res = _invoke("predict", "--gripper", "deep", "x.stl")
    assert res.exit_code == 2 and "nested too deeply" in res.output


# -- no tracebacks ---------------------------------------------------------------------------------------------
def _one_line_error(res, text):
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and res.stderr.count("\n") == 1 and text in res.stderr, res.stderr


def test_a_damaged_database_is_one_line_and_doctor_restores_a_backup(one_object, tmp_path):
    from workbench import doctor

    assert _invoke("results", "add", "plate", "--dp", "0.4", "--force", "300").exit_code == 0
    assert _invoke("backup", str(tmp_path / "bk")).exit_code == 0
    db = one_object / "workbench.db"
    for name in ("workbench.db-wal", "workbench.db-shm"):
        (one_object / name).unlink(missing_ok=True)
    db.write_bytes(db.read_bytes()[:3000])  # truncated
    for args in (["results", "list"], ["backup", str(tmp_path / "bk2")]):
        _one_line_error(_invoke(*args), "the workspace database is damaged")
    res = _invoke("doctor")
    assert res.exit_code == 1 and "Traceback" not in res.output and "--restore" in res.stdout, res.output
    db.write_bytes(b"not a database at all" * 100)
    _one_line_error(_invoke("results", "list"), "run `workbench doctor`")
    assert not doctor.check()["ok"]
    res = _invoke("doctor", "--restore", str(tmp_path / "bk"))
    assert res.exit_code == 0, res.output
    assert list(one_object.glob("workbench.db.damaged-*")), "the damaged file is kept"
    listed = json.loads(_invoke("results", "list", "--json").stdout)
    assert [(r["object"], r["n_attempts"]) for r in listed] == [("plate", 1)]


def test_closed_stdin_is_not_a_traceback(fresh_home):
    res = subprocess.run([sys.executable, "-m", "workbench"], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "WORKBENCH_HOME": str(fresh_home)}, preexec_fn=lambda: os.close(0))
    assert res.returncode == 2 and "Traceback" not in res.stderr and res.stderr.count("\n") == 1, res.stderr


def test_a_binary_objects_csv_is_one_line(fresh_home, shapes_dir, tmp_path):
    import shutil

    d = tmp_path / "in"
    d.mkdir()
    shutil.copy(shapes_dir / "plate.stl", d)
    (d / "objects.csv").write_bytes(b"\xff\xfe\x00\x01binary")
    _one_line_error(_invoke("dataset", "import", str(d)), "objects.csv")


@pytest.mark.parametrize("name,text", [
    ("huge.pcd", "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1000000000\nHEIGHT 1\n"
                 "POINTS 1000000000\nDATA binary\n\x00\x00"),
    ("huge.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000\nproperty float x\n"
                 "property float y\nproperty float z\nend_header\n\x00\x00\x00\x00"),
    ("ascii.ply", "ply\nformat ascii 1.0\nelement vertex 100000000\nproperty float x\nproperty float y\n"
                  "property float z\nend_header\n1 2 3\n"),
])
def test_a_header_claiming_more_than_the_file_holds_is_refused_before_reading(tmp_path, name, text):
    from workbench import geometry
    from workbench.errors import GeometryError

    p = tmp_path / name
    p.write_bytes(text.encode("latin-1"))
    with pytest.raises(GeometryError, match="claims"):
        geometry.load(p)


def test_a_missing_texture_is_one_warning_line(tmp_path):
    import trimesh

    from workbench import geometry

    p = tmp_path / "tex.ply"
    trimesh.creation.box((50, 50, 10)).export(p, encoding="ascii")
    p.write_text(p.read_text().replace("format ascii 1.0\n", "format ascii 1.0\ncomment TextureFile gone.png\n", 1))
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom = geometry.load(p)
    assert len(geom.faces) == 12
    texts = [str(w.message) for w in caught if "unable to load image" in str(w.message)]
    assert len(texts) == 1 and "\n" not in texts[0]


def test_a_part_in_the_wrong_units_is_refused_before_any_method(fresh_home, tmp_path):
    import trimesh

    p = tmp_path / "block.stl"
    trimesh.creation.box((2700, 2900, 50)).export(p)  # a 684-byte STL of a 2.7 x 2.9 m block
    t0 = time.monotonic()
    _one_line_error(_invoke("predict", str(p)), "too large to assess")
    assert time.monotonic() - t0 < 30


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return "\nState:\tZ" not in fh.read()
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_batch_workers_end_with_their_parent(fresh_home, sig):
    code = textwrap.dedent("""
        import threading, time
        from workbench.executor import LocalExecutor
        ex = LocalExecutor(2)
        it = ex.map_unordered(time.sleep, [120, 120])
        threading.Thread(target=lambda: list(it), daemon=True).start()
        while ex._pool is None or len(ex._pool._processes) < 2:
            time.sleep(0.05)
        print(*ex._pool._processes, flush=True)
        time.sleep(120)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pids = [int(x) for x in proc.stdout.readline().split()]
    assert len(pids) == 2 and all(_alive(p) for p in pids)
    proc.send_signal(sig)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 15
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids)


# -- lossless CSV round trips -----------------------------------------------------------------------------------
def test_names_with_newlines_quotes_and_hash_survive_export_and_import(one_object, tmp_path):
    from workbench.store import Store

    with Store() as st:
        st.add_object("mine", "#3 part", one_object / "geometry" / next(
            p.relative_to(one_object / "geometry") for p in (one_object / "geometry").rglob("*.stl")))
        st.add_attempts("#3 part", "default", [(0.4, 250.0)], operator='ann\n"the" operator, b', dataset="mine")
        st.add_attempts("plate", "default", [(0.3, 120.0), (0.4, 170.0)], operator="bo", dataset="mine")
    out = tmp_path / "res.csv"
    assert _invoke("results", "export", "--out", str(out)).exit_code == 0
    with Store() as st:
        before = sorted((a.object, a.dp_bar, a.force_n, a.operator, a.timestamp)
                        for a in st.all_attempts())
        for name in ("#3 part", "plate"):
            st.delete_results(name, "default", "mine")
    res = _invoke("results", "import", str(out))
    assert res.exit_code == 0, res.output
    with Store() as st:
        after = sorted((a.object, a.dp_bar, a.force_n, a.operator, a.timestamp)
                       for a in st.all_attempts())
    assert after == before and len(after) == 3


@pytest.mark.parametrize("body,message", [
    ('object,dp_bar,force_n\nplate,0.2,10\n"plate,0.3,20\n', "line 3: malformed CSV row"),
    ('object,dp_bar,force_n\nplate,0.2,10\n"pl"ate,0.3,20\n', "line 3: malformed CSV row"),
    ("object,dp_bar,force_n\nplate,0.2,10\nplate,0.3,20,5\n", "line 3: 4 values for 3 columns"),
])
def test_a_malformed_row_is_refused_with_its_line(one_object, tmp_path, body, message):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    _one_line_error(_invoke("results", "import", str(p)), message)


def test_comments_only_before_the_header(tmp_path):
    from workbench.results import read_results_csv

    p = tmp_path / "r.csv"
    p.write_text("# measured today\nobject,dp,force\n#3,0.2,10\n\nplate,0.3,20\n")
    rows = read_results_csv(p)
    assert [(r["object"], r["line"]) for r in rows] == [("#3", 3), ("plate", 5)]



def _fields():
    from hypothesis import strategies as st

    return st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12).map(
        str.strip)


def test_csv_round_trip_of_arbitrary_text_property(tmp_path):
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from workbench.results import CSV_COLUMNS, read_results_csv, write_csv

    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.lists(st.fixed_dictionaries({c: _fields() for c in CSV_COLUMNS}), min_size=1, max_size=5))
    def round_trip(rows):
        p = tmp_path / "rt.csv"
        write_csv(p, CSV_COLUMNS, rows)
        back = [{k: v for k, v in r.items() if k != "line"} for r in read_results_csv(p)]
        kept = [r for r in rows if any(v for v in r.values())]  # an all-empty row is a blank line
        assert back == kept

    round_trip()


# -- stay inside the workspace ---------------------------------------------------------------------------------
def test_an_import_never_follows_a_symlink(fresh_home, shapes_dir, tmp_path):
    import shutil

    from workbench import datasets

    outside = tmp_path / "outside.stl"
    shutil.copy(shapes_dir / "square60.stl", outside)
    d = tmp_path / "in"
    d.mkdir()
    shutil.copy(shapes_dir / "plate.stl", d)
    (d / "linked.stl").symlink_to(outside)
    out = datasets.import_dir(d)
    assert out["imported"] == ["plate"]
    assert any("symbolic link" in s["error"] and s["file"].endswith("linked.stl") for s in out["skipped"])
    (d / "results.csv").symlink_to(tmp_path / "elsewhere.csv")
    with pytest.raises(Exception, match="symbolic link"):
        datasets.import_dir(d, name="again")


def test_export_force_needs_its_own_marker_and_is_all_or_nothing(one_object, tmp_path, monkeypatch):
    from workbench import datasets
    from workbench.errors import WorkbenchError
    from workbench.store import Store

    foreign = tmp_path / "docs"
    foreign.mkdir()
    (foreign / "objects.csv").write_text("file,name\nthesis.txt,x\n")
    (foreign / "thesis.txt").write_text("years of work")
    with pytest.raises(WorkbenchError, match="no .workbench-export marker"):
        datasets.export_dataset("mine", foreign, force=True)
    assert (foreign / "thesis.txt").read_text() == "years of work"

    def dies(*a, **k):
        raise OSError(28, "No space left on device")

    real = datasets.write_results_csv
    monkeypatch.setattr(datasets, "write_results_csv", dies)
    with pytest.raises(OSError):
        datasets.export_dataset("mine", tmp_path / "new")
    assert not (tmp_path / "new").exists() and not list(tmp_path.glob(".new.export-*"))
    monkeypatch.setattr(datasets, "write_results_csv", real)
    long_name = "n" * 5000
    with Store() as st:
        st.add_object("mine", long_name, next((one_object / "geometry").rglob("*.stl")))
    out = datasets.export_dataset("mine", tmp_path / "new")
    assert all(len(Path(o["geometry"]).name) < 120 for o in out["objects"])
    back = datasets.import_dir(tmp_path / "new", name="back")
    assert sorted(back["imported"]) == sorted([long_name, "plate"])


def test_doctor_finds_and_removes_unreferenced_geometry(one_object):
    from workbench import doctor
    from workbench.geometry import load

    from workbench.store import Store

    with Store() as st:  # an assessed part's copy is referenced by its assessment: never removed
        st.add_assessment({"source": "predict", "file": "lid.stl", "file_name": "lid.stl", "geometry_hash": "h",
                           "gripper": "default", "calibration": "c", "versions": "{}"}, [],
                          geometry_path=tmp_lid(one_object))
    stray = one_object / "geometry" / "zz" / ("f" * 64 + ".stl")
    stray.parent.mkdir(parents=True)
    stray.write_bytes(b"x" * 1000)  # as a killed import's copy
    rep = doctor.check()
    assert not rep["ok"] and any("belong to no object" in p for p in rep["problems"])
    rep = doctor.check(repair=True)
    assert rep["ok"] and not stray.exists()
    kept = list((one_object / "geometry").rglob("*.stl"))
    assert len(kept) == 2 and all(len(load(k).faces) > 0 for k in kept)


def tmp_lid(home):
    import trimesh

    p = home / "lid.stl"
    trimesh.creation.box((70, 70, 5)).export(p)
    return p


def test_place_refuses_a_part_too_large_before_any_work(tmp_path):
    import trimesh

    trimesh.creation.box((2700.0, 2900.0, 10.0)).export(tmp_path / "block.stl")  # metres read as mm
    res = _invoke("place", str(tmp_path / "block.stl"), "-m", "acs")
    assert res.exit_code == 2 and "too large to assess" in res.output and "Traceback" not in res.output


@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_ctrl_c_of_a_batch_ends_its_workers_without_waiting_for_their_parts(fresh_home, start):
    # SIGINT to the parent alone (a forked pool's workers ignore it): the batch's `with` ends them at once
    code = textwrap.dedent(f"""
        import time
        from workbench.executor import LocalExecutor
        with LocalExecutor(2, start={start!r}) as ex:
            it = ex.map_unordered(time.sleep, [120, 120])
            import threading
            def report():
                while ex._pool is None or len(ex._pool._processes) < 2:
                    time.sleep(0.05)
                print(*ex._pool._processes, flush=True)
            threading.Thread(target=report, daemon=True).start()
            list(it)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    pids = [int(x) for x in proc.stdout.readline().split()]
    assert len(pids) == 2 and all(_alive(p) for p in pids)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    assert time.monotonic() - t0 < 30
    deadline = time.monotonic() + 15
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids)
