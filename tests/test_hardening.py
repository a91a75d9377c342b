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

from workbench.cli import cli as root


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


def _invoke(*args):
    from workbench.cli import _load_commands

    _load_commands()
    return CliRunner().invoke(root, list(args), catch_exceptions=False)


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
