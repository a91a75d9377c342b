"""`workbench report PART`: assess a part and write one self-contained HTML report to forward or print."""

from __future__ import annotations

import click

from .common import gripper_option, units_option


@click.command()
@click.argument("part", type=click.Path())
@gripper_option
@click.option("--method", "-m", "methods", multiple=True, help="Method to run (repeatable; default: all).")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="The HTML file (default: PART's name with .html, in the current folder).")
@click.option("--mass", "mass_kg", type=float, default=None, help="Part mass in kg: the vacuum each method needs.")
@click.option("--safety", type=float, default=None, help="Safety factor on the weight (default 2 with --mass).")
@click.option("--dp", "dp_bar", type=float, default=None, help="Pressure difference in bar (default: the maximum).")
@click.option("--place-method", default="acs", show_default=True,
              help="Method of the placement map drawn for a part larger than the gripper.")
@click.option("--step", "step_mm", type=float, default=10.0, show_default=True, help="Placement map step, mm.")
@click.option("--gate/--no-gate", default=True, show_default=True, help="The permeability gate (paper 4.6).")
@click.option("--conservative", is_flag=True, help="Graspable only if the interval's lower end reaches the threshold.")
@click.option("--no-record", is_flag=True, help="Do not store this assessment in the workspace's history.")
@units_option
def report(part, gripper_name, methods, out_file, mass_kg, safety, dp_bar, place_method, step_mm, gate,
           conservative, no_record, units):
    """Assess PART with every method and write the report: the height grid with the gripper circles, each
    method's C, force, interval and decision, the vacuum needed for --mass, the most similar training objects,
    the placement map of a large part, the gripper's calibration, versions and date. Inline CSS and images:
    one file, that prints on A4."""
    from pathlib import Path

    from .. import report as report_mod
    from ..errors import WorkbenchError

    if mass_kg is not None and mass_kg <= 0:
        raise WorkbenchError("--mass must be positive")
    if safety is not None and (safety <= 0 or mass_kg is None):
        raise WorkbenchError("--safety needs --mass and must be positive")
    out = Path(out_file) if out_file else Path(Path(part).stem + ".html")
    if not out.parent.resolve().is_dir():  # before any work, and naming the folder rather than a temporary file
        raise WorkbenchError(f"--out {out}: folder {out.parent} does not exist")
    path, res = report_mod.assess_and_report(part, gripper_name, list(methods), out, mass_kg, safety, dp_bar,
                                              place_method, step_mm, gate, conservative, units,
                                              record=not no_record)
    click.echo(f"report written to {path}" + (f" (assessment #{res['assessment_id']})"
                                               if res.get("assessment_id") else ""))


COMMANDS = [report]
