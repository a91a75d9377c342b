"""Options that say how a part file is read: which body, which face the gripper meets, how finely CAD is meshed."""

from __future__ import annotations

import click

approach_option = click.option(
    "--approach", default="+z", show_default=True, metavar="DIR",
    help="Where the gripper comes from: +z, -z, +x, -x, +y, -y, a vector x,y,z, or stable[:N] (the part's N-th "
         "most likely resting pose on a table, gripped from above).")
body_option = click.option("--body", type=click.IntRange(1), default=None, metavar="N",
                           help="Use body N of a multi-body file (default: all bodies as one part; "
                                "`workbench info FILE` lists them).")
tolerance_option = click.option("--tolerance", "tolerance_mm", type=float, default=None, metavar="MM",
                                help="Tessellation tolerance for STEP/IGES in mm (default 0.05).")


def part_options(f):
    """--approach, --body and --tolerance, in that order in --help."""
    return approach_option(body_option(tolerance_option(f)))


_SOURCE = {"file": "from the file", "option": "from --units", "assumed": "assumed: the format has no unit"}


def read_note(res: dict) -> str:
    """One line under a result: the unit and where it came from, and the face the gripper meets."""
    u = res.get("units") or {"unit": "mm", "source": "assumed"}
    pose = res.get("pose") or {"name": "+z"}
    text = f"units: {u['unit']} ({_SOURCE.get(u['source'], u['source'])}) · gripper from {pose['name']}"
    if pose.get("name", "").startswith("stable"):
        a = pose["approach"]
        text += f" (the file's {a[0]:.2f},{a[1]:.2f},{a[2]:.2f} up"
        text += f", probability {pose['probability']:.0%})" if pose.get("probability") is not None else ")"
    return text
