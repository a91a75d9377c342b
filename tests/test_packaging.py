"""The product as a user installs it: a wheel (not the source tree) in a fresh virtual environment.

The fresh environment gets the wheel with `--no-deps`; its third-party dependencies come from the environment the
tests run in (a .pth line added after the install), so nothing is downloaded but the build backend (pip caches it).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
IGNORE = shutil.ignore_patterns(".git", ".venv", "__pycache__", "build", "dist", "*.egg-info", ".pytest_cache",
                                ".hypothesis", "tests", "benchmarks")


def _run(args, **kw):
    r = subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=300, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, args))}\n{r.stdout}\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, workbench script, site-packages) of a fresh venv holding only the built wheel."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE)  # a clean copy: the build never writes into the worktree
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", tmp / "dist", src])
    (wheel,) = (tmp / "dist").glob("grip_workbench-*.whl")
    venv = tmp / "venv"
    _run([getattr(sys, "_base_executable", sys.executable), "-m", "venv", "--without-pip", venv])
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--quiet", wheel])
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    # the dependencies only, added after the install (so pip never sees the developers' editable install there)
    (site / "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return python, venv / "bin" / "workbench", site


def _env(tmp_path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["WORKBENCH_HOME"] = str(tmp_path / "home")
    return env


def test_the_wheel_imports_from_itself_and_ships_its_data(installed, tmp_path):
    python, _, site = installed
    r = _run([python, "-c", "import workbench, workbench_acs; print(workbench.__file__); print(workbench_acs.__file__)"],
             cwd=tmp_path, env=_env(tmp_path))
    assert all(line.startswith(str(site)) for line in r.stdout.split())
    for data in ("grippers/default.toml", "manifests/paper-training.toml", "manifests/validation.toml",
                 "examples/plate.stl", "tui/app.tcss", "templates/report.html.j2"):
        assert (site / "workbench" / data).is_file(), data


def test_the_installed_workbench_finds_its_manifests_and_predicts_a_shipped_example(installed, tmp_path):
    """Out of the box: the paper's manifests ship in the package (the first-use build failed without them; the
    build itself is test_datasets') and `workbench predict` answers for the shipped plate, a 180 mm square
    covering the 150 mm gripper."""
    _, workbench, site = installed
    env = _env(tmp_path)
    shipped = {d["name"]: d for d in json.loads(_run([workbench, "dataset", "list", "--json"], cwd=tmp_path,
                                                     env=env).stdout)}
    assert shipped["paper-training"]["n_objects"] == 31 and shipped["validation"]["n_objects"] == 23
    assert shipped["paper-training"]["manifest"].startswith(str(site))
    r = _run([workbench, "predict", site / "workbench" / "examples" / "plate.stl", "-m", "permeability", "-m", "acs",
              "--json"], cwd=tmp_path, env=env)
    (part,) = json.loads(r.stdout)
    assert part["grid"]["s_a_permeability"] == 0.0
    acs = part["predictions"]["acs"]
    assert acs["error"] is None and acs["graspable"] is True and 0.25 < acs["c_combined"] < 0.35
