"""`workbench methods`, `workbench grippers`: what is registered."""

from __future__ import annotations

import click

from .common import echo_json, json_option


@click.command()
@json_option
def methods(as_json):
    """List the registered prediction methods."""
    from ..plugins import get_manager

    rows = []
    for name, cls in get_manager().methods().items():
        rows.append({"name": name, "description": cls.description, "needs_training": cls.needs_training,
                     "module": cls.__module__, "params": cls.default_params()})
    if as_json:
        echo_json(rows)
        return
    from rich.table import Table

    from .common import console

    t = Table("method", "description", "training", "plugin")
    for r in rows:
        t.add_row(r["name"], r["description"], "yes" if r["needs_training"] else "no", r["module"])
    console().print(t)


@click.command()
@json_option
def grippers(as_json):
    """List the gripper configurations."""
    from .. import gripper as gripper_mod

    rows, broken = [], []
    for g in gripper_mod.available(broken).values():
        d = g.to_dict()
        d["calibrated_methods"] = sorted(d.pop("methods", {}))
        d["path"] = g.path
        rows.append(d)
    for exc in broken:  # a file that cannot be used is not listed; say so rather than leave it out silently
        click.echo(f"workbench: warning: skipped {exc}", err=True)
    if as_json:
        echo_json(rows)
        return
    from rich.table import Table

    from .common import console

    t = Table("gripper", "D mm", "porous mm", "A_tmax mm²", "Δp max bar", "threshold C", "calibrated", "file")
    for r in rows:
        t.add_row(r["name"], f"{r['diameter_mm']:g}", f"{r['porous_diameter_mm']:g}", f"{r['a_tmax_mm2']:.0f}",
                  f"{r['dp_max_bar']:g}", f"{r['threshold_c']:g}", ", ".join(r["calibrated_methods"]) or "-", r["path"])
    console().print(t)


COMMANDS = [methods, grippers]
