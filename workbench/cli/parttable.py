"""What `workbench predict` prints: per part the recommendation first, then every method with its interval; for a
batch one line per part (on screen and with --csv), and the files a folder held that are no parts, with why."""

from __future__ import annotations

from pathlib import Path

from .. import recommendation as rec_mod
from ..methods import GATE, INTERVAL_LEVEL, SUMMARY
from .common import fmt

BATCH_FIELDS = ["file", "method", "decision", "c_combined", "interval_low", "interval_high", "force_n",
                "required_dp_bar", "warnings", "error", "reason"]


def parts_and_skipped(paths) -> tuple[list[str], list[tuple[str, str]]]:
    """The parts to predict and the folder entries that are not, each with the reason (hidden files stay out)."""
    from ..plugins import get_manager

    exts = set(get_manager().formats())
    parts, skipped = [], []
    for p in map(Path, paths):
        if not p.is_dir():
            parts.append(str(p))
            continue
        for f in sorted(p.iterdir()):
            if f.name.startswith("."):
                continue
            if f.is_dir():
                skipped.append((str(f), "a folder (folders are not searched)"))
            elif f.suffix.lower().lstrip(".") in exts:
                parts.append(str(f))
            else:
                skipped.append((str(f), f"unsupported format {f.suffix or '(no extension)'}"))
    return parts, skipped


def _p(res, name):
    return (res.get("predictions") or {}).get(name) or {}


def recommendation_line(res: dict, g, mass_kg: float | None = None, safety: float = 2.0) -> tuple[str, dict | None]:
    """The first line of a part's table (rich markup) and the recommendation it shows."""
    rec = rec_mod.recommend(res, g)
    if rec is None:
        return "[red]no recommendation[/]: no method with a validated interval answered", None
    colour = {"grasp": "green", "test": "yellow", "reject": "red"}.get(rec.get("decision"), "white")
    t = g.threshold_c
    parts = [f"[b]{rec['method']}[/]", f"[b {colour}]{rec.get('decision') or '-'}[/]",
             f"C {rec_mod.c_text(rec.get('c_combined'), t)}", f"interval {rec_mod.interval_text(rec.get('interval'), t)}",
             f"{fmt(rec.get('force_n'), '.1f')} N"]
    if mass_kg is not None:
        dp = rec_mod.required_dp_bar(rec.get("c_combined"), mass_kg, safety, g)
        refused = rec_mod.mass_refused(dp, g)
        parts.append(f"Δp for {mass_kg:g} kg × {safety:g}: " + (
            f"[red]{rec_mod.dp_text(dp, g)} (over Δp_max {g.dp_max_bar:g} bar: refused)[/]" if refused
            else f"{rec_mod.dp_text(dp, g)} bar"))
        rec["required_dp_bar"] = dp
    return "recommended: " + " · ".join(parts), rec


def print_part(res: dict, g, mass_kg: float | None = None, safety: float = 2.0) -> None:
    """Warnings, then the recommendation line and its reason, then the table of every method."""
    from rich.markup import escape
    from rich.table import Table

    from .common import console

    con = console()
    s = res["grid"]
    dp = next((p["dp_bar"] for p in res["predictions"].values()), g.dp_max_bar)
    con.print(f"[b]{escape(str(res['file']))}[/] · {g.name} · Δp {dp:g} bar · {res['seconds']:.2f} s")
    for w in res.get("warnings") or []:
        con.print(f"[yellow]warning:[/] {escape(w)}")
    line, rec = recommendation_line(res, g, mass_kg, safety)
    con.print(line)
    if rec:
        con.print(f"  [dim]{escape(rec['reason'])}[/]")
    t = Table(title_justify="left")
    cols = ["method", "C", "interval", "force N", "graspable", "decision"] + (["Δp req"] if mass_kg else []) + \
        ["note", "s"]
    for col in cols:
        t.add_column(col, justify="left" if col in ("method", "note") else "right",
                     overflow="fold" if col == "note" else "ellipsis")
    first = rec["method"] if rec else None
    order = ([first] if first in res["predictions"] else []) + [n for n in res["predictions"] if n != first]
    for name in order:
        p = res["predictions"][name]
        label = f"★ {name}" if name == first else name
        if p["error"]:
            t.add_row(label, "-", "-", "-", "[red]error[/]", "-", *(["-"] if mass_kg else []),
                      f"[red]{escape(p['error'])}[/]", fmt(p["seconds"], ".2f"))
            continue
        grasp = {True: "[green]yes[/]", False: "[red]no[/]", None: "-"}[p["graspable"]]
        extra = []
        if mass_kg:
            extra = [rec_mod.dp_text(rec_mod.required_dp_bar(p["c_combined"], mass_kg, safety, g), g)]
        t.add_row(label, rec_mod.c_text(p["c_combined"], g.threshold_c),
                  rec_mod.interval_text(p.get("interval"), g.threshold_c), fmt(p["force_n"], ".1f"), grasp,
                  p.get("decision") or "-", *extra, escape(_note(p)), fmt(p["seconds"], ".2f"))
    con.print(t)
    con.print(f"permeable: {s['s_a_permeability']:.1%} of the {g.diameter_mm:g} mm disc, "
              f"{s['s_a_permeability_porous']:.1%} of the {g.porous_diameter_mm:g} mm porous area "
              f"({s['n_perm']}/{s['n_total']} cells of {s['d_grid_mm']:g} mm)")
    if res.get("openings"):
        from ..openings import summary

        con.print(f"openings: {escape(summary(res['openings']))}")


