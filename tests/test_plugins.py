"""Plugins load through entry points like a third-party package; every hook is documented and tested."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pluggy
import pytest

from workbench import hookspecs
from workbench.plugins import Manager

ROOT = Path(__file__).resolve().parent.parent
HOOKS = [n for n in dir(hookspecs) if n.startswith("workbench_")]


def test_builtin_plugins_load_through_entry_points():
    m = Manager()
    assert "permeability" in m.methods()
    assert {"stl", "obj", "ply", "off", "pcd", "xyz", "csv"} <= set(m.formats())
    assert {"raster", "sampled"} <= set(m.grid_builders())
    names = m.plugin_names()
    assert "permeability" in names  # the entry-point name, as for a third-party plugin


def test_methods_are_listed_in_a_fixed_order_whatever_the_install_order():
    """Pre-filter first, the paper's methods, those beyond it, combiners last; ties by name."""
    methods = Manager().methods()
    names = list(methods)
    assert names[:3] == ["permeability", "acs", "cpd"] and names[-1] == "ensemble"
    keys = [(cls.order, name) for name, cls in methods.items()]
    assert keys == sorted(keys)


@pytest.fixture
def throwaway_plugin(tmp_path):
    """A separately 'installed' package: a module plus a dist-info with a `workbench` entry point."""
    from conftest import install_plugin

    install_plugin(tmp_path, "throwaway_wb", textwrap.dedent('''
        import click
        from workbench.hookspecs import hookimpl
        from workbench.methods import Method

        class Half(Method):
            name = "half"
            description = "always C = 0.5"
            def predict(self, grid, gripper, state=None, dp_bar=None):
                return self.answer(0.5, gripper, dp_bar, {"cells": int(grid.inside_mask.sum())})

        @click.command()
        def hello():
            """say hello"""
            click.echo("hello from a plugin")

        @hookimpl
        def workbench_register_methods(register):
            register(Half)

        @hookimpl
        def workbench_register_commands(cli):
            cli.add_command(hello)
    '''))
    return tmp_path


def test_throwaway_plugin_is_listed_and_used(throwaway_plugin, shapes_dir):
    from conftest import run_cli as cli  # the real command in a new process: what a user's install does

    env = {"PYTHONPATH": str(throwaway_plugin) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    r = cli("methods", "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert "half" in [m["name"] for m in json.loads(r.stdout)]
    r = cli("predict", shapes_dir / "plate.stl", "--method", "half", "--json", env=env)
    assert r.returncode == 0, r.stderr
    p = json.loads(r.stdout)[0]["predictions"]["half"]
    assert p["c_combined"] == 0.5
    assert p["force_n"] == pytest.approx(0.5 * 0.42 * 0.1 * 17671.46, rel=1e-4)
    r = cli("hello", env=env)
    assert r.stdout.strip() == "hello from a plugin"
    r = cli("methods", "--json")  # without it installed, it is gone
    assert "half" not in [m["name"] for m in json.loads(r.stdout)]


def test_misspelt_hook_fails_loudly():
    class Bad:
        @hookspecs.hookimpl
        def workbench_register_method(self, register):  # missing 's'
            pass

    m = Manager()
    with pytest.raises(pluggy.PluginValidationError):
        m.register(Bad())


def test_registered_plugin_at_runtime_adds_a_format(tmp_path):
    import numpy as np

    from workbench.geometry import Geometry

    class Fmt:
        @hookspecs.hookimpl
        def workbench_register_formats(self, register):
            register("tri3", lambda path: Geometry(np.array([[0, 0, 0], [9, 0, 0], [0, 9, 0.0]]), np.array([[0, 1, 2]])))

    m = Manager()
    m.register(Fmt())
    assert "tri3" in m.formats()


def test_shape_and_grid_builder_hooks_register():
    class P:
        @hookspecs.hookimpl
        def workbench_register_shapes(self, register):
            register("unit-box", lambda: __import__("trimesh").creation.box((1, 1, 1)))

        @hookspecs.hookimpl
        def workbench_register_grid_builders(self, register):
            register("nothing", lambda geom, params, progress=None: None)

    m = Manager()
    m.register(P())
    assert "unit-box" in m.shapes() and "nothing" in m.grid_builders()


@pytest.mark.parametrize("hook", HOOKS)
def test_every_hook_is_documented(hook):
    assert f"## {hook}(" in (ROOT / "docs" / "plugins.md").read_text()
    assert getattr(hookspecs, hook).__doc__


@pytest.mark.parametrize("hook", HOOKS)
def test_every_hook_is_tested(hook):
    here = Path(__file__).read_text()
    assert re.search(rf"def {hook}\(", here), f"no test plugin implements {hook}"


def test_core_never_imports_a_method_plugin():
    pat = re.compile(r"^\s*(from|import)\s+(plugins|workbench_[a-z_]+)\b", re.M)
    offenders = [str(p) for p in (ROOT / "workbench").rglob("*.py") if pat.search(p.read_text())]
    assert offenders == []


def test_a_second_plugin_registering_an_existing_method_name_fails_naming_both():
    from workbench.errors import WorkbenchError
    from workbench.methods import Method

    class Acs(Method):
        name = "acs"
        description = "a second acs"

    class Imposter:
        @hookspecs.hookimpl
        def workbench_register_methods(self, register):
            register(Acs)

    m = Manager()
    m.register(Imposter(), name="imposter")
    with pytest.raises(WorkbenchError, match=r"'acs' is registered by two plugins: acs \(workbench_acs\) and imposter"):
        m.methods()


def test_an_installed_duplicate_method_is_a_one_line_error(tmp_path, cli):
    from conftest import install_plugin

    env = install_plugin(tmp_path, "dup_wb", textwrap.dedent('''
        import workbench

        class Perm(workbench.Method):
            name = "permeability"
            description = "a copy"

        @workbench.hookimpl
        def workbench_register_methods(register):
            register(Perm)
    '''))
    r = cli("methods", env=env)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "'permeability' is registered by two plugins" in r.stderr and "dup_wb" in r.stderr


def test_the_package_exports_what_a_plugin_needs():
    import workbench
    from workbench.hookspecs import hookimpl
    from workbench.methods import Method

    assert workbench.hookimpl is hookimpl and workbench.Method is Method
    with pytest.raises(AttributeError):
        workbench.no_such_thing  # noqa: B018
