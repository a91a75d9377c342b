"""The leak through holes under the porous area against the pump: the vacuum a gripper reaches on a holed part.

Orifice flow (incompressible, the standard sharp-edged orifice equation, e.g. White, Fluid Mechanics, 7th ed.,
section 6.12; ISO 5167-2 for the discharge coefficient of sharp-edged orifices, about 0.6):

    Q_leak = C_d · A · sqrt(2 Δp / ρ)          (volume of atmospheric air per second)

with A the holes' area under the porous area, ρ the density of the atmospheric air flowing in (1.204 kg/m³ at
20 °C, 1013 mbar) and C_d = 0.61 unless calibrated from registered attempts (`calibrate_cd`). The pump's suction
capacity falls from `pump_flow_m3_h` at 0 bar to zero at `pump_ultimate_vacuum_bar` (linear, a side-channel
blower's or a vane pump's data-sheet curve to first order), or follows `pump_curve` ([Δp bar, m³/h] pairs); it is
a volume at suction pressure, so in atmospheric air it is Q_pump · (1 - Δp/p_atm). The reached Δp balances the two;
the gripper's regulator caps it at the set Δp.

Assumptions: the holes are the only leak that matters (the margin where a part ends is sealed by the granulate, and
its effect is in the measured C of the paper's objects, 2.1); the membrane, the granular bed and the hoses add no
resistance (optimistic: the true reached Δp is lower); incompressible flow, fair below the critical pressure ratio
(Δp up to ~0.47 bar at 1 atm), the gripper's range (0.42 bar). Through 3.5 cm² of holes a pump of 4 m³/h
(0.9 bar ultimate) reaches 0.0002 bar, one of 40 m³/h 0.015 bar: the vacuum is gone, as the paper saw for its
leaking objects (3.1: "around 0-0.05 bar"); one 2 mm hole costs the 4 m³/h pump 0.42 -> 0.34 bar.
"""

from __future__ import annotations

import math

from .validation import is_number  # booleans are not numbers: TOML's `true` is no flow

RHO_AIR_KG_M3 = 1.204  # dry air, 20 °C, 1013.25 mbar
P_ATM_BAR = 1.01325
CD_SHARP_EDGED = 0.61  # sharp-edged orifice, ISO 5167-2 / White 6.12
PA_PER_BAR = 1e5


def has_pump(gripper) -> bool:
    return bool(getattr(gripper, "pump_curve", None)) or (
        getattr(gripper, "pump_flow_m3_h", None) is not None
        and getattr(gripper, "pump_ultimate_vacuum_bar", None) is not None)


def pump_problems(gripper) -> list[str]:
    """What is wrong with a gripper's pump fields (Gripper.validate adds them to validation.gripper_problems)."""
    problems = []
    q, u, curve = gripper.pump_flow_m3_h, gripper.pump_ultimate_vacuum_bar, gripper.pump_curve
    if (q is None) != (u is None):
        problems.append("give both pump_flow_m3_h and pump_ultimate_vacuum_bar, or neither")
    if q is not None and (not is_number(q) or not math.isfinite(q) or q <= 0):
        problems.append("pump_flow_m3_h must be a positive number")
    if u is not None and (not is_number(u) or not 0 < u < P_ATM_BAR):
        problems.append(f"pump_ultimate_vacuum_bar must be in (0, {P_ATM_BAR}) bar")
    if curve is not None:
        ok = isinstance(curve, (list, tuple)) and len(curve) >= 2 and all(
            isinstance(p, (list, tuple)) and len(p) == 2 and all(is_number(x) and math.isfinite(x) for x in p)
            and p[0] >= 0 and p[1] >= 0 for p in curve)
        if not ok or any(b[0] <= a[0] for a, b in zip(curve, curve[1:])):
            problems.append("pump_curve must be [[Δp bar, m³/h], ...] with Δp rising, at least two points")
    cd = gripper.leak_cd
    if not is_number(cd) or not 0 < cd <= 1:
        problems.append("leak_cd must be in (0, 1]")
    return problems


def pump_flow_m3_s(dp_bar: float, gripper) -> float:
    """The pump's suction capacity at Δp, as a volume of atmospheric air per second."""
    if gripper.pump_curve:
        xs = [float(p[0]) for p in gripper.pump_curve]
        ys = [float(p[1]) for p in gripper.pump_curve]
        if dp_bar >= xs[-1]:
            q_h = ys[-1]
        else:
            q_h = ys[0]
            for (x0, y0), (x1, y1) in zip(zip(xs, ys), zip(xs[1:], ys[1:])):
                if x0 <= dp_bar <= x1:
                    q_h = y0 + (y1 - y0) * (dp_bar - x0) / (x1 - x0)
                    break
    else:
        q_h = gripper.pump_flow_m3_h * max(0.0, 1.0 - dp_bar / gripper.pump_ultimate_vacuum_bar)
    return q_h / 3600.0 * max(0.0, 1.0 - dp_bar / P_ATM_BAR)


def orifice_flow_m3_s(area_mm2: float, dp_bar: float, cd: float) -> float:
    # Q = C_d A sqrt(2 dp / rho)
    return cd * area_mm2 * 1e-6 * math.sqrt(2 * max(dp_bar, 0.0) * PA_PER_BAR / RHO_AIR_KG_M3)


def _top_dp_bar(gripper) -> float:
    if gripper.pump_curve:
        return float(gripper.pump_curve[-1][0])
    return float(gripper.pump_ultimate_vacuum_bar)


