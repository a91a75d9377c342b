"""`workbench methods`, `workbench grippers`: what is registered; `workbench info FILE`: what a part file holds."""

from __future__ import annotations

import click

from .common import echo_json, json_option, units_option
from .partopts import tolerance_option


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


@click.command()
@click.argument("file", type=click.Path())
@units_option
@tolerance_option
@json_option
def info(file, units, tolerance_mm, as_json):
    """What FILE holds: its format, length unit (and where it came from), bodies with their sizes in mm, and the
    part's resting poses on a table (the `--body` and `--approach stable:N` choices of predict, grid and place)."""
    from pathlib import Path

    from .. import geometry, poses
    from ..errors import WorkbenchError

    raw = geometry.read(file, tolerance_mm)
    factor, unit_rec, _ = geometry.resolve_units(raw, units)  # load below warns if --units disagrees
    bodies = geometry.bodies(raw)
    for b in bodies:
        b["extent_mm"] = [x * factor for x in b.pop("extent")]
    geom = geometry.load(file, units, tolerance_mm=tolerance_mm, check_pose=False)
    out = {"file": file, "format": Path(file).suffix.lower().lstrip("."), "units": unit_rec,
           "kind": "mesh" if geom.is_mesh else "point cloud",
           "triangles": int(len(geom.faces)) if geom.is_mesh else 0, "points": int(len(geom.vertices)),
           "extent_mm": [float(x) for x in geom.extent_mm], "bodies": bodies, "poses": [], "poses_note": None}
    if raw.meta.get("zip_member"):
        out["zip_member"] = raw.meta["zip_member"]
    if geom.is_mesh:
        notes: list[str] = []
        try:
            found = poses.resting_poses(geom, notes)
        except WorkbenchError as exc:
            found, notes = [], [str(exc)]
        out["poses_note"] = notes[0] if notes else None
        for p in found:
            if p.probability < poses.POSES_MIN_PROBABILITY:
                continue
            d = p.to_dict()
            d["face_up_mm"] = list(poses.footprint_mm(geom, p))
            d["nearest_axis"] = poses.nearest_axis(p.approach)
            out["poses"].append(d)
    if as_json:
        echo_json(out)
        return
    from rich.table import Table

    from .common import console

    con = console()
    src = {"file": "declared in the file", "option": "from --units", "assumed": "assumed, the format has none"}
    x, y, z = out["extent_mm"]
    what = f"{out['triangles']} triangles" if geom.is_mesh else f"{out['points']} points"
    con.print(f"{file}: {out['format']} {out['kind']}, {what}, {x:.1f} × {y:.1f} × {z:.1f} mm; "
              f"unit {unit_rec['unit']} ({src[unit_rec['source']]})" +
              (f"; from {out['zip_member']} in the zip" if out.get("zip_member") else ""))
    t = Table("body", "name", "triangles", "size mm (x × y × z)", title="bodies (--body N; default all, merged)",
              title_justify="left")
    for b in bodies:
        bx, by, bz = b["extent_mm"]
        t.add_row(str(b["index"]), b["name"], str(b["triangles"]), f"{bx:.1f} × {by:.1f} × {bz:.1f}")
    con.print(t)
    if out["poses"]:
        t = Table("approach", "probability", "face up mm", "height mm", "gripper from (file's axes)",
                  title=f"resting poses on a table (≥ {poses.POSES_MIN_PROBABILITY:.0%})", title_justify="left")
        for p in out["poses"]:
            a = p["approach"]
            t.add_row(p["name"], f"{p['probability']:.1%}", f"{p['face_up_mm'][0]:.0f} × {p['face_up_mm'][1]:.0f}",
                      f"{p['face_up_mm'][2]:.1f}", p["nearest_axis"] or f"{a[0]:.2f},{a[1]:.2f},{a[2]:.2f}")
        con.print(t)
    if out["poses_note"]:
        con.print(out["poses_note"])


COMMANDS = [methods, grippers, info]
