"""`workbench predict FILE...`: every method's answer for each part."""

from __future__ import annotations

import click

from .common import echo_json, fmt, gripper_option, json_option, units_option
from .loadopts import load_from, load_options, print_load
from .partopts import part_options
from .scans import scan_options


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path())
@gripper_option
@click.option("--method", "-m", "methods", multiple=True, help="Method to run (repeatable; default: all).")
@click.option("--dp", "dp_bar", type=float, default=None, help="Pressure difference in bar (default: the gripper's maximum).")
@units_option
@part_options
@click.option("--poses", "all_poses", is_flag=True,
              help="Assess every resting pose of the part on a table (one row each) and name the best.")
@json_option
@click.option("--jobs", "-j", type=click.IntRange(1), default=None, help="Worker processes for a batch (default: all cores).")
@click.option("--executor", type=click.Choice(["local", "serial", "dask"]), default=None,
              help="Where batch work runs: local processes (default), serially, or a Dask LocalCluster.")
@click.option("--scheduler", default=None, metavar="tcp://HOST:PORT", help="Run a batch on an existing Dask cluster.")
@click.option("--gate/--no-gate", default=True, show_default=True,
              help="Gate every method with the permeability check at the porous-area diameter (paper 4.6).")
@click.option("--conservative", is_flag=True,
              help="Graspable only if the lower end of the prediction interval reaches the threshold.")
@click.option("--no-record", is_flag=True, help="Do not store the assessments in the workspace's history.")
@click.option("--report-dir", type=click.Path(file_okay=False), default=None,
              help="Write each part's HTML report into this folder, with an index.html.")
@load_options
@click.option("--strict", is_flag=True, help="A units warning (the file is probably in other units) is an error.")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None,
              help="Write one line per part (recommendation, decision, C, interval, required Δp) to this CSV.")
@click.option("--time-budget", "time_budget_s", type=click.FloatRange(0), default=None, metavar="SECONDS",
              help="Cancel a method still working after this long (default: the workspace's budget.time_s, 180; "
                   "0: none).")
@click.option("--memory-budget", "memory_budget_gib", type=click.FloatRange(0), default=None, metavar="GIB",
              help="Cancel a method that asks for more memory than this (default: budget.memory_gib, 4; 0: none).")
@scan_options
def predict(files, gripper_name, methods, dp_bar, units, approach, body, tolerance_mm, all_poses, as_json, jobs,
            executor, scheduler, gate, conservative, no_record, report_dir, mass_kg, accel_m_s2, safety, load_case,
            friction, strict, csv_path, time_budget_s, memory_budget_gib, surface, remove_outliers, stitch_scans,
            save_merged):
    """Predict C_combined, force and graspability of each FILE with every method.

    A folder is a batch: its parts run in parallel and, with --json, one JSON line is printed as each finishes
    (a bad file is reported in its line as `error`; the exit status is 2 if any failed)."""
    from pathlib import Path

    from .. import assess, gripper as gripper_mod
    from ..budget import Budget, MethodPool

    g = gripper_mod.get(gripper_name)
    g.check_dp(dp_bar)
    budget = Budget.from_settings(time_budget_s, memory_budget_gib)
    meths = assess.instantiate(list(methods) or None)
    options = assess.Options(gate=gate, conservative=conservative)
    load = load_from(mass_kg, accel_m_s2, safety, load_case, friction)
    from ..recorder import Recorder

    rec = Recorder(g, units, record=not no_record, report_dir=report_dir)
    read = {"units": units, "approach": approach, "body": body, "tolerance_mm": tolerance_mm, "surface": surface,
            "outliers": remove_outliers}
    if stitch_scans:
        from .scans import predict_stitched

        predict_stitched(files, g, meths, dp_bar, read, save_merged, as_json, options, rec,
                         lambda res: _print_table(res, g, mass_kg, safety))
        _finish(rec)
        return
    batch = any(Path(f).is_dir() for f in files) or jobs or executor or scheduler or csv_path
    if all_poses and not batch:
        from . import posetable

        posetable.predict_poses(files, g, meths, dp_bar, read, as_json, options)
        return
    if batch:
        try:
            job = {**read, "poses": all_poses, "budget": (budget.time_s, budget.memory_gib)}
            _batch(files, g, list(methods), dp_bar, job, as_json, jobs, executor, scheduler, options, rec, strict,
                   csv_path, load)
        finally:
            _finish(rec)
        return
    results, failed = [], 0
    with MethodPool(1, budget) as pool:  # one warm worker for all the files: what it fitted stays fitted
        # started before a file is read: a CAD reader leaves threads behind, after which a worker starts clean
        # (workbench.budget, about a second more); now this process has one thread and forks it in milliseconds
        pool.warm()
        failed = _predict_files(files, g, meths, dp_bar, read, as_json, options, rec, strict, load, mass_kg, safety,
                                pool, results)
    _finish(rec)
    if as_json:
        echo_json(results)
    if failed:
        raise SystemExit(2)


