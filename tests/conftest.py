"""Shared fixtures: every test session works in its own throw-away workspace."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="session", autouse=True)
def _workspace(tmp_path_factory):
    home = tmp_path_factory.mktemp("workbench-home")
    os.environ["WORKBENCH_HOME"] = str(home)
    yield home


@pytest.fixture
def fresh_home(tmp_path, monkeypatch):
    """A workspace of its own for one test."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("WORKBENCH_HOME", str(home))
    return home


def run_cli(*args, env=None, input=None, timeout=300):
    """Run the real `workbench` command in a subprocess; returns CompletedProcess with text output."""
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "workbench", *map(str, args)], capture_output=True, text=True,
                          env=e, input=input, timeout=timeout)


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture(scope="session")
def shapes_dir(tmp_path_factory) -> Path:
    """A few simple test parts written as files."""
    import trimesh

    d = tmp_path_factory.mktemp("shapes")
    trimesh.creation.box((200, 200, 10)).export(d / "plate.stl")
    trimesh.creation.box((60, 60, 10)).export(d / "square60.stl")
    return d


def install_plugin(where: Path, module: str, source: str) -> dict:
    """'Install' a plugin as a separate package would be: a module plus a dist-info with a `workbench` entry
    point, on a PYTHONPATH the returned env extends."""
    (where / f"{module}.py").write_text(source)
    dist = where / f"{module}-1.0.dist-info"
    dist.mkdir(exist_ok=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module.replace('_', '-')}\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(f"[workbench]\n{module} = {module}\n")
    return {"PYTHONPATH": str(where) + os.pathsep + os.environ.get("PYTHONPATH", "")}
