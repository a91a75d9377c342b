"""`workbench results add|list|attempts|export|import|delete`: experimental results per (object, gripper)."""

from __future__ import annotations

import sys

import click

from .common import echo_json, fmt, json_option

CSV_HELP = """CSV layout (header line required, columns in any order, case-insensitive):
object, gripper (optional here: they default to OBJECT and --gripper), dp_bar (alias dp) and force_n (alias
force) for a raw attempt, or c_combined (alias c) for a directly known value; optional dataset, operator,
timestamp, source. Quote a field holding a comma, a quote or a newline (exports quote every field). Lines
starting with # before the header line are comments; after it every line is data. An attempt already stored (same dp and force, and the
same timestamp and operator when the row gives them) is skipped and counted, so a file imports once."""


def _store():
    from ..store import Store

    return Store()


@click.group(invoke_without_command=True)
@click.pass_context
def results(ctx):
    """Experimental results: raw pull-off attempts and C_combined per (object, gripper). Alone: `results list`."""
    if ctx.invoked_subcommand is None:
        ctx.invoke(list_)


@results.command("add", epilog=CSV_HELP)
@click.argument("object_name", metavar="OBJECT")
@click.option("--gripper", "-g", "gripper_name", default="default", show_default=True, help="Gripper configuration.")
@click.option("--dp", "dp_bar", type=float, multiple=True, help="Pressure difference in bar (repeat, paired with --force).")
@click.option("--reached", "dp_reached", type=float, multiple=True,
              help="The Δp the gauge read during each attempt, if below the set one (repeat, paired with --dp).")
@click.option("--force", "force_n", type=float, multiple=True, help="Maximum pull-off force in N (repeat).")
@click.option("--csv", "csv_file", type=click.Path(dir_okay=False), help="Attempts from a CSV file (layout below).")
@click.option("--c", "c_combined", type=float, default=None, help="A directly known C_combined instead of attempts.")
@click.option("--source", default="direct", show_default=True, help="Where a --c value comes from.")
@click.option("--operator", default=None, help="Who measured (default: the login name).")
@click.option("--dataset", "-d", default=None, help="The object's dataset (needed when the name is in several).")
@json_option
def add(object_name, gripper_name, dp_bar, force_n, dp_reached, csv_file, c_combined, source, operator, dataset,
        as_json):
    """Register attempts (or a known C_combined) for OBJECT and refit C_combined (Eq. 1).

    \b
    workbench results add "Flat surface" --gripper default --dp 0.21 --force 150 --dp 0.42 --force 300
    workbench results add part-7 --csv part7.csv --operator alice
    workbench results add part-7 --c 0.31 --source handbook
    """
    from ..errors import WorkbenchError
    from ..results import read_results_csv

    given = sum([bool(dp_bar or force_n), bool(csv_file), c_combined is not None])
    if given != 1:
        raise WorkbenchError("give exactly one of: --dp/--force pairs, --csv FILE, or --c VALUE")
    with _store() as st:
        obj = st.get_object(object_name, dataset)
        if c_combined is not None:
            row = st.set_c_combined(obj.name, gripper_name, c_combined, source=source, dataset=obj.dataset)
            if row.source == "attempts":
                click.echo(f"workbench: warning: {obj.name!r} has {row.n_attempts} attempts for "
                           f"{gripper_name!r}; their fit stays its C_combined until they are deleted", err=True)
        elif csv_file:
            rows = read_results_csv(csv_file)
            if not rows:
                raise WorkbenchError(f"{csv_file}: no data rows")
            for r in rows:
                if r.get("object") and r["object"] != obj.name:
                    raise WorkbenchError(f"{csv_file}: row {r['line']}: object {r['object']!r} is not {obj.name!r}"
                                         " (use `workbench results import` for a file of several objects)")
                if r.get("dataset") and r["dataset"] != obj.dataset:
                    raise WorkbenchError(f"{csv_file}: row {r['line']}: dataset {r['dataset']!r} is not "
                                         f"{obj.dataset!r} (give --dataset)")
                r["object"] = obj.name
                r["gripper"] = r.get("gripper") or gripper_name
            stats: dict = {}
            st.add_entries(rows, dataset=obj.dataset, gripper_default=gripper_name, operator=operator,
                           skip_stored=True, stats=stats)
            if stats["skipped"]:
                click.echo(f"workbench: skipped {stats['skipped']} row(s) already stored", err=True)
        else:
            if len(dp_bar) != len(force_n):
                raise WorkbenchError(f"{len(dp_bar)} --dp but {len(force_n)} --force: give them in pairs")
            if dp_reached and len(dp_reached) != len(dp_bar):
                raise WorkbenchError(f"{len(dp_bar)} --dp but {len(dp_reached)} --reached: give one per attempt")
            rows = [(d, f, *([dp_reached[i]] if dp_reached else [])) for i, (d, f) in enumerate(zip(dp_bar, force_n))]
            st.add_attempts(obj.name, gripper_name, rows, operator=operator, dataset=obj.dataset)
        _warn_leaks(st.attempts(obj.name, gripper_name, obj.dataset))
        out = st.results(object=obj.name, gripper=gripper_name, dataset=obj.dataset)
    if as_json:
        echo_json(out[0].to_dict() if out else None)
        return
    _print_results([_public(r) for r in out])


