"""The load options `predict` and `place` share (as vacuum-cup tools size a cup): --mass, --accel, --safety,
--load-case, --friction, checked into one load (workbench/forces.py), and its lines in the table."""

from __future__ import annotations

import functools

import click


def load_options(fn):
    """--mass KG [--accel M_S2] [--safety S] [--load-case vertical|horizontal --friction MU]."""
    opts = [
        click.option("--mass", "mass_kg", type=float, default=None,
                     help="Part mass in kg: the Δp it needs to be held (refused above the gripper's Δp_max)."),
        click.option("--accel", "accel_m_s2", type=float, default=0.0, show_default=True,
                     help="Acceleration in m/s²."),
        click.option("--safety", type=float, default=2.0, show_default=True,
                     help="Safety factor on the holding force (warned below 1.5)."),
        click.option("--load-case", type=click.Choice(["vertical", "horizontal"]), default="vertical",
                     show_default=True,
                     help="vertical: F = m (g + a) S; horizontal (sideways, friction carries it): F = m (g + a/μ) S."),
        click.option("--friction", type=float, default=None,
                     help="Friction coefficient μ for --load-case horizontal."),
    ]
    return functools.reduce(lambda f, opt: opt(f), reversed(opts), fn)


def load_from(mass_kg, accel_m_s2, safety, load_case, friction) -> dict | None:
    """The checked load (forces.load_spec), its warnings on stderr; None without --mass."""
    if mass_kg is None:
        return None
    from .. import forces

    load, warnings = forces.load_spec(mass_kg, accel_m_s2, safety, load_case, friction)
    for w in warnings:
        click.echo(f"workbench: warning: {w}", err=True)
    return load


def print_load(load: dict | None, checks: dict) -> None:
    """The load and, per name (a method, a position), the Δp it needs or why it is refused."""
    from .common import console

    if not load:
        return
    con = console()
    friction = "" if load["friction"] is None else f", μ {load['friction']:g}"
    con.print(f"load: {load['mass_kg']:g} kg, a {load['accel_m_s2']:g} m/s², {load['load_case']}{friction}, "
              f"safety {load['safety']:g}: holding force {load['force_required_n']:.1f} N")
    for name, check in checks.items():
        if check:
            con.print(f"  [{'green' if check['holds'] else 'red'}]{name}[/]: {check['reason']}")
