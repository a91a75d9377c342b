"""Options and output helpers shared by the CLI's commands."""

from __future__ import annotations

import json
import sys

import click

gripper_option = click.option("--gripper", "-g", "gripper_name", default="default", show_default=True,
                              help="Gripper configuration name.")
units_option = click.option("--units", type=click.Choice(["mm", "cm", "m", "in", "um", "ft"]), default=None,
                            help="Units of the geometry file (default: the unit a STEP, IGES, 3MF or glTF file "
                                 "declares, else mm).")
json_option = click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")


def echo_json(obj) -> None:
    from ..methods import _jsonable

    click.echo(json.dumps(_jsonable(obj), indent=2))


PIPE_WIDTH = 200  # a table written to a pipe or a file is read later or parsed: wrap nothing a terminal would


def console():
    import os
    import sys

    from rich.console import Console

    if not sys.stdout.isatty() and "COLUMNS" not in os.environ:
        return Console(width=PIPE_WIDTH)
    return Console()


def fmt(value, spec=".3f", none="-") -> str:
    if value is None:
        return none
    if isinstance(value, bool):
        return "yes" if value else "no"
    try:
        return format(value, spec)
    except (TypeError, ValueError):
        return str(value)


def is_tty() -> bool:
    return sys.stderr.isatty()
