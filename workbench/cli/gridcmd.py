"""`workbench grid FILE`: the height grid as a picture in the terminal, or a PNG."""

from __future__ import annotations

import click

from .common import echo_json, gripper_option, json_option, units_option
from .partopts import part_options


@click.command()
@click.argument("file", type=click.Path())
@gripper_option
@click.option("--png", "png", type=click.Path(dir_okay=False), help="Write the picture to a PNG file.")
@click.option("--d-grid", "d_grid_mm", type=click.FloatRange(0, min_open=True), default=1.0, show_default=True,
              help="Cell size in mm.")
@click.option("--z-stat", type=click.FloatRange(0, 1), default=0.2, show_default=True,
              help="Height quantile per cell, 0 to 1.")
@click.option("--builder", type=click.Choice(["raster", "sampled"]), default="raster", show_default=True)
@click.option("--sampler", type=click.Choice(["uniform", "poisson"]), default="uniform", show_default=True)
@click.option("--cut/--no-cut", default=True, show_default=True, help="Cut to the gripper's diameter.")
@click.option("--min-count", type=click.IntRange(1), default=1, show_default=True,
              help="Sample threshold: a cell with fewer samples is permeable (for a scan: under-sampled).")
@click.option("--layer", type=click.Choice(["height", "coverage"]), default="height", show_default=True,
              help="The picture: heights, or each cell's sample count against --min-count (a scan's unseen cells "
                   "inside the part are 'unknown', apart from the open ones beyond it).")
@units_option
@part_options
@json_option
def grid(file, gripper_name, png, d_grid_mm, z_stat, builder, sampler, cut, min_count, layer, units, approach, body,
         tolerance_mm, as_json):
    """Show the height grid of FILE as the gripper meets it (or, --layer coverage, what a scan saw of it)."""
    from .. import cache, clouds, geometry, gripper as gripper_mod, render
    from ..grid import GridParams
    from ..progress import rich_progress

    g = gripper_mod.get(gripper_name)
    geom = geometry.load(file, units, approach=approach, body=body, tolerance_mm=tolerance_mm)
    params = GridParams(d_grid_mm=d_grid_mm, z_stat=z_stat, builder=builder, sampler=sampler, min_count=min_count)
    with rich_progress("building grid", enabled=None if not as_json else False) as progress:
        hg = cache.grid_for(geom, params, progress)
    view = hg.cut(g.diameter_mm) if cut else hg
    circles = [(g.diameter_mm, render.CIRCLE_RGB), (g.porous_diameter_mm, render.POROUS_RGB)]
    if layer == "coverage":
        cells = clouds.coverage_cells(hg, view, cloud=not geom.is_mesh)
        rgb, lg = render.coverage_rgb(view, cells, circles), render.coverage_legend(cells)
    else:
        rgb, lg = render.grid_rgb(view, circles=circles), render.legend(view)
    # which cells a scan saw by enough samples, of the disc and of the porous area (as `predict` gives it)
    cover = None if geom.is_mesh else clouds.coverage_summary(hg, g.diameter_mm, g.porous_diameter_mm, unknown=True)
    if png:
        render.save_png(rgb, png)
    if as_json:
        echo_json({"file": file, "png": png, "units": geom.units, "pose": geom.pose, "layer": layer,
                   "min_count": min_count, **hg.summary(g.diameter_mm, g.porous_diameter_mm),
                   **({"coverage": cover} if cover else {})})
        return
    if not png:
        from .common import console

        con = console()
        con.print(render.halfblock_text(rgb, max_width=min(con.width, 120), max_rows=max(10, con.height - 4)))
        from rich.text import Text

        line = Text()
        for label, c in lg:
            line.append("██", style=f"rgb({c[0]},{c[1]},{c[2]})")
            line.append(f" {label}  ")
        con.print(line)
    else:
        click.echo(f"wrote {png}")
    if cover:
        click.echo(coverage_line(cover))


def coverage_line(cover: dict) -> str:
    """One line: the under-sampled shares of the porous area and the disc, and how much of each is unknown."""
    def part(c, what):
        return f"{c['share']:.1%} of the {what} ({c['unknown_share']:.1%} unknown)"

    m = cover["disc"]["min_count"]
    what = "unseen (no sample)" if m == 1 else f"under-sampled (fewer than {m} samples)"
    return f"{what}: {part(cover['porous'], 'porous area')}, {part(cover['disc'], 'gripper disc')}"


COMMANDS = [grid]
