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
    res = _invoke("predict", str(shapes_dir / "plate.stl"), "-m", "cpd")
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