def reached_dp_bar(area_mm2: float, gripper, set_dp_bar: float | None = None, cd: float | None = None) -> float:
    """The Δp the pump holds against the leak through `area_mm2` of holes, capped at the set Δp."""
    set_dp = gripper.dp_max_bar if set_dp_bar is None else set_dp_bar
    cd = gripper.leak_cd if cd is None else cd
    top = min(_top_dp_bar(gripper), P_ATM_BAR)

    def excess(dp):  # pump capacity minus leak: falls with dp
        return pump_flow_m3_s(dp, gripper) - orifice_flow_m3_s(area_mm2, dp, cd)

    if area_mm2 <= 0 or excess(min(set_dp, top)) >= 0:
        return float(min(set_dp, top))
    lo, hi = 0.0, min(set_dp, top)
    for _ in range(80):  # bisection: excess is monotone on [0, top]
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
    return float(lo)


def cd_from_attempt(area_mm2: float, reached_dp_bar_: float, gripper) -> float | None:
    """The discharge coefficient that makes the model reach `reached_dp_bar_` through `area_mm2`: pump flow at that
    Δp / (A sqrt(2 Δp / ρ)). None when the attempt says nothing about it (no holes, or no vacuum at all)."""
    if area_mm2 <= 0 or reached_dp_bar_ <= 0:
        return None
    q = pump_flow_m3_s(reached_dp_bar_, gripper)
    return q / orifice_flow_m3_s(area_mm2, reached_dp_bar_, 1.0)


def calibrate_cd(samples: list[tuple[float, float]], gripper) -> dict:
    """C_d from attempts [(holes_mm2, reached_dp_bar[, set_dp_bar]), ...] with holes under the porous area: the geometric mean
    of each attempt's C_d (the model is a product, so errors are factors), clipped to (0, 1]."""
    if not has_pump(gripper):
        raise ValueError(f"gripper {gripper.name!r} has no pump data (pump_flow_m3_h and pump_ultimate_vacuum_bar, "
                         "or pump_curve): the leak model has nothing to calibrate against")
    # an attempt that reached its set Δp only bounds the leak (the regulator held): it tells no C_d
    told = [(s[0], s[1]) for s in samples if len(s) < 3 or s[1] < 0.98 * s[2]]
    cds = [c for c in (cd_from_attempt(a, dp, gripper) for a, dp in told) if c is not None and c > 0]
    if not cds:
        raise ValueError("no attempt with a reached Δp on a part with holes under the porous area")
    cd = math.exp(sum(math.log(c) for c in cds) / len(cds))
    return {"leak_cd": min(1.0, cd), "n_attempts": len(cds), "cd_min": min(cds), "cd_max": max(cds)}


FAR_BELOW = 0.5  # a reached Δp under half the set one is a leak, not gauge noise


def far_below(attempts: list) -> list:
    """The attempts (`store.Attempt`) whose reached Δp is far below the set one (under FAR_BELOW of it)."""
    return [a for a in attempts if a.dp_reached_bar is not None and a.dp_bar
            and a.dp_reached_bar < FAR_BELOW * a.dp_bar]


def gate(porous_permeability: float, openings: dict | None, gripper, set_dp_bar: float) -> dict:
    """The gate's two rules on one part (details["gate"]):

    1. margin: the open share of the porous area that is not a hole (Eq. 2's count less the holes' cells) must
       not exceed `gate_max_porous_permeability` (10 %, the paper's coverage criterion, 2.1);
    2. holes: holes under the porous area above the grid's noise floor (openings.py) close the gate when the
       gripper has no pump data; with pump data the reached Δp follows from the leak model, `dp_factor` is
       reached/set, and the caller scales C_combined by it (what the gripper shows at its set vacuum).
    Without `openings` (a caller that has none) rule 1 reads every open cell, as before."""
    limit = gripper.gate_max_porous_permeability
    out = {"s_a_permeability_porous": float(porous_permeability), "max": limit, "dp_factor": 1.0}
    if openings is None:
        out["passed"] = bool(porous_permeability <= limit)
        out["reason"] = "" if out["passed"] else f"porous area {porous_permeability:.0%} open (> {limit:.0%})"
        return out
    margin = max(0.0, porous_permeability - openings.get("grid_holes_fraction_porous", 0.0))
    holes_mm2, n = openings["porous"]["holes_mm2"], openings["n_holes"]
    out.update(margin_fraction_porous=margin, holes_mm2=holes_mm2, n_holes=n, openings=openings)
    reasons = []
    passed = margin <= limit
    if not passed:
        reasons.append(f"margin: {margin:.0%} of the porous area uncovered (> {limit:.0%})")
    if n:
        if has_pump(gripper):
            dp = reached_dp_bar(holes_mm2, gripper, set_dp_bar)
            out["dp_reached_bar"] = dp
            out["dp_factor"] = dp / set_dp_bar if set_dp_bar else 0.0
            out["leak"] = f"through {holes_mm2 / 100:.2g} cm² of holes your pump reaches {dp:.2g} bar"
        elif openings.get("unseen"):
            # a scan's enclosed gaps: holes or unseen; closed (C 0) until a rescan or a pull says which
            passed = False
            out["unknown"] = bool(margin <= limit)  # the margin alone would pass: only the unknown cells decide
            reasons.append(f"unseen: {holes_mm2:.0f} mm² inside the part's outline under the porous area had no "
                           f"scan points (a hole, or not seen): {openings.get('scan_hint', 'scan again')}")
        else:
            passed = False
            reasons.append(f"holes: {holes_mm2:.0f} mm² in {n} hole(s) under the porous area leak the vacuum "
                           f"(no pump data on the gripper to tell how much is left)")
    out["passed"] = bool(passed)
    out["reason"] = "; ".join(reasons)
    return out