def _note(p) -> str:
    """One short line per method: the gate if it closed, else the method's own `summary`, else a number."""
    gate = p["details"].get(GATE)
    if gate and not gate["passed"]:
        return "gated: " + (gate.get("reason") or f"porous area {gate['s_a_permeability_porous']:.0%} open")
    if gate and gate.get("leak"):
        return str(gate["leak"])
    if p["details"].get(SUMMARY):
        return str(p["details"][SUMMARY])
    for k, v in p["details"].items():
        if isinstance(v, (int, float)) and not isinstance(v, bool) and k != INTERVAL_LEVEL:
            return f"{k}={fmt(v)}"
    return ""


def batch_row(res: dict, g, mass_kg: float | None = None, safety: float = 2.0) -> dict:
    """One part as one row: its recommendation (or its error)."""
    row = dict.fromkeys(BATCH_FIELDS, "")
    row["file"] = res["file"]
    row["warnings"] = " | ".join(res.get("warnings") or [])
    if "error" in res:
        row["error"] = res["error"]
        return row
    rec = rec_mod.recommend(res, g)
    if rec is None:
        row["error"] = "no method with a validated interval answered"
        return row
    iv = rec.get("interval") or [None, None]
    dp = rec_mod.required_dp_bar(rec.get("c_combined"), mass_kg, safety, g) if mass_kg else None
    row.update(method=rec["method"], decision=rec.get("decision") or "", c_combined=rec.get("c_combined"),
               interval_low=iv[0], interval_high=iv[1], force_n=rec.get("force_n"), required_dp_bar=dp,
               reason=rec["reason"])
    return row


def print_batch(rows: list[dict], g, skipped: list[tuple[str, str]], mass_kg: float | None = None) -> None:
    from rich.markup import escape
    from rich.table import Table

    from .common import console

    t = Table(title=f"{len(rows)} parts · {g.name}", title_justify="left")
    for col in ("file", "method", "decision", "C", "interval", "Δp req" if mass_kg else "force N", "note"):
        t.add_column(col, justify="right" if col in ("C", "interval", "Δp req", "force N") else "left",
                     overflow="fold" if col in ("note", "file") else "ellipsis")
    thr = g.threshold_c
    for r in rows:
        name = Path(r["file"]).name
        if r["error"]:
            t.add_row(escape(name), "-", "[red]error[/]", "-", "-", "-", f"[red]{escape(r['error'])}[/]")
            continue
        colour = {"grasp": "green", "test": "yellow", "reject": "red"}.get(r["decision"], "white")
        iv = None if r["interval_low"] in ("", None) else [r["interval_low"], r["interval_high"]]
        last = (rec_mod.dp_text(r["required_dp_bar"], g) if mass_kg else fmt(r["force_n"], ".1f"))
        t.add_row(escape(name), r["method"], f"[{colour}]{r['decision'] or '-'}[/]", rec_mod.c_text(r["c_combined"], thr),
                  rec_mod.interval_text(iv, thr), last, "[yellow]warning[/]: " + escape(r["warnings"]) if r["warnings"] else "")
    console().print(t)
    for path, why in skipped:
        console().print(f"skipped {escape(path)}: {why}")


def write_csv(rows: list[dict], path) -> None:
    import csv
    import io

    from ..atomic import write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=BATCH_FIELDS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in BATCH_FIELDS})
    write_text(path, buf.getvalue())
