"""`workbench calibrate`: fit a method to a gripper's training data and store it in the gripper's calibration."""

from __future__ import annotations

import click

from .common import echo_json, fmt, gripper_option, json_option


@click.command()
@gripper_option
@click.option("--method", "-m", "method_name", default="acs", show_default=True, help="Method to calibrate.")
@click.option("--dataset", "-d", default=None, help="Training dataset (default: every dataset with results).")
@click.option("--fast", is_flag=True, help="The method's smaller search space (quicker, maybe less accurate).")
@click.option("--dry-run", is_flag=True, help="Show the calibration without storing it.")
@json_option
def calibrate(gripper_name, method_name, dataset, fast, dry_run, as_json):
    """Calibrate METHOD for the gripper on its training objects and store the result in the gripper.

    Ctrl-C stops cleanly: nothing is written unless the calibration finished."""
    from .. import calibrate as cal
    from .. import gripper as gripper_mod
    from ..progress import rich_progress

    g = gripper_mod.get(gripper_name)
    with rich_progress(f"calibrating {method_name} for {g.name}", enabled=None if not as_json else False) as progress:
        result = cal.calibrate(method_name, g, dataset, progress=progress, fast=fast)
    path = None if dry_run else cal.accept(result, g)
    if as_json:
        echo_json({**result.to_dict(), "saved": None if path is None else str(path)})
        return
    _print(result, g, path)


def _print(result, g, path) -> None:
    import sys

    from rich.table import Table
    from rich.text import Text

    from .. import plots
    from .common import console

    con = console()
    colour = sys.stdout.isatty()
    width = max(60, min(con.width, 110))
    state, report = result.state, result.report
    t = Table(title=f"{result.method} calibration for {g.name}: {result.n_objects} objects, "
                    f"{report.get('n_combinations', '?')} combinations x {report.get('n_diameters', '?')} diameters, "
                    f"{result.seconds:.1f} s", title_justify="left")
    fits = state.get("fits") or {state.get("fit", "fit"): state}
    cols = ["fit", "RMSE N", "diameter mm", "d_grid mm", "z_stat", "Z_grasp mm", "Z_comb mm", "coefficients"]
    for c in cols:
        t.add_column(c, justify="left" if c in ("fit", "coefficients") else "right")
    for name, f in fits.items():
        mark = " *" if name == state.get("fit") else ""
        t.add_row(name + mark, fmt(f.get("rmse_n"), ".1f"), fmt(f.get("diameter_mm"), ".1f"),
                  fmt(f.get("d_grid_mm"), "g"), fmt(f.get("z_stat"), "g"), fmt(f.get("z_grasp_mm"), "g"),
                  fmt(f.get("z_comb_mm"), "g"), ", ".join(f"{c:.4g}" for c in f.get("coefficients", [])))
    con.print(t)
    if "diameter_mm" in report and "best_rmse_by_diameter_n" in report:
        text = plots.rmse_curve_text(report["diameter_mm"], report["best_rmse_by_diameter_n"],
                                     best=report.get("best"), porous_mm=g.porous_diameter_mm, width=width,
                                     height=22, color=colour)
        con.print(Text.from_ansi(text))
    objs = report.get("objects") or []
    if objs and "fitted_c" in objs[0]:
        text = plots.scatter_text([o["measured_c"] for o in objs], [o["fitted_c"] for o in objs],
                                  threshold=g.threshold_c, width=min(width, 80), height=26, color=colour,
                                  title=f"fitted vs measured C_combined, {state.get('fit', '')} fit (Fig. 14)")
        con.print(Text.from_ansi(text))
        worst = sorted(objs, key=lambda o: -abs(o["fitted_c"] - o["measured_c"]))[:5]
        con.print("largest in-sample errors: " + "; ".join(
            f"{o['name']} {g.force_n(o['fitted_c']) - g.force_n(o['measured_c']):+.0f} N" for o in worst))
    con.print(f"stored in {path}" if path else "[yellow]dry run: nothing stored[/]")


COMMANDS = [calibrate]
