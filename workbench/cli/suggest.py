"""`workbench suggest`: which assessed but unmeasured part one test pull would teach the workbench most about."""

from __future__ import annotations

import click

from .common import echo_json, fmt, gripper_option, json_option, units_option


@click.command()
@click.option("--from", "from_dir", type=click.Path(), default=None, help="A folder of parts (or one part file).")
@click.option("--history", "use_history", is_flag=True, help="The parts assessed before (the assessment history).")
@gripper_option
@click.option("--method", "-m", "method_name", default=None,
              help="Method whose decisions to improve (default: the recommended one).")
@click.option("--top", type=click.IntRange(1), default=10, show_default=True, help="How many parts to list.")
@units_option
@json_option
def suggest(from_dir, use_history, gripper_name, method_name, top, units, as_json):
    """Rank parts not yet measured by how many `test` decisions one pull on each would settle: its own, and those
    of the other test parts it would be the nearest measured part of. Register the pull's result, then
    `workbench calibrate --all` refits every method and its intervals."""
    from pathlib import Path

    from .. import assess, gripper as gripper_mod, suggest as sg
    from ..errors import WorkbenchError
    from ..progress import rich_progress

    if bool(from_dir) == bool(use_history):
        raise WorkbenchError("say where the parts are: --from DIR, or --history")
    g = gripper_mod.get(gripper_name)
    if from_dir:
        p = Path(from_dir)
        if not p.exists():
            raise WorkbenchError(f"{from_dir}: no such file or folder")
        paths = assess.list_parts(p) if p.is_dir() else [str(p)]
    else:
        paths = _history_paths(g)
    if not paths:
        raise WorkbenchError("no parts to rank")
    with rich_progress("assessing candidates", enabled=None if not as_json else False) as progress:
        name, cands, scale, skipped = sg.candidates_from(paths, g, method_name, units, progress)
    ranked = sg.rank(cands, scale, g.threshold_c)[:top]
    by_name = {c.name: c for c in cands}
    if as_json:
        echo_json({"gripper": g.name, "method": name, "skipped": skipped,
                   "suggestions": [{"part": s.name, "score": s.score, "decision": by_name[s.name].decision,
                                    "c_combined": by_name[s.name].c_combined, "interval": by_name[s.name].interval,
                                    "settles_itself": s.settles_itself, "helps": list(s.helps),
                                    "reason": s.reason} for s in ranked]})
        return
    from rich.table import Table

    from .common import console

    t = Table(title=f"next pulls for {g.name} ({name}): {len(cands)} unmeasured parts, "
                    f"{sum(c.decision == 'test' for c in cands)} of them test", title_justify="left")
    for col in ("#", "part", "decision", "C", "interval", "score", "why"):
        t.add_column(col, justify="right" if col in ("#", "C", "score") else "left",
                     overflow="fold" if col == "why" else "ellipsis")
    for i, s in enumerate(ranked, 1):
        c = by_name[s.name]
        t.add_row(str(i), Path(s.name).name, c.decision or "-", fmt(c.c_combined),
                  f"{c.interval[0]:.2f}–{c.interval[1]:.2f}" if c.interval else "-", f"{s.score:g}", s.reason)
    console().print(t)
    for sk in skipped:
        console().print(f"[dim]skipped {sk} (measured already, or no answer)[/]")


def _history_paths(g) -> list[str]:
    from pathlib import Path

    from ..errors import WorkbenchError

    try:
        from .. import history
    except ImportError:
        raise WorkbenchError("--history needs the assessment history (not in this build): use --from DIR") from None
    seen, out = set(), []
    for row in history.assessments(gripper=g.name):
        f, h = row.file, row.geometry_hash
        if f and Path(f).exists() and (h or f) not in seen:
            seen.add(h or f)
            out.append(f)
    return out


COMMANDS = [suggest]
