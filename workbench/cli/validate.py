"""`workbench validate`: honest accuracy of every method (leave-one-out, and validation objects when measured)."""

from __future__ import annotations

import click

from .common import echo_json, fmt, gripper_option, json_option


@click.command()
@gripper_option
@click.option("--dataset", "-d", default=None, help="Dataset (default: every dataset with results).")
@click.option("--method", "-m", "methods", multiple=True, help="Method to validate (repeatable; default: all).")
@click.option("--fast", is_flag=True, help="Each method's smaller search space, where it has one.")
@click.option("--objects/--no-objects", "show_objects", default=True, show_default=True,
              help="Show the per-object table.")
@click.option("--gate/--no-gate", default=True, show_default=True,
              help="Gate every method with the permeability check at the porous-area diameter, as predict does.")
@click.option("--intervals", "interval_folds", type=int, default=5, show_default=True,
              help="K for the K-fold conformal interval inside each leave-one-out fold (0: no intervals).")
@click.option("--level", type=float, default=0.9, show_default=True, help="Interval coverage level.")
@click.option("--save-intervals", is_flag=True,
              help="Store each method's conformal half-width (from all leave-one-out residuals) in the gripper.")
@json_option
def validate(gripper_name, dataset, methods, fast, show_objects, gate, interval_folds, level, save_intervals, as_json):
    """Leave-one-out on the training objects (every fit and parameter search redone without the held-out
    object) and, when validation objects have results, train on training and predict validation."""
    from .. import gripper as gripper_mod
    from .. import validate as val
    from ..progress import rich_progress

    g = gripper_mod.get(gripper_name)
    with rich_progress(f"validating for {g.name}", enabled=None if not as_json else False) as progress:
        res = val.validate(g, dataset, list(methods) or None, fast=fast, progress=progress, gate=gate,
                           interval_folds=interval_folds, level=level)
    if save_intervals:
        ivs = {n: {"q_c": m["interval_q_c"], "level": level, "n": m["interval_n"]}
               for n, m in res["methods"].items() if m.get("interval_q_c") is not None}
        g.intervals = {**g.intervals, **ivs}
        res["saved_intervals"] = {"path": str(gripper_mod.save(g)), "methods": sorted(ivs)}
    if as_json:
        echo_json(res)
        return
    _print(res, g, show_objects)


def _print(res, g, show_objects) -> None:
    import sys

    from rich.table import Table
    from rich.text import Text

    from .. import plots
    from .common import console

    con = console()
    t = Table(title=f"validation for {g.name}: {res['n_training']} training, {res['n_validation']} validation "
                    f"objects{' (--fast)' if res['fast'] else ''}, {res['seconds']:.1f} s", title_justify="left")
    for c in ("method", "fit RMSE N", "LOO RMSE N", "LOO FP/FN", "cons. FP/FN", "coverage", "val RMSE N",
              "val FP/FN", "s"):
        t.add_column(c, justify="left" if c == "method" else "right")
    for name, m in res["methods"].items():
        if m.get("error"):
            t.add_row(name, f"[red]{m['error']}[/]", "", "", "", "", "", "", "")
            continue
        v = m.get("validation") or {}
        cons = m.get("conservative") or {}
        t.add_row(name, fmt(m["rmse_n"], ".1f"), fmt(m["loo_rmse_n"], ".1f"),
                  f"{m['false_positives']}/{m['false_negatives']}",
                  f"{cons['false_positives']}/{cons['false_negatives']}" if cons else "-",
                  fmt(cons.get("coverage"), ".0%"), fmt(v.get("rmse_n"), ".1f"),
                  f"{v['false_positives']}/{v['false_negatives']}" if v else "-", fmt(m.get("seconds"), ".1f"))
    con.print(t)
    for lo in res.get("validation_left_out") or []:
        con.print(f"[yellow]validation object {lo['object']} left out: the same geometry is a training object "
                  f"({', '.join(lo['same_geometry_as'])})[/]")
    ok = {n: m for n, m in res["methods"].items() if not m.get("error")}
    if show_objects and ok:
        first = next(iter(ok.values()))
        o = Table(title="per object (LOO / validation predictions; force in N at the maximum Δp)",
                  title_justify="left")
        o.add_column("object")
        o.add_column("category")
        o.add_column("measured N", justify="right")
        for n in ok:
            o.add_column(f"{n} N", justify="right")
        for i, row in enumerate(first["per_object"]):
            cells = [row["name"], row["category"], fmt(row["measured_force_n"], ".0f")]
            for m in ok.values():
                r = m["per_object"][i]
                val = fmt(r["predicted_force_n"], ".0f", none="-") if r["predicted_force_n"] is not None else \
                    {True: "grasp", False: "no", None: "-"}[r["predicted_graspable"]]
                if r["outcome"] in ("FP", "FN"):
                    val = f"[red]{val} {r['outcome']}[/]"
                cells.append(val)
            o.add_row(*cells)
        con.print(o)
    colour = sys.stdout.isatty()
    for name, m in ok.items():
        rows = [r for r in m["per_object"] if r["predicted_c"] is not None]
        if not rows:
            continue
        text = plots.scatter_text([r["measured_c"] for r in rows], [r["predicted_c"] for r in rows],
                                  threshold=g.threshold_c, width=min(max(60, con.width), 80), height=24,
                                  color=colour, title=f"{name}: leave-one-out predicted vs measured C_combined")
        con.print(Text.from_ansi(text))


COMMANDS = [validate]