def _warn_leaks(attempts) -> None:
    """Say so when attempts reached a vacuum far below the one set: a leak (holes under the porous area?)."""
    from ..leak import far_below

    low = far_below(attempts)
    if low:
        worst = min(low, key=lambda a: a.dp_reached_bar / a.dp_bar)
        click.echo(f"workbench: warning: {len(low)} attempt(s) reached a vacuum far below the set one (worst: "
                   f"{worst.dp_reached_bar:g} of {worst.dp_bar:g} bar): a leak; `workbench calibrate -m leak` "
                   "fits the leak model to such attempts", err=True)


@results.command("list")
@click.option("--object", "object_name", default=None, help="Only this object.")
@click.option("--gripper", "-g", "gripper_name", default=None, help="Only this gripper.")
@click.option("--dataset", "-d", default=None, help="Only this dataset.")
@json_option
def list_(object_name, gripper_name, dataset, as_json):
    """C_combined per (object, gripper) with R², standard error and number of attempts."""
    with _store() as st:
        _check_filters(st, object_name, gripper_name, dataset)
        rows = st.results(object=object_name, gripper=gripper_name, dataset=dataset)
        from ..history import predictions_for

        predicted = predictions_for(rows, st)  # what the workbench had predicted for the same part, and its error
    rows = [{**_public(r), "predicted": p} for r, p in zip(rows, predicted)]
    if as_json:
        echo_json(rows)
        return
    _print_results(rows)


def _check_filters(st, object_name, gripper_name, dataset) -> None:
    """An unknown dataset, object or gripper in a filter is an error, not an empty list (a typo looks like
    "no results" otherwise). A gripper whose file is gone still filters the results stored for it."""
    if dataset is not None:
        st.get_dataset(dataset)
    if object_name is not None and not st.find_objects(object_name, dataset):
        st.get_object(object_name, dataset)  # raises, with "did you mean"
    if gripper_name is not None and not st.results(gripper=gripper_name):
        from ..gripper import get

        get(gripper_name)  # raises for an unknown gripper


def _public(r) -> dict:
    """The fields of a result (`store.Result`) that `results list`, `import` and the JSON export show."""
    r = r.to_dict()
    return {k: r[k] for k in ("object", "gripper", "dataset", "category", "split", "c_combined", "r2", "se",
                              "n_attempts", "source", "c_direct", "updated")}


