"""`workbench predict FILE --poses`: every resting pose of a part, one row each, and the best."""

from __future__ import annotations

import click

from .common import echo_json, fmt


def predict_poses(files, g, meths, dp_bar, read, as_json, options) -> None:
    from .. import assess
    from ..errors import WorkbenchError
    from ..progress import rich_progress

    out, failed = [], 0
    for path in files:
        try:
            with rich_progress(f"{path}", enabled=None if not as_json else False) as progress:
                res = assess.assess_poses(path, g, meths, dp_bar, read, options, progress)
        except WorkbenchError as exc:
            failed += 1
            click.echo(f"workbench: error: {exc}", err=True)
            out.append({"file": path, "error": str(exc)})
            continue
        for w in res.get("warnings", []):
            click.echo(f"workbench: warning: {w}", err=True)
        out.append(res)
        if not as_json:
            print_poses(res, g)
    if as_json:
        echo_json(out)
    if failed:
        raise SystemExit(2)


def print_poses(res, g) -> None:
    from rich.table import Table

    from .common import console

    rows = res["poses"]
    names = list(rows[0]["predictions"]) if rows else []
    u = res["units"]
    t = Table(title=f"{res['file']} · {g.name} · resting poses (≥ {res['min_probability']:.0%}) · "
                    f"units {u['unit']} ({u['source']}) · {res['seconds']:.2f} s", title_justify="left")
    for col in ("pose", "probability", "face up mm", "height mm", *names):
        t.add_column(col, justify="left" if col == "pose" else "right")
    for i, r in enumerate(rows):
        cells = []
        for n in names:
            p = r["predictions"][n]
            if p.get("error"):
                cells.append("[red]error[/]")
                continue
            mark = {True: "[green]yes[/]", False: "[red]no[/]", None: "-"}[p["graspable"]]
            cells.append(f"{fmt(p['c_combined'])} {mark}")
        long_, short, height = r["face_up_mm"]
        best = " [bold]← best[/]" if i == res["best"] else ""
        t.add_row(f"{r['pose']['name']}{best}", f"{r['pose']['probability']:.1%}", f"{long_:.0f} × {short:.0f}",
                  f"{height:.1f}", *cells)
    console().print(t)
    if res["best"] is not None:
        b = rows[res["best"]]
        a = b["pose"]["approach"]
        console().print(f"best: {b['pose']['name']} (gripper from the file's {a[0]:.2f},{a[1]:.2f},{a[2]:.2f}; "
                        f"use --approach {b['pose']['name']} for its full table)")
