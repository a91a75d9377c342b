"""`workbench calibrate`: fit a method to a gripper's training data and store it in the gripper's calibration."""

from __future__ import annotations

import click

from .common import echo_json, fmt, gripper_option, json_option


@click.command()
@gripper_option
@click.option("--method", "-m", "method_name", default="acs", show_default=True,
              help="Method to calibrate, or `leak`: the leak model's discharge coefficient from attempts' reached Δp.")
@click.option("--dataset", "-d", default=None, help="Training dataset (default: every dataset with results).")
@click.option("--fast", is_flag=True, help="The method's smaller search space (quicker, maybe less accurate).")
@click.option("--dry-run", is_flag=True, help="Show the calibration without storing it.")
@click.option("--all", "refit_all", is_flag=True,
              help="Refit every calibrated method and its per-part interval from the stored results (after new pulls).")
@click.option("--folds", type=click.IntRange(2), default=5, show_default=True,
              help="With --all: K for the out-of-fold residuals behind each interval.")
@json_option
def calibrate(gripper_name, method_name, dataset, fast, dry_run, refit_all, folds, as_json):
    """Calibrate METHOD for the gripper on its training objects and store the result in the gripper.

    Ctrl-C stops cleanly: nothing is written unless the calibration finished."""
    from .. import calibrate as cal
    from .. import gripper as gripper_mod
    from ..progress import rich_progress

    g = gripper_mod.get(gripper_name)
    if refit_all:
        _all(g, dataset, fast, dry_run, folds, as_json)
        return
    if method_name == cal.LEAK:  # the leak model's C_d from attempts with a reached Δp (workbench/leak.py)
        result = cal.calibrate_leak(g, dataset)
        path = None if dry_run else cal.accept(result, g)
        if as_json:
            echo_json({**result.to_dict(), "saved": None if path is None else str(path)})
        else:
            _print_leak(result, path)
        return
    with rich_progress(f"calibrating {method_name} for {g.name}", enabled=None if not as_json else False) as progress:
        result = cal.calibrate(method_name, g, dataset, progress=progress, fast=fast)
    path = None if dry_run else cal.accept(result, g)
    if as_json:
        echo_json({**result.to_dict(), "saved": None if path is None else str(path)})
        return
    _print(result, g, path)


def _all(g, dataset, fast, dry_run, folds, as_json) -> None:
    from rich.table import Table

    from .. import calibrate as cal
    from ..errors import WorkbenchError
    from ..progress import rich_progress
    from .common import console

    from .. import refit

    new = refit.new_results(g, dataset)  # before the refit: what it is about to learn
    with rich_progress(f"refitting every calibrated method for {g.name}", enabled=None if not as_json else False) \
            as progress:
        results = cal.refit_all(g, dataset, progress=progress, fast=fast, folds=folds)
    if not results:
        raise WorkbenchError(f"gripper {g.name!r} has no calibrated method to refit (`workbench calibrate -m NAME`)")
    path = None if dry_run else cal.accept_all(results, g)
    if as_json:
        echo_json({"saved": None if path is None else str(path),
                   "new_since_last_fit": {"n": new.n_new, "objects": list(new.objects), "last_fit": new.last_fit},
                   "methods": [
            {"method": r.calibration.method, "n_objects": r.calibration.n_objects, "n_before": r.n_before,
             "new_results": r.new_results, "cv_rmse_n": r.cv_rmse_n, "cv_rmse_before_n": r.cv_rmse_before_n,
             "interval": r.interval, "seconds": r.calibration.seconds} for r in results]})
        return
    t = Table(title=f"refit for {g.name}: every calibrated method and its interval ({folds}-fold residuals)",
              title_justify="left")
    for c in ("method", "objects", "in-sample RMSE N", f"{folds}-fold RMSE N (before)", "interval", "s"):
        t.add_column(c, justify="left" if c == "method" else "right")
    for r in results:
        before = r.n_before if r.n_before is not None else "?"
        n = f"{before} → {r.calibration.n_objects}" + (" new" if r.new_results else "")
        iv = r.interval or {}
        t.add_row(r.calibration.method, n, fmt(r.calibration.state.get("rmse_n"), ".1f"),
                  f"{fmt(r.cv_rmse_n, '.1f')} ({fmt(r.cv_rmse_before_n, '.1f')})",
                  f"per part, q {iv['q_norm']:.2f}" if iv.get("kind") == "normalised" else "-",
                  fmt(r.calibration.seconds, ".1f"))
    con = console()
    if new.n_new:
        con.print(f"{new.n_new} new result{'s' if new.n_new != 1 else ''} since the last fit ({new.last_fit}): "
                  + ", ".join(new.objects[:10]) + (" …" if new.n_new > 10 else ""))
    con.print(t)
    con.print("(before: the stored interval's K-fold RMSE, or its leave-one-out RMSE; `workbench validate "
              "--save-intervals` measures the decisions again)")
    con.print(f"stored in {path}" if path else "[yellow]dry run: nothing stored[/]")