def _print_results(rows) -> None:
    from rich.table import Table

    from .common import console

    if not rows:
        click.echo("no results")
        return
    predicted = any(r.get("predicted") for r in rows)
    t = Table("object", "gripper", "dataset", "C_combined", "R²", "SE", "attempts", "source")
    if predicted:
        from ..history import predicted_text

        t.add_column("predicted before (error)", overflow="fold")
    for r in rows:
        t.add_row(r["object"], r["gripper"], r["dataset"], fmt(r["c_combined"]), fmt(r["r2"]), fmt(r["se"], ".4f"),
                  str(r["n_attempts"]), r["source"], *([predicted_text(r.get("predicted"))] if predicted else []))
    console().print(t)


@results.command("attempts")
@click.argument("object_name", metavar="OBJECT")
@click.option("--gripper", "-g", "gripper_name", default=None, help="Only this gripper.")
@click.option("--dataset", "-d", default=None)
@json_option
def attempts_cmd(object_name, gripper_name, dataset, as_json):
    """The raw attempts of OBJECT, with their ids (for `results delete --attempt`)."""
    with _store() as st:
        rows = st.attempts(object_name, gripper_name, dataset)
    if as_json:
        echo_json([a.to_dict() for a in rows])
        return
    if not rows:
        click.echo("no attempts")
        return
    from rich.table import Table

    from .common import console

    t = Table("id", "gripper", "Δp bar", "force N", "timestamp", "operator")
    for r in rows:
        t.add_row(str(r.id), r.gripper, f"{r.dp_bar:g}", f"{r.force_n:g}", r.timestamp, r.operator)
    console().print(t)


@results.command("export")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None, help="File (default: stdout).")
@click.option("--format", "fmt_", type=click.Choice(["csv", "json"]), default=None,
              help="Default: from the file's extension, else csv.")