def _predict_files(files, g, meths, dp_bar, read, as_json, options, rec, strict, load, mass_kg, safety, pool,
                   results) -> int:
    """Each file assessed in turn (its methods in `pool`'s worker); returns how many failed."""
    from .. import assess, geometry
    from ..errors import WorkbenchError
    from ..progress import rich_progress

    failed = 0
    for path in files:
        try:
            geom, noted = geometry.load_noting(path, **read)
            for w in noted:  # still on stderr for a person, and in the JSON (as in a batch's lines)
                click.echo(f"workbench: warning: {w}", err=True)
            _refuse_if_strict(noted, strict)
            with rich_progress(f"{path}", enabled=None if not as_json else False) as progress:
                res = assess.assess(geom, g, meths, dp_bar, progress=progress, options=options, pool=pool)
            if noted:
                res["warnings"] = noted
        except WorkbenchError as exc:
            failed += 1
            click.echo(f"workbench: error: {exc}", err=True)
            results.append({"file": path, "error": str(exc)})
            continue
        res["predictions"] = {k: v.to_dict() for k, v in res["predictions"].items()}
        for p in res["predictions"].values():
            p.pop("method", None)
        if load:
            _with_load(res, g, load)
        results.append(res)
        rec.add(res, "predict")
        if not as_json:
            _print_table(res, g, mass_kg, safety)
            _print_load(res)
        if _no_answer(res):
            failed += 1
            click.echo(f"workbench: error: {path}: no method answered (each one's error is in its row)", err=True)
    return failed


def _with_load(res, g, load) -> None:
    from .. import forces

    res["load"] = load
    forces.apply_load(res["predictions"], g, load)


def _print_load(res) -> None:
    print_load(res.get("load"), {name: p.get("load") for name, p in res["predictions"].items()})


def _refuse_if_strict(noted, strict: bool) -> None:
    from ..errors import WorkbenchError
    from ..recommendation import is_units_warning

    units = [w for w in noted if is_units_warning(w)]
    if strict and units:
        raise WorkbenchError(f"{units[0]} (--strict: a units warning is an error)")


def _batch(paths, g, methods, dp_bar, read, as_json, jobs, executor, scheduler, options, rec, strict=False,
           csv_path=None, load=None) -> None:
    import json
    import sys
    from pathlib import Path

    from .. import batch
    from ..errors import WorkbenchError
    from ..executor import TaskError, get_executor
    from ..methods import _jsonable
    from ..progress import rich_progress

    from .parttable import batch_row, parts_and_skipped, print_batch, write_csv

    parts, skipped = parts_and_skipped(paths)
    if not as_json:
        for path, why in skipped:
            click.echo(f"workbench: skipped {path}: {why}", err=True)
    if not parts:
        from ..plugins import get_manager

        exts = ", ".join(f".{e}" for e in sorted(get_manager().formats()))
        raise WorkbenchError(f"no parts in {', '.join(map(str, paths))} (looked for {exts})")
    # fit every method once here, so that workers find the training grids and states cached on disk
    jobs_list = [{"file": p, "gripper": g.name, "methods": methods, "dp_bar": dp_bar, **read,
                  "gate": options.gate, "conservative": options.conservative} for p in parts]
    failed = 0
    rows = []
    with get_executor(executor, jobs, scheduler) as ex, rich_progress("predicting", enabled=None) as progress:
        for done, (i, res) in enumerate(ex.map_unordered(batch.predict_path, jobs_list), 1):
            if isinstance(res, TaskError):
                res = {"file": parts[i], "error": res.error}
            if load and "error" not in res:
                _with_load(res, g, load)
            if strict and "error" not in res:
                try:
                    _refuse_if_strict(res.get("warnings") or [], strict)
                except WorkbenchError as exc:
                    res = {"file": res["file"], "error": str(exc), "warnings": res.get("warnings")}
            if "error" in res:
                failed += 1
                if not as_json:
                    click.echo(f"workbench: error: {res['error']}", err=True)
            elif _no_answer(res):
                failed += 1
            if "poses" not in res:  # a part's resting poses are a survey, not one assessment to record
                rec.add(res, "batch")
            if as_json:
                sys.stdout.write(json.dumps(_jsonable(res)) + "\n")
                sys.stdout.flush()
            rows.append(res)
            progress(done, len(parts), Path(parts[i]).name)
    table = [batch_row(res, g) for res in sorted(rows, key=lambda r: r["file"])]
    if csv_path:
        write_csv(table, csv_path)
    if not as_json:
        from .posetable import print_poses

        for res in sorted(rows, key=lambda r: r["file"]):
            if "error" not in res and "poses" in res:
                print_poses(res, g)
        print_batch(table, g, skipped)
    if failed:
        raise SystemExit(2)


def _finish(rec) -> None:
    index = rec.finish()
    if index is not None:
        click.echo(f"workbench: reports in {index}", err=True)


def _no_answer(res: dict) -> bool:
    """Every method asked for this part failed: the part failed, whatever the rows say."""
    from ..methods import prediction_field

    preds = list((res.get("predictions") or {}).values())
    return bool(preds) and all(prediction_field(p, "error") for p in preds)


def _print_table(res, g, mass_kg=None, safety=2.0) -> None:
    """The recommendation first, then every method (the printing lives in parttable)."""
    from .parttable import print_part

    print_part(res, g, mass_kg, safety)
    from .common import console
    from .partopts import read_note

    console().print(read_note(res))


COMMANDS = [predict]
