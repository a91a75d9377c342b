"""`workbench similar FILE` and `workbench similarity-matrix --dataset D`: the CPD plugin's commands."""

from __future__ import annotations

import click
import numpy as np

from workbench.cli.common import echo_json, fmt, gripper_option, json_option, units_option


@click.command()
@click.argument("file", type=click.Path())
@click.option("--k", "k", type=click.IntRange(1), default=5, show_default=True, help="Objects to list.")
@gripper_option
@units_option
@json_option
def similar(file, k, gripper_name, units, as_json):
    """The k training objects most similar to FILE (CPD), with their weights in the prediction (Eq. 7)."""
    from workbench import assess, cache, geometry, gripper as gripper_mod
    from workbench.progress import rich_progress

    from . import CPD

    g = gripper_mod.get(gripper_name)
    method = CPD(k=k)
    geom = geometry.load(file, units)
    with rich_progress("cpd", enabled=None if not as_json else False) as progress:
        state = assess.state_for(method, g, progress=progress)
        grid = cache.grid_for(geom, method.grid_params(g, state), progress)
        pred = method.predict(grid, g, state)
    rows = pred.details["neighbours"]
    if as_json:
        echo_json({"file": file, "gripper": g.name, "c_combined": pred.c_combined, "force_n": pred.force_n,
                   "neighbours": rows})
        return
    from rich.table import Table

    from workbench.cli.common import console

    # the weighted mean of the k listed (Eq. 7): the same as `predict`'s cpd only at cpd's own k
    t = Table(title=f"{file}  ·  gripper {g.name}  ·  C_combined from these {len(rows)} {fmt(pred.c_combined)} "
                    f"({fmt(pred.force_n, '.1f')} N at {g.dp_max_bar:g} bar)", title_justify="left")
    for col in ("object", "category", "similarity", "rms mm", "c_combined", "weight"):
        t.add_column(col, justify="left" if col in ("object", "category") else "right")
    for r in rows:
        t.add_row(r["object"], r["category"], fmt(r["similarity"]), fmt(r["rms_mm"], ".2f"), fmt(r["c_combined"]),
                  fmt(r["weight"]))
    console().print(t)


@click.command("similarity-matrix")
@click.option("--dataset", "dataset", required=True, help="Dataset whose objects are compared.")
@gripper_option
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), help="Write the matrix as CSV.")
@click.option("--png", "png_path", type=click.Path(dir_okay=False), help="Write a heat map as PNG.")
@json_option
def similarity_matrix(dataset, gripper_name, csv_path, png_path, as_json):
    """CPD similarity of every object of a dataset to every other (cached; only new pairs are registered)."""
    from workbench import gripper as gripper_mod, training
    from workbench.errors import WorkbenchError
    from workbench.progress import rich_progress

    from . import CPD, DEFAULT_LENGTH_MM
    from .pairs import similarity
    from .selection import select_length

    g = gripper_mod.get(gripper_name)
    objs = training.training_set(g, dataset)
    if not objs:
        raise WorkbenchError(f"dataset {dataset!r} has no objects with measured C_combined for gripper {g.name!r}")
    method = CPD()
    with rich_progress("similarity matrix", enabled=None if not as_json else False) as progress:
        clouds = CPD(**{**method.get_params(), "length_mm": DEFAULT_LENGTH_MM}).fit(objs, g, progress)["clouds"]
        rms, stats = method.engine(g).matrix(clouds, progress)
    length = method.params["length_mm"]
    if length == "loo":  # the length the method would choose on this dataset
        length = select_length(rms, np.array([o.c_combined for o in objs]), int(method.params["k"]),
                               names=[o.name for o in objs])[0] if len(objs) > int(method.params["k"]) \
            else DEFAULT_LENGTH_MM
    sim = similarity(rms, float(length))
    state = {"names": [o.name for o in objs]}
    names = state["names"]
    if csv_path:
        write_csv(csv_path, names, sim)
    if png_path:
        write_png(png_path, sim)
    if as_json:
        echo_json({"dataset": dataset, "gripper": g.name, "objects": names, "length_mm": float(length),
                   "similarity": sim, "rms_mm": rms, **stats})
        return
    click.echo(f"{len(names)} objects, {stats['pairs']} pairs: {stats['computed']} registered, "
               f"{stats['cached']} from the cache, {stats['seconds']:.1f} s; similarity length {float(length):g} mm")
    for path in (csv_path, png_path):
        if path:
            click.echo(f"wrote {path}")
    if not (csv_path or png_path):
        _print_matrix(names, sim)


def write_csv(path, names, sim) -> None:
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["object", *names])
        for name, row in zip(names, sim):
            w.writerow([name, *(f"{v:.4f}" for v in row)])


def write_png(path, sim, cell_px: int = 12) -> None:
    """Heat map: row i, column j = similarity of object i to object j (viridis, 0 dark to 1 bright)."""
    from workbench import render

    rgb = render.colormap(sim).astype("uint8")
    render.save_png(rgb, path, scale=cell_px)


def _print_matrix(names, sim) -> None:
    from rich.table import Table

    from workbench.cli.common import console

    t = Table(title="CPD similarity", title_justify="left")
    t.add_column("object")
    for i in range(len(names)):
        t.add_column(str(i), justify="right")
    for i, (name, row) in enumerate(zip(names, sim)):
        t.add_row(f"{i} {name}", *(f"{v:.2f}" for v in row))
    console().print(t)
