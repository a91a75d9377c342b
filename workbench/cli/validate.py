"""`workbench validate`: honest accuracy of every method (leave-one-out, and validation objects when measured)."""

from __future__ import annotations

import click

from .common import echo_json, fmt, gripper_option, json_option

DECISION_STYLE = {"grasp": "green", "test": "yellow", "reject": "red"}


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
        ivs = val.stored_intervals(res, level)
        g.intervals = val.merge_intervals(g.intervals, ivs, res.get("recommended"))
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
    rec = (res.get("recommended") or {}).get("method")
    for c in ("method", "fit RMSE N", "LOO RMSE N", "LOO FP/FN", "grasp/test/reject", "false grasp",
              "graspable→grasp", "ungraspable→reject", "coverage", "width C", "val RMSE N", "val FP/FN", "s"):
        t.add_column(c, justify="left" if c == "method" else "right")
    for name, m in res["methods"].items():
        if m.get("error"):
            t.add_row(name, f"[red]{m['error']}[/]", *[""] * 11)
            continue
        v = m.get("validation") or {}
        d = m.get("decisions") or {}
        iv = m.get("intervals") or {}
        t.add_row(f"[bold]{name} *[/]" if name == rec else name, fmt(m["rmse_n"], ".1f"), fmt(m["loo_rmse_n"], ".1f"),
                  f"{m['false_positives']}/{m['false_negatives']}",
                  f"{d['grasp']}/{d['test']}/{d['reject']}" if d.get("n") else "-",
                  (f"[red]{d['false_grasps']}[/]" if d["false_grasps"] else "0") if d.get("n") else "-",
                  f"{d['graspable_grasp']}/{d['n_graspable']}" if d.get("n") else "-",
                  f"{d['ungraspable_reject']}/{d['n_ungraspable']}" if d.get("n") else "-",
                  fmt(iv.get("coverage"), ".0%"),
                  f"{iv['mean_width_c']:.2f} ({iv['median_width_c']:.2f})" if iv else "-",
                  fmt(v.get("rmse_n"), ".1f"),
                  f"{v['false_positives']}/{v['false_negatives']}" if v else "-", fmt(m.get("seconds"), ".1f"))
    con.print(t)
    con.print(f"decisions: grasp when the {res['level']:.0%} interval's lower end reaches C {g.threshold_c:g}, "
              "reject when its upper end is below (or the gate closed), test otherwise; width: mean (median) "
              "interval width in C")
    if rec:
        con.print(f"[bold]recommended: {rec}[/] — {res['recommended']['reason']}")
    elif any(not m.get("error") and m.get("decisions", {}).get("n") for m in res["methods"].values()):
        con.print("[yellow]no method is recommended: every one decided grasp on a part measured below the "
                  "threshold[/]")
    for name, m in res["methods"].items():
        iv = m.get("intervals") or {}
        if iv.get("mean_width_like_training_c") is not None or iv.get("mean_width_unlike_training_c") is not None:
            con.print(f"{name}: mean width {fmt(iv.get('mean_width_like_training_c'), '.3f')} for the "
                      f"{iv['n_like_training']} parts like the training data, "
                      f"{fmt(iv.get('mean_width_unlike_training_c'), '.3f')} for the {iv['n_unlike_training']} "
                      f"unlike it; one width for all: {fmt(iv.get('mean_width_global_c'), '.3f')} "
                      f"(coverage {fmt(iv.get('coverage_global'), '.0%')})")
    for lo in res.get("validation_left_out") or []:
        con.print(f"[yellow]validation object {lo['object']} left out: the same geometry is a training object "
                  f"({', '.join(lo['same_geometry_as'])})[/]")
    ok = {n: m for n, m in res["methods"].items() if not m.get("error")}
    if show_objects and ok:
        first = next(iter(ok.values()))
        o = Table(title="per object (LOO / validation predictions; force in N at the maximum Δp; "
                        "g/t/r: grasp/test/reject, red when wrong)",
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
                if r.get("decision"):
                    false = (r["decision"] == "grasp" and not r["measured_graspable"]) or \
                            (r["decision"] == "reject" and r["measured_graspable"])
                    val += f" [{'bold red' if false else DECISION_STYLE[r['decision']]}]{r['decision'][0]}[/]"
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
