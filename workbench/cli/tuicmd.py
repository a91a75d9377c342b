"""`workbench tui [FILE]`: the terminal workbench."""

from __future__ import annotations

import click

from .common import units_option


@click.command()
@click.argument("file", required=False, type=click.Path())
@click.option("--gripper", "-g", "gripper_name", default=None, help="Active gripper (default: the one last made active in the TUI, else default).")
@units_option
def tui(file, gripper_name, units):
    """Start the terminal workbench (optionally assessing FILE)."""
    import sys

    from ..errors import WorkbenchError

    if not (sys.stdin.isatty() and sys.stdout.isatty()):  # a script or a pipe would wait on a screen nobody sees
        hint = f"; for a script use `workbench predict {file}`" if file else "; `workbench --help` lists the commands"
        raise WorkbenchError(f"the terminal workbench needs a terminal{hint}")
    from ..tui.app import WorkbenchApp

    app = WorkbenchApp(file=file, gripper_name=gripper_name, units=units)
    app.run()
    if app.return_code:  # the app stopped on an error (Textual has printed its traceback)
        raise SystemExit(app.return_code)


COMMANDS = [tui]
