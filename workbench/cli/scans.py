"""Options for scanned parts (`--surface`, `--remove-outliers`, `--stitch`, `--save-merged`) and a stitched
prediction: several partial scans of one part registered into one cloud, then assessed as one part."""

from __future__ import annotations

import click

from ..clouds import SURFACES


def scan_options(f):
    """The scan options, in this order in --help."""
    for opt in reversed([
        click.option("--surface", type=click.Choice(SURFACES), default="auto", show_default=True,
                     help="For a point cloud: keep the surface the gripper meets (top), every point (all), or the "
                          "top only when the cloud covers more than it (auto)."),
        click.option("--remove-outliers", is_flag=True,
                     help="Drop a point cloud's stray points (statistical outlier removal); says how many."),
        click.option("--stitch", "stitch_scans", is_flag=True,
                     help="The FILES (or a folder's scans) are partial scans of ONE part: register them to each "
                          "other, merge and assess the result."),
        click.option("--save-merged", type=click.Path(dir_okay=False), default=None, metavar="OUT.ply",
                     help="With --stitch: write the merged cloud as a PLY file."),
    ]):
        f = opt(f)
    return f


def predict_stitched(files, g, meths, dp_bar, read, save_merged, as_json, options, rec, print_table) -> None:
    """`predict SCAN... --stitch`: one assessment of the merged scans; each registration's fitness and RMSE are
    printed (and in the JSON's `stitch`); a scan that does not register fails the command (exit 2)."""
    from pathlib import Path

    from .. import assess, stitch, workspace
    from ..errors import WorkbenchError
    from ..progress import rich_progress
    from .common import console, echo_json

    paths = []
    for f in files:
        paths.extend(assess.list_parts(f) if Path(f).is_dir() else [f])
    if read.get("body") is not None or read.get("tolerance_mm") is not None:
        raise WorkbenchError("--body and --tolerance are for CAD files; --stitch takes point clouds")
    with rich_progress("stitching", enabled=None if not as_json else False) as progress:
        geom, noted, regs = stitch.load_stitched(paths, read.get("units"), read.get("approach") or "+z",
                                                 read.get("surface") or "auto", bool(read.get("outliers")),
                                                 progress)
    # the merged cloud is a file of its own: named by --save-merged, else kept in the workspace, so the history
    # can record (and reopen) the part that was assessed
    merged = Path(save_merged) if save_merged else workspace.subdir("scans") / f"stitched-{geom.content_hash[:16]}.ply"
    stitch.save_ply(geom.vertices, merged)
    if save_merged:
        noted.append(f"merged cloud ({len(geom.vertices)} points) written to {save_merged}")
    for w in noted:
        click.echo(f"workbench: warning: {w}", err=True)
    with rich_progress(geom.source, enabled=None if not as_json else False) as progress:
        res = assess.assess(geom, g, meths, dp_bar, progress=progress, options=options)
    res["predictions"] = {k: {kk: vv for kk, vv in v.to_dict().items() if kk != "method"}
                          for k, v in res["predictions"].items()}
    res["stitch"] = [r.to_dict() for r in regs]
    res["file"], res["stitched_from"] = str(merged), [str(p) for p in paths]
    if noted:
        res["warnings"] = noted
    rec.add(res, "predict")
    if as_json:
        echo_json([res])
        return
    con = console()
    for r in regs[1:]:
        con.print(f"registered {r.source} onto {regs[0].source}: fitness {r.fitness:.2f}, inlier RMSE "
                  f"{r.rmse_mm:.2f} mm, {r.points} points, {r.free_space:.0%} where the others saw empty space"
                  + (" (ambiguous)" if r.ambiguous else ""))
    print_table(res)
