"""`workbench place FILE`: where to put the gripper on a part larger than it, and the least vacuum that holds it."""

from __future__ import annotations

import click

from .common import echo_json, gripper_option, json_option, units_option
from .loadopts import load_from, load_options, print_load
from .partopts import part_options


@click.command()
@click.argument("file", type=click.Path())
@gripper_option
@click.option("--method", "-m", "method_name", default="acs", show_default=True, help="Method that predicts C.")
@click.option("--step", "step_mm", type=float, default=5.0, show_default=True, help="Step between positions, mm.")
@click.option("--dp", "dp_bar", type=float, default=None, help="Pressure difference in bar (default: the maximum).")
@load_options
@click.option("--png", type=click.Path(dir_okay=False), default=None, help="Write the force map as a PNG.")
@click.option("--jobs", "-j", type=click.IntRange(1), default=None, help="Worker processes (default: all cores).")
@click.option("--gate/--no-gate", default=True, show_default=True,
              help="Gate each position with the permeability check of the porous area there (paper 4.6).")
@click.option("--no-record", is_flag=True, help="Do not store this assessment in the workspace's history.")
@units_option
@part_options
@json_option
def place(file, gripper_name, method_name, step_mm, dp_bar, mass_kg, accel_m_s2, safety, load_case, friction, png,
          jobs, gate, no_record, units, approach, body, tolerance_mm, as_json):
    """Slide the gripper over FILE and map the predicted force at each position; with --mass, the Δp the load
    needs at the best position, from its interval's lower end and from the point C (refused above Δp_max)."""
    from .. import assess, cache, geometry, gripper as gripper_mod, placement, render
    from ..errors import WorkbenchError
    from ..executor import get_executor
    from ..grid import GridParams
    from ..progress import rich_progress

    if step_mm <= 0:
        raise WorkbenchError("--step must be positive")
    load = load_from(mass_kg, accel_m_s2, safety, load_case, friction)  # checked before any work
    g = gripper_mod.get(gripper_name)
    g.check_dp(dp_bar)  # before any work, as predict
    method = assess.instantiate([method_name])[0]
    options = assess.Options(gate=gate)
    geom = geometry.load(file, units, approach=approach, body=body, tolerance_mm=tolerance_mm)
    from ..guards import check_part

    check_part(geom, str(file))  # the size guard before any position is judged, as predict
    with rich_progress("placing", enabled=None if not as_json else False) as progress:
        state = assess.state_for(method, g)
        if method.grid_requests(g, state) is not None:  # a combiner asks for several grids; positions cut one
            raise WorkbenchError(f"place: method {method.name!r} combines other methods' grids; place one of them")
        grid = cache.grid_for(geom, method.grid_params(g, state))
        # the gate is judged on predict's grid (the default one), so a position gates as predict would there
        gate_grid = cache.grid_for(geom, GridParams()) if gate else None
        with get_executor("local", jobs) as ex:
            pm = placement.place(grid, method, g, state, step_mm, dp_bar, ex, progress, options, gate_grid)
    best = pm.best()
    out = {"file": file, "gripper": g.name, "units": geom.units, "pose": geom.pose, "method": method.name,
           "step_mm": step_mm, "dp_bar": pm.dp_bar,
           "gate": gate, "n_positions": int(pm.force_n.size), "n_evaluated": int(the_count(pm)),
           "n_gated": int(pm.gated.sum()) if gate else 0, "best": best, "seconds": pm.seconds}
    if load:
        out.update(mass_kg=mass_kg, safety=safety, load=load, min_dp_bar=None)
        if best:
            _load_at_best(best, out, grid, method, g, state, dp_bar, options, gate_grid, load)
    if png:
        from .. import placement_png

        placement_png.save(pm, png)  # with axes in the part's coordinates, a scale bar and a legend
        out["png"] = png
    if not no_record:
        from .. import history

        out["assessment_id"] = history.record_placement(out, g, geom, units)
    if as_json:
        echo_json(out)
        return
    from .common import console

    con = console()
    if con.is_terminal:  # colour blocks carry nothing in a pipe or a file: the numbers below do
        import numpy as np

        hi = float(np.nanmax(pm.force_n)) if np.isfinite(pm.force_n).any() else 0.0
        con.print(render.halfblock_text(placement.map_rgb(pm), max_width=min(con.width, 100), max_rows=30))
        con.print(f"force at each gripper centre (+y up): dark purple 0 N → yellow {hi:.0f} N; white the best, "
                  f"grey no prediction")
    if best:
        gated = f", {out['n_gated']} gated" if out["n_gated"] else ""
        con.print(f"best position x = {best['x_mm']:.1f} mm, y = {best['y_mm']:.1f} mm: C = {best['c_combined']:.3f}, "
                  f"F = {best['force_n']:.1f} N at {pm.dp_bar:g} bar ({out['n_evaluated']} positions{gated}, "
                  f"{pm.seconds:.1f} s)")
        if not best["graspable"]:
            note = (f"gated: porous area {best['s_a_permeability_porous']:.0%} open" if best.get("gated")
                    else "C below the gripper's threshold")
            con.print(f"[red]not graspable at any position[/] (best: {note})")
    else:
        con.print("[red]no position gives a prediction[/]")
    if load:
        print_load(load, {"best position": (best or {}).get("load")})


def _load_at_best(best, out, grid, method, g, state, dp_bar, options, gate_grid, load) -> None:
    """The best position judged again on its own, as predict judges a part (its interval, decision and the
    gate's leak details), then the load's Δp there (forces.apply_load)."""
    from .. import forces, placement

    p = placement.at_position(grid, method, g, state, best["x_mm"], best["y_mm"], dp_bar, options,
                              gate_grid).to_dict()
    forces.apply_load({"best": p}, g, load)
    best.update(interval=p.get("interval"), decision=p.get("decision"), load=p.get("load"))
    check = p.get("load")
    if check:  # the least Δp at the point C, as before; None when even that is above what the gripper reaches
        point = check["dp_required_point_bar"]
        out["min_dp_bar"] = point if point is not None and point <= check["dp_max_bar"] else None


def the_count(pm) -> int:
    import numpy as np

    return int(np.isfinite(pm.c_combined).sum())


COMMANDS = [place]