def _print_leak(result, path) -> None:
    from .common import console

    r = result.report
    con = console()
    for a in r["attempts"]:
        con.print(f"  {a['object']}: set {a['dp_bar']:g} bar, reached {a['dp_reached_bar']:g} bar through "
                  f"{a['holes_mm2']:.0f} mm² of holes")
    con.print(f"leak C_d for {result.gripper}: {r['leak_cd']:.3g} (was {r['cd_before']:.3g}) from {r['n_attempts']} "
              f"attempt(s) on {result.n_objects} part(s), per attempt {r['cd_min']:.3g}–{r['cd_max']:.3g}"
              + (f"; saved to {path}" if path else " (not saved)"))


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
    settings = _setting_keys(fits.values())
    if len(fits) == 1:  # one answer: its settings one per row, readable at 80 columns whatever the method
        (name, f), = fits.items()
        t.add_column("setting")
        t.add_column(name, justify="right")
        t.add_row("RMSE N (in-sample)", fmt(f.get("rmse_n"), ".1f"))
        for k in settings:
            t.add_row(_label(k), _cell(f.get(k)))
        t.add_row("coefficients", ", ".join(f"{c:.4g}" for c in f.get("coefficients", [])))
    else:  # several fits of one search (acs: unmodified, linear, quadratic) side by side
        for c in ["fit", "RMSE N", *map(_label, settings), "coefficients"]:
            t.add_column(c, justify="left" if c in ("fit", "coefficients") else "right")
        for name, f in fits.items():
            mark = " *" if name == state.get("fit") else ""
            t.add_row(name + mark, fmt(f.get("rmse_n"), ".1f"), *[_cell(f.get(k)) for k in settings],
                      ", ".join(f"{c:.4g}" for c in f.get("coefficients", [])))
    con.print(t)
    if "diameter_mm" in report and "best_rmse_by_diameter_n" in report:
        text = plots.rmse_curve_text(report["diameter_mm"], report["best_rmse_by_diameter_n"],
                                     best=report.get("best"), porous_mm=g.porous_diameter_mm, width=width,
                                     height=22, color=colour)
        con.print(Text.from_ansi(text))
        con.print(plots.rmse_curve_legend(report["best_rmse_by_diameter_n"], g.porous_diameter_mm))
    objs = report.get("objects") or []
    if objs and "fitted_c" in objs[0]:
        text = plots.scatter_text([o["measured_c"] for o in objs], [o["fitted_c"] for o in objs],
                                  threshold=g.threshold_c, width=min(width, 80), height=26, color=colour,
                                  title=f"fitted vs measured C_combined{', ' + state['fit'] + ' fit' if state.get('fit') else ''}"
                                        " (Fig. 14)")
        con.print(Text.from_ansi(text))
        worst = sorted(objs, key=lambda o: -abs(o["fitted_c"] - o["measured_c"]))[:5]
        con.print("largest in-sample errors: " + "; ".join(
            f"{o['name']} {g.force_n(o['fitted_c']) - g.force_n(o['measured_c']):+.0f} N" for o in worst))
    con.print(f"stored in {path}" if path else "[yellow]dry run: nothing stored[/]")


# bookkeeping of a stored calibration, not settings of the method
NOT_SETTINGS = {"fit", "rmse_n", "coefficients", "n_objects", "training", "training_fingerprint", "calibrated_at",
                "training_digests"}


def _setting_keys(fits) -> list[str]:
    """The scalar settings the fits hold (whatever the method calls them), in their first-seen order."""
    keys: list[str] = []
    for f in fits:
        keys += [k for k, v in f.items() if k not in NOT_SETTINGS and k not in keys
                 and isinstance(v, (int, float, str)) and not isinstance(v, bool)]
    return keys


def _label(key: str) -> str:
    import re

    return re.sub(r"_n$", " N", re.sub(r"_(mm|deg)$", r" \1", key))


def _cell(v) -> str:
    return fmt(v, "g") if isinstance(v, (int, float)) else ("-" if v is None else str(v))


COMMANDS = [calibrate]