@click.option("--object", "object_name", default=None)
@click.option("--gripper", "-g", "gripper_name", default=None)
@click.option("--dataset", "-d", default=None)
def export(out_file, fmt_, object_name, gripper_name, dataset):
    """Export results: CSV of every attempt and direct value (re-importable), or JSON of the fitted results
    with their attempts."""
    import io
    import json
    import os
    import tempfile

    from .. import datasets
    from ..methods import _jsonable

    fmt_ = fmt_ or ("json" if out_file and out_file.lower().endswith(".json") else "csv")
    with _store() as st:
        _check_filters(st, object_name, gripper_name, dataset)
        if fmt_ == "json":
            rows = [_public(r) for r in st.results(object=object_name, gripper=gripper_name, dataset=dataset)]
            for r in rows:
                r["attempts"] = [{k: getattr(a, k) for k in ("id", "dp_bar", "force_n", "dp_reached_bar", "timestamp",
                                                             "operator")}
                                 for a in st.attempts(r["object"], r["gripper"], r["dataset"])]
            text = json.dumps(_jsonable(rows), indent=2, ensure_ascii=False) + "\n"
        else:
            fd, tmp = tempfile.mkstemp(suffix=".csv")
            os.close(fd)
            try:
                datasets.write_results_csv(tmp, st, dataset=dataset, object=object_name, gripper=gripper_name)
                text = io.open(tmp, encoding="utf-8").read()
            finally:
                os.unlink(tmp)
    if out_file:
        with open(out_file, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        click.echo(f"wrote {out_file}", err=True)
    else:
        click.echo(text, nl=False)


@results.command("import", epilog=CSV_HELP)
@click.argument("csv_file", type=click.Path(dir_okay=False, exists=True))
@click.option("--gripper", "-g", "gripper_name", default="default", show_default=True,
              help="Gripper of rows without a gripper column.")
@click.option("--dataset", "-d", default=None,
              help="Dataset of the objects (needed when names are ambiguous; overrides a dataset column).")
@click.option("--operator", default=None, help="Operator of rows without one (default: the login name).")
@json_option
def import_(csv_file, gripper_name, dataset, operator, as_json):
    """Register a CSV of results for several objects, all rows or none (attempts already stored are skipped;
    a `results export` file re-imports unchanged)."""
    from ..errors import WorkbenchError
    from ..results import read_results_csv

    rows = read_results_csv(csv_file)
    if not rows:
        raise WorkbenchError(f"{csv_file}: no data rows")
    if "object" not in rows[0]:
        raise WorkbenchError(f"{csv_file}: needs an 'object' column (or use `workbench results add OBJECT --csv`)")
    stats: dict = {}
    with _store() as st:
        st.add_entries(rows, dataset=dataset, gripper_default=gripper_name, operator=operator, skip_stored=True,
                       stats=stats)
        pairs = stats["pairs"]
        out = [r for d, o, g in pairs for r in st.results(object=o, gripper=g, dataset=d)]
    if as_json:
        echo_json([_public(r) for r in out])
        return
    click.echo(f"registered {stats['added']} rows for {len(pairs)} (object, gripper) pairs"
               + _skipped_note(stats))
    _print_results([_public(r) for r in out])


def _skipped_note(stats: dict) -> str:
    n = stats.get("skipped", 0)
    return f", skipped {n} already stored" if n else ""


@results.command("delete")
@click.argument("object_name", metavar="OBJECT", required=False)
@click.option("--gripper", "-g", "gripper_name", default=None, help="Delete every result of OBJECT for this gripper.")
@click.option("--attempt", "attempt_ids", type=int, multiple=True,
              help="Delete one attempt by id (repeatable; ids from `results attempts OBJECT`).")
@click.option("--dataset", "-d", default=None)
@click.option("--yes", "-y", is_flag=True, help="Do not ask.")
def delete(object_name, gripper_name, attempt_ids, dataset, yes):
    """Delete attempts by id (`[OBJECT] --attempt ID ...`), or all results of OBJECT for `--gripper G`.

    Asks first unless --yes. With OBJECT (and --gripper), every attempt must be OBJECT's (for that gripper);
    an unknown id or another object's attempt deletes nothing.
    """
    from ..errors import WorkbenchError

    with _store() as st:
        obj = st.get_object(object_name, dataset) if object_name else None
        if attempt_ids:
            rows = st.get_attempts(attempt_ids)  # every id exists, or nothing happens
            for r in rows:
                if obj is not None and r.object_id != obj.id:
                    raise WorkbenchError(f"attempt {r.id} belongs to {r.dataset}/{r.object}, not "
                                         f"{obj.dataset}/{obj.name}: nothing deleted")
                if gripper_name is not None and r.gripper != gripper_name:
                    raise WorkbenchError(f"attempt {r.id} is for gripper {r.gripper!r}, not "
                                         f"{gripper_name!r}: nothing deleted")
            owners = sorted({f"{r.dataset}/{r.object} ({r.gripper})" for r in rows})
            _confirm(yes, f"delete {len(rows)} attempt(s) of {', '.join(owners)}?")
            n = st.delete_attempts([r.id for r in rows], obj.id if obj is not None else None)
            click.echo(f"deleted {n} attempt(s) of {', '.join(owners)}")
            return
        if obj is None or not gripper_name:
            raise WorkbenchError("give OBJECT and --gripper G, or --attempt ID")
        _confirm(yes, f"delete every result of {obj.name!r} for gripper {gripper_name!r}?")
        n = st.delete_results(obj.name, gripper_name, obj.dataset)
        click.echo(f"deleted the results of {obj.name!r} for {gripper_name!r} ({n} attempts)")


def _confirm(yes: bool, question: str) -> None:
    """Ask on the terminal unless --yes; without a terminal, refuse (a script must say --yes)."""
    from ..errors import WorkbenchError

    if yes:
        return
    if not sys.stdin.isatty():
        raise WorkbenchError("not a terminal to ask on: give --yes to delete")
    if not click.confirm(question, default=False, err=True):
        raise click.exceptions.Abort()


COMMANDS = [results]
