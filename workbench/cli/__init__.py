"""The `workbench` command line. `workbench` alone starts the TUI; `workbench FILE` opens FILE in it.

Each command group lives in its own module here (any module of this package with a `COMMANDS` list is loaded);
plugins add theirs through the `workbench_register_commands` hook. Every WorkbenchError becomes one line on stderr and exit status 2.
"""

from __future__ import annotations

import importlib
import sys
import warnings

import click

from ..errors import WorkbenchError



def _looks_like_a_file(arg: str) -> bool:
    from pathlib import Path

    return Path(arg).exists() or bool(Path(arg).suffix) or "/" in arg or "\\" in arg


class WorkbenchGroup(click.Group):
    def parse_args(self, ctx, args):
        # `workbench part.stl` is `workbench tui part.stl`; a mistyped command stays a mistyped command
        if args and not args[0].startswith("-") and args[0] not in self.commands and _looks_like_a_file(args[0]):
            args = ["tui", *args]
        return super().parse_args(ctx, args)


@click.group(cls=WorkbenchGroup, invoke_without_command=True, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="grip-workbench")
@click.pass_context
def cli(ctx):
    """Grip Workbench: predict how hard a vacuum-based granular gripper can pull on a part."""
    if ctx.invoked_subcommand is None:
        ctx.invoke(cli.commands["tui"])


def _load_commands() -> None:
    import pkgutil

    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        mod = importlib.import_module(f"{__name__}.{info.name}")
        for cmd in getattr(mod, "COMMANDS", ()):
            cli.add_command(cmd)
    from ..plugins import get_manager

    get_manager().pm.hook.workbench_register_commands(cli=cli)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    click.echo(f"workbench: warning: {message}", err=True)


def fail(message: str) -> None:
    click.echo(f"workbench: error: {message}", err=True)
    sys.exit(2)


def _std_streams() -> None:
    """A closed stdin/stdout/stderr (`workbench 0<&-`) is the null device: nothing to read, nothing shown."""
    import os

    for name, mode in (("stdin", "r"), ("stdout", "w"), ("stderr", "w")):
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, mode))


def main(argv=None) -> None:
    import sqlite3

    _std_streams()
    warnings.showwarning = _show_warning
    try:
        _load_commands()
        cli.main(args=argv, prog_name="workbench", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("workbench: interrupted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except WorkbenchError as exc:
        fail(str(exc))
    except BrokenPipeError:
        sys.exit(0)
    except OSError as exc:  # e.g. an output path in a folder that does not exist: the user's to fix, one line
        where = f": {exc.filename}" if exc.filename else ""
        fail(f"{exc.strerror or exc}{where}")
    except KeyboardInterrupt:
        click.echo("workbench: interrupted", err=True)
        sys.exit(130)
    except sqlite3.DatabaseError as exc:  # a query on a damaged file, wherever it ran
        from ..store import damaged_message

        fail(damaged_message(exc))
    except RecursionError:
        fail("an input file is nested too deeply to read")
    except UnicodeDecodeError as exc:
        fail(f"a file is not UTF-8 text ({exc.reason} at byte {exc.start})")
