"""`workbench history`: every assessment on record; `--scored`: their error on the parts measured since."""

from __future__ import annotations

import click

from .common import echo_json, fmt, json_option


@click.command()
@click.option("--part", default=None, help="Only this part: its file name, path as given, or content-hash prefix.")
@click.option("--since", default=None, help="Only from this date/time on (UTC): 2026-12-01, 2026-12-01T08:00, 7d.")
@click.option("--gripper", "-g", "gripper_name", default=None, help="Only this gripper.")
@click.option("--show", "show_id", type=int, default=None, metavar="ID", help="One assessment in full.")
@click.option("--scored", is_flag=True,
              help="Per method: RMSE, false and missed grasps on the measured parts assessed before.")
@click.option("--csv", "as_csv", is_flag=True, help="CSV, one line per assessment and method.")
@json_option
def history(part, since, gripper_name, show_id, scored, as_csv, as_json):
    """Every assessment made with `predict`, `place`, `report` and the TUI, oldest first.

    \b
    workbench history --since 7d
    workbench history --part bracket.stl --json
    workbench history --since 2026-12-01 --csv > assessments.csv
    workbench history --show 12
    workbench history --scored
    """
    from .. import history as hist

    if scored:
        out = hist.scored(gripper_name)
        if as_json:
            echo_json(out)
        else:
            _print_scored(out)
        return
    if show_id is not None:
        a = hist.assessments(ids=[show_id])
        if not a:
            from ..errors import WorkbenchError

            raise WorkbenchError(f"no assessment with id {show_id}")
        if as_json:
            echo_json(a[0].to_dict())
        else:
            _print_one(a[0])
        return
    rows = hist.assessments(part, since, gripper=gripper_name)
    if as_csv:
        import csv
        import sys

        w = csv.DictWriter(sys.stdout, fieldnames=hist.CSV_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(hist.csv_rows(rows))
        return
    if as_json:
        echo_json([a.to_dict() for a in rows])
        return
    if not rows:
        click.echo("no assessments on record" + (" match these filters" if part or since or gripper_name else ""))
        return
    _print_list(rows)


def _decisions(a) -> str:
    out = []
    for m in a.methods:
        if m.error:
            out.append(f"{m.method} error")
        else:
            said = m.decision or {True: "yes", False: "no", None: "-"}[m.graspable]
            out.append(f"{m.method} {fmt(m.c_combined, '.2f')} {said}")
    return ", ".join(out)


def _print_list(rows) -> None:
    from rich.table import Table

    from .common import console

    t = Table(title=f"{len(rows)} assessment{'s' if len(rows) != 1 else ''}", title_justify="left")
    for col in ("id", "time (UTC)", "part", "gripper", "via", "operator", "C and decision per method"):
        t.add_column(col, overflow="fold" if col.startswith("C") else "ellipsis",
                     justify="right" if col == "id" else "left")
    for a in rows:
        t.add_row(str(a.id), a.created.replace("+00:00", "").replace("T", " "), _plain(a.file_name),
                  a.gripper, a.source, _plain(a.operator), _plain(_decisions(a)))
    console().print(t)


def _plain(text: str):
    from rich.text import Text

    return Text(str(text))  # a file name like "[red]x.stl" is a name, not markup


def _print_one(a) -> None:
    from rich.table import Table

    from .common import console

    con = console()
    units = a.units or {}
    pose = a.pose or {}
    versions = a.versions or {}
    lines = [f"assessment {a.id} · {a.created} · {a.source} · operator {a.operator}",
             f"part {a.file} (sha256 {a.geometry_hash[:16]}…)"
             + (f", units {units.get('unit')} ({units.get('source')})" if units else "")
             + (f", pose {pose.get('name')} approach {pose.get('approach')}" if pose else ""),
             f"gripper {a.gripper} (calibration {a.calibration}) · Δp {fmt(a.dp_bar, 'g')} bar",
             "versions: workbench " + str(versions.get("workbench")) + "; " + ", ".join(
                 f"{k} {v}" for k, v in (versions.get("plugins") or {}).items())]
    for line in lines:
        con.print(_plain(line))
    t = Table(title_justify="left")
    for col in ("method", "C", "interval", "force N", "graspable", "decision", "error"):
        t.add_column(col, justify="left" if col in ("method", "error", "decision") else "right")
    for m in a.methods:
        iv = f"{m.c_low:.2f}–{m.c_high:.2f}" if m.c_low is not None else "-"
        t.add_row(m.method, fmt(m.c_combined), iv, fmt(m.force_n, ".1f"), fmt(m.graspable),
                  m.decision or "-", _plain(m.error or ""))
    con.print(t)


def _print_scored(out: dict) -> None:
    from rich.table import Table

    from .common import console

    con = console()
    if not out["n_parts"]:
        con.print("no measured part has been assessed before: register results for an assessed part "
                  "(`workbench results add`) to score the predictions")
        return
    t = Table(title=f"predicted vs measured on {out['n_parts']} of your parts", title_justify="left")
    for col in ("method", "parts", "RMSE C", "false grasps", "missed grasps", "running RMSE (last 5)"):
        t.add_column(col, justify="left" if col in ("method",) else "right")
    for name, s in out["methods"].items():
        t.add_row(name, str(s["n"]), f"{s['rmse']:.3f}", str(s["false_grasps"]), str(s["missed_grasps"]),
                  " ".join(f"{x:.3f}" for x in s["running_rmse"][-5:]))
    con.print(t)
    con.print("false grasp: said grasp, measured below the threshold (the part would drop); missed grasp: said "
              "reject, measured at or above it")


COMMANDS = [history]
