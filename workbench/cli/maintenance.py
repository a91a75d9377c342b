"""`workbench doctor`, `workbench backup OUT`."""

from __future__ import annotations

import click

from .common import echo_json, json_option


@click.command()
@click.option("--repair", is_flag=True, help="Repair what can be repaired safely.")
@click.option("--restore", "restore_dir", type=click.Path(file_okay=False, exists=True), default=None,
              help="Replace a damaged database with the one of a `workbench backup` folder (the damaged file is "
                   "kept beside it).")
@json_option
def doctor(repair, restore_dir, as_json):
    """Check the workspace: database integrity, partial dataset builds, geometry files (missing, corrupt or
    unreferenced), caches."""
    from .. import doctor as doctor_mod
    from ..progress import rich_progress

    if restore_dir:
        out = doctor_mod.restore(restore_dir)
        if as_json:
            echo_json(out)
        else:
            click.echo(f"restored the database from {out['restored_from']} ({out['objects']} objects, "
                       f"{out['geometry_files']} geometry files copied); the damaged one is kept as "
                       f"{out['damaged_kept_as']}")
        return

    with rich_progress("checking", enabled=None if not as_json else False) as progress:
        rep = doctor_mod.check(repair, progress)
    if as_json:
        echo_json(rep)
    else:
        click.echo(f"workspace {rep['workspace']}")
        for p in rep["problems"]:
            click.echo(f"  problem: {p}")
        for r in rep["repaired"]:
            click.echo(f"  repaired: {r}")
        n = len(rep["problems"]) - len(rep["repaired"])
        if repair or not rep["repairable"]:
            left = f"{n} problem(s) remain that --repair cannot fix (see above)"
        else:
            left = f"{n} problem(s): --repair can try to fix {rep['repairable']} of them"
        click.echo("ok" if not rep["problems"] else ("repaired" if rep["ok"] else left))
    if not rep["ok"]:
        raise SystemExit(1)


@click.command()
@click.argument("out", type=click.Path(file_okay=False))
@json_option
def backup(out, as_json):
    """Copy the workspace consistently to OUT (a new folder), even while others write."""
    from .. import doctor as doctor_mod

    rep = doctor_mod.backup(out)
    if as_json:
        echo_json(rep)
    else:
        click.echo(f"backed up {rep['objects']} objects and {rep['attempts']} attempts to {rep['out']}")


COMMANDS = [doctor, backup]
