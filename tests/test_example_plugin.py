"""The example third-party plugin (examples/workbench-coverage) installs from its own pyproject.toml, is found
through its entry point like any package, predicts, and passes the conformance kit with its own tests."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from test_calibrate import tiny_dataset  # noqa: F401 - fixture

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "workbench-coverage"


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """The example installed by pip (its build backend, its entry point) into a folder of its own."""
    tmp = tmp_path_factory.mktemp("example")
    src = tmp / "src"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = tmp / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(target),
                        str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert list(target.glob("workbench_coverage-*.dist-info/entry_points.txt"))
    return {"PYTHONPATH": str(target) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def test_the_installed_example_is_listed_and_predicts(installed, cli, tiny_dataset, shapes_dir):  # noqa: F811
    env = {**installed, "WORKBENCH_HOME": str(tiny_dataset)}
    r = cli("methods", "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert "coverage" in [m["name"] for m in json.loads(r.stdout)]
    r = cli("predict", shapes_dir / "plate.stl", "-m", "coverage", "--json", env=env)
    assert r.returncode == 0, r.stderr
    p = json.loads(r.stdout)[0]["predictions"]["coverage"]
    assert p["error"] is None and p["details"]["covered"] == 1.0 and 0 < p["c_combined"] < 1
    assert p["details"]["summary"] == "covers 100% of the disc"


def test_the_example_passes_the_conformance_kit_in_its_own_tests(installed, tmp_path):
    env = {**os.environ, **installed}
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", str(EXAMPLE / "tests")],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "5 passed" in r.stdout
