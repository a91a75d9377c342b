"""`workbench dataset list|show|build|import|export|delete`: object datasets in the workspace."""

from __future__ import annotations

import sys

import click

from .common import echo_json, fmt, json_option


def _store():
    from ..store import Store

    return Store()


@click.group()
def dataset():
    """Object datasets: the shipped paper-training set, imported folders, their objects and results."""


@dataset.command("list")
@json_option
def list_(as_json):
    """Datasets in the workspace, and shipped manifests not built yet."""
    from .. import datasets

    with _store() as st:
        rows = [{"name": d.name, "description": d.description, "n_objects": d.n_objects, "built": True,
                 "created": d.created} for d in st.list_datasets()]
        partial = {s["dataset"]: s for s in datasets.partial_builds(st)}
    for r in rows:
        s = partial.get(r["name"])
        r["partial"] = s is not None
        if s is not None:  # a killed build: listed as such, never as built
            r["built"] = False
            r["expected_objects"] = s["expected"]
    have = {r["name"] for r in rows}
    for name, path in datasets.available_manifests().items():
        if name not in have:
            try:
                man = datasets.load_manifest(str(path))
                rows.append({"name": name, "description": man["description"], "n_objects": len(man["objects"]),
                             "built": False, "created": None})
            except Exception as exc:  # noqa: BLE001 - a broken manifest is listed, not fatal
                rows.append({"name": name, "description": f"unreadable manifest: {exc}", "n_objects": 0,
                             "built": False, "created": None})
    for r in rows:
        r.setdefault("partial", False)
        r["manifest"] = str(datasets.available_manifests().get(r["name"], "")) or None
    if as_json:
        echo_json(rows)
        return
    from rich.table import Table

    from .common import console

    t = Table("dataset", "objects", "in workspace", "description")
    for r in rows:
        if r["partial"]:
            state = f"partly: {r['n_objects']} of {r['expected_objects']} (`workbench dataset build {r['name']}`)"
        else:
            state = "yes" if r["built"] else "no (`workbench dataset build`)"
        t.add_row(r["name"], str(r["n_objects"]), state, r["description"])
    console().print(t)


@dataset.command("show")
@click.argument("name")
@click.option("--gripper", "-g", "gripper_name", default="default", show_default=True,
              help="Whose C_combined to show.")
@json_option
def show(name, gripper_name, as_json):
    """The objects of dataset NAME with category, split and C_combined for the gripper."""
    from .. import datasets

    with _store() as st:
        summary = datasets.dataset_summary(name, st, gripper_name)
    if as_json:
        echo_json(summary)
        return
    from rich.table import Table

    from .common import console

    t = Table("object", "category", "split", f"C_combined ({gripper_name})", "source", "attempts",
              title=f"{summary['name']}: {summary['description']}", title_justify="left")
    for o in summary["objects"]:
        t.add_row(o["name"], o["category"], o["split"], fmt(o["c_combined"]), o["source"] or "-",
                  str(o["n_attempts"]))
    console().print(t)


@dataset.command("build")
@click.argument("name", default="paper-training")
@json_option
def build(name, as_json):
    """Materialise a manifest's geometries and results in the workspace (default: paper-training)."""
    from .. import datasets
    from ..progress import rich_progress

    with _store() as st, rich_progress(f"building {name}", enabled=None if not as_json else False) as progress:
        out = datasets.build_dataset(name, st, progress)
    if as_json:
        echo_json(out)
        return
    click.echo(f"{out['dataset']}: {out['objects']} objects ({out['built']} built, {out['unchanged']} unchanged), "
               f"C_combined for gripper {out['gripper']!r}, {out['seconds']:.1f} s")


@dataset.command("import")
@click.argument("directory", type=click.Path(file_okay=False, exists=True))
@click.option("--name", "-n", default=None, help="Dataset name (default: the folder's name).")
@click.option("--results", "results_csv", type=click.Path(dir_okay=False, exists=True), default=None,
              help="A CSV of results (see `workbench results add --help`; default: results.csv in the folder).")
@click.option("--split", type=click.Choice(["training", "validation", "unlabelled"]), default=None,
              help="Split of every object (default: training with a result, else unlabelled).")
@click.option("--gripper", "-g", "gripper_name", default="default", show_default=True,
              help="Gripper of result rows without one.")
@json_option
def import_(directory, name, results_csv, split, gripper_name, as_json):
    """Import a folder of meshes and point clouds, one object per file (named after the file)."""
    from .. import datasets
    from ..progress import rich_progress

    with _store() as st, rich_progress("importing", enabled=None if not as_json else False) as progress:
        out = datasets.import_dir(directory, name, results_csv, st, split, gripper_name, progress)
    if as_json:
        echo_json(out)
        return
    for s in out["skipped"]:
        click.echo(f"workbench: skipped {s['file']}: {s['error']}", err=True)
    same = out["same_geometry"]
    for s in same[:5]:
        click.echo(f"workbench: warning: {out['dataset']}/{s['object']} has the same geometry as "
                   f"{', '.join(s['same_as'])}", err=True)
    if same:
        more = f" ({len(same) - 5} more not shown)" if len(same) > 5 else ""
        click.echo(f"workbench: warning: {len(same)} imported object(s) repeat a stored geometry{more}; a training "
                   "set keeps only the first registered copy of each", err=True)
    already = out["results_already_stored"]
    click.echo(f"{out['dataset']}: imported {len(out['imported'])} objects, skipped {len(out['skipped'])} files, "
               f"{out['result_rows']} result rows" + (f" (skipped {already} already stored)" if already else ""))


@dataset.command("export")
@click.argument("name")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Write a self-contained folder (geometry files, objects.csv, results.csv, dataset.json).")
@click.option("--gripper", "-g", "gripper_name", default="default", show_default=True)
@click.option("--force", is_flag=True,
              help="Write into a folder that is not empty, replacing the files of an export already there.")
@json_option
def export(name, out_dir, gripper_name, force, as_json):
    """The objects of NAME with each one's geometry file; with --out, a folder `dataset import` reads back
    (a folder that is not empty is refused unless --force)."""
    from .. import datasets

    with _store() as st:
        out = datasets.export_dataset(name, out_dir, st, gripper_name, force=force)
    if as_json:
        echo_json(out)
        return
    for o in out["objects"]:
        click.echo(f"{o['name']}\t{o['geometry']}")
    if out_dir:
        click.echo(f"wrote {len(out['objects'])} objects to {out_dir}", err=True)


@dataset.command("delete")
@click.argument("name")
@click.option("--yes", "-y", is_flag=True, help="Do not ask.")
def delete(name, yes):
    """Delete dataset NAME with its objects and their results (geometry files stay in the workspace)."""
    from ..errors import WorkbenchError

    with _store() as st:
        st.get_dataset(name)
        if not yes and not sys.stdin.isatty():
            raise WorkbenchError("not a terminal to ask on: give --yes to delete")
        if not yes and not click.confirm(f"delete dataset {name!r} with all its objects and results?", default=False,
                                         err=True):
            raise click.exceptions.Abort()
        n = st.delete_dataset(name)
    click.echo(f"deleted dataset {name!r} ({n} objects)")


COMMANDS = [dataset]
